"""Shell completion for ``dojo``, written from the command line's own parser.

:func:`command_tree` walks the argparse parsers: each command path (``("expert",
"import")``) with its subcommands, its options and the choices an option takes. The
scripts are made from that tree, so they never fall behind the commands:

- bash: a completion function over ``COMP_WORDS`` (subcommands, then options; an option's
  choices after it; file names otherwise);
- zsh: the same function through zsh's ``bashcompinit``;
- fish: ``complete`` lines conditioned on the subcommands already typed.

Pure: a parser in, text out.
"""

from __future__ import annotations

import argparse
import shlex
from dataclasses import dataclass, field

SHELLS = ("bash", "zsh", "fish")


@dataclass
class CommandNode:
    """One command path: what may follow it."""

    path: tuple[str, ...]
    help: str = ""
    subcommands: dict[str, str] = field(default_factory=dict)  # name -> one-line help
    options: dict[str, str] = field(default_factory=dict)  # "--flag" -> help
    choices: dict[str, tuple[str, ...]] = field(default_factory=dict)  # "--flag" -> values
    values: tuple[str, ...] = ()  # what a positional argument with choices takes


def command_tree(parser: argparse.ArgumentParser) -> list[CommandNode]:
    """Every command path of ``parser``, the root (``()``) first, parents before children."""
    nodes: list[CommandNode] = []

    def walk(p: argparse.ArgumentParser, path: tuple[str, ...], help_text: str) -> None:
        node = CommandNode(path, help_text)
        nodes.append(node)
        children: list[tuple[str, argparse.ArgumentParser, str]] = []
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                helps = {a.dest: a.help or "" for a in action._choices_actions}
                for name, child in action.choices.items():
                    node.subcommands[name] = helps.get(name, "")
                    children.append((name, child, helps.get(name, "")))
            elif not action.option_strings and action.choices is not None:
                node.values += tuple(str(c) for c in action.choices)
            for flag in action.option_strings:
                if flag.startswith("--"):
                    node.options[flag] = _first_line(action.help)
                    if action.choices is not None:
                        node.choices[flag] = tuple(str(c) for c in action.choices)
        for name, child, text in children:
            walk(child, (*path, name), text)

    walk(parser, (), parser.description or "")
    return nodes


def _first_line(text: str | None) -> str:
    if not text or text == argparse.SUPPRESS:
        return ""
    return text.replace("%%", "%").split(". ")[0].strip()


def completion_script(parser: argparse.ArgumentParser, shell: str) -> str:
    """The completion script for ``shell`` (one of ``SHELLS``)."""
    prog = parser.prog
    nodes = command_tree(parser)
    if shell == "bash":
        return _bash(prog, nodes)
    if shell == "zsh":
        return (
            f"#compdef {prog}\n# zsh completion for {prog}, through zsh's bash completion layer\n"
            "autoload -U +X bashcompinit && bashcompinit\n" + _bash(prog, nodes)
        )
    if shell == "fish":
        return _fish(prog, nodes)
    raise ValueError(f"no completion for shell {shell!r}; one of {', '.join(SHELLS)}")


def _bash(prog: str, nodes: list[CommandNode]) -> str:
    func = f"_{prog.replace('-', '_')}_complete"
    known = " | ".join(f'"{" ".join(n.path)}"' for n in nodes if n.path)
    cases = []
    for n in nodes:
        words = " ".join([*n.subcommands, *n.options])
        quoted = shlex.quote(" ".join(n.values))
        cases.append(
            f'    "{" ".join(n.path)}") words={shlex.quote(words)}; '
            f"subs={len(n.subcommands)}; values={quoted} ;;"
        )
    option_choices = []
    for n in nodes:
        for flag, values in n.choices.items():
            option_choices.append(
                f'    "{" ".join(n.path)}|{flag}") COMPREPLY=($(compgen -W '
                f'{shlex.quote(" ".join(values))} -- "$cur")); return ;;'
            )
    return "\n".join(
        [
            f'# bash completion for {prog}: eval "$({prog} completion bash)", or save it in',
            "# ~/.local/share/bash-completion/completions/" + prog,
            f"{func}() {{",
            '  local cur prev path="" words="" values="" subs=0 w w2 i',
            '  cur="${COMP_WORDS[COMP_CWORD]}"',
            '  prev="${COMP_WORDS[COMP_CWORD-1]}"',
            "  for ((i = 1; i < COMP_CWORD; i++)); do",
            '    w="${COMP_WORDS[i]}"',
            '    if [[ -z "$path" ]]; then w2="$w"; else w2="$path $w"; fi',
            f'    case "$w2" in {known}) path="$w2" ;; esac' if known else "    :",
            "  done",
            '  case "$path|$prev" in',
            *option_choices,
            "  esac",
            '  case "$path" in',
            *cases,
            "  esac",
            '  if [[ "$cur" == -* || $subs -gt 0 ]]; then',
            '    COMPREPLY=($(compgen -W "$words" -- "$cur"))',
            '  elif [[ -n "$values" ]]; then',
            '    COMPREPLY=($(compgen -W "$values" -- "$cur"))',
            "  else",
            '    COMPREPLY=($(compgen -f -- "$cur"))',
            "  fi",
            "}",
            f"complete -o filenames -o bashdefault -F {func} {prog}",
            "",
        ]
    )


def _fish(prog: str, nodes: list[CommandNode]) -> str:
    lines = [
        f"# fish completion for {prog}: {prog} completion fish > "
        f"~/.config/fish/completions/{prog}.fish"
    ]
    for n in nodes:
        if not n.path:
            condition = "__fish_use_subcommand"
        else:
            seen = " ; and ".join(f"__fish_seen_subcommand_from {w}" for w in n.path)
            if n.subcommands:
                none_yet = " ".join(n.subcommands)
                condition = f"{seen} ; and not __fish_seen_subcommand_from {none_yet}"
            else:
                condition = seen
        for name, text in n.subcommands.items():
            lines.append(
                f"complete -c {prog} -f -n {shlex.quote(condition)} -a {shlex.quote(name)} "
                f"-d {shlex.quote(_first_line(text))}"
            )
        if n.values:
            lines.append(
                f"complete -c {prog} -f -n {shlex.quote(condition)} "
                f"-a {shlex.quote(' '.join(n.values))}"
            )
        for flag, text in n.options.items():
            values = n.choices.get(flag)
            extra = f" -r -f -a {shlex.quote(' '.join(values))}" if values else ""
            lines.append(
                f"complete -c {prog} -n {shlex.quote(condition)} -l {flag[2:]}{extra} "
                f"-d {shlex.quote(text)}"
            )
    return "\n".join(lines) + "\n"
