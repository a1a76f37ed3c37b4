"""``dojo completion bash|zsh|fish``: print the shell's completion script."""

from __future__ import annotations

import argparse
import sys
from functools import partial

from trainer.completion import SHELLS, completion_script


def run_completion(args: argparse.Namespace, root: argparse.ArgumentParser) -> int:
    sys.stdout.write(completion_script(root, args.shell))
    return 0


def add_completion_command(
    sub: argparse._SubParsersAction[argparse.ArgumentParser], root: argparse.ArgumentParser
) -> None:
    parser = sub.add_parser(
        "completion",
        help="print a shell completion script (bash, zsh or fish)",
        description="Print the completion script of a shell for every dojo command, flag "
        'and flag value. bash: eval "$(dojo completion bash)" in ~/.bashrc (or save it as '
        "~/.local/share/bash-completion/completions/dojo); zsh: dojo completion zsh > "
        '"${fpath[1]}/_dojo"; fish: dojo completion fish > ~/.config/fish/completions/dojo.fish.',
    )
    parser.add_argument("shell", choices=SHELLS, help="the shell")
    parser.set_defaults(func=partial(run_completion, root=root))
