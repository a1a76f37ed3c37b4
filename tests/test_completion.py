"""Shell completion made from the parser: the bash script run in a real bash, the zsh and
fish scripts checked for what they must hold."""

from __future__ import annotations

import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

from trainer.cli import build_parser, main
from trainer.completion import command_tree, completion_script

bash = shutil.which("bash")


def _complete(script: Path, *words: str) -> list[str]:
    """What bash offers for the command line ``words`` (the last one being typed)."""
    line = " ".join(shlex.quote(w) for w in words)
    program = (
        f"source {shlex.quote(str(script))}\n"
        f"COMP_WORDS=({line}); COMP_CWORD=$((${{#COMP_WORDS[@]}} - 1))\n"
        '_dojo_complete; printf "%s\\n" "${COMPREPLY[@]}"\n'
    )
    done = subprocess.run(
        [bash or "bash", "-c", program], capture_output=True, text=True, check=True
    )
    return done.stdout.split()


@pytest.mark.skipif(bash is None, reason="bash is not installed")
def test_bash_completes_commands_flags_and_their_values(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["completion", "bash"]) == 0
    script = tmp_path / "dojo.bash"
    script.write_text(capsys.readouterr().out)
    top = _complete(script, "dojo", "")
    assert {"train", "expert", "sessions", "completion", "--version"} <= set(top)
    assert _complete(script, "dojo", "exp") == ["expert"]
    assert set(_complete(script, "dojo", "expert", "")) >= {"import", "list", "export"}
    assert _complete(script, "dojo", "expert", "import", "--ti") == ["--title"]
    assert _complete(script, "dojo", "train", "--layout", "") == ["four", "eight"]
    assert set(_complete(script, "dojo", "expert", "export", "x", "--format", "")) == {
        "bvh",
        "csv",
        "kinect-csv",
    }
    assert _complete(script, "dojo", "completion", "") == ["bash", "zsh", "fish"]
    # A file argument completes file names.
    (tmp_path / "kick.bvh").write_text("")
    offered = _complete(script, "dojo", "score", str(tmp_path / "ki"))
    assert offered == [str(tmp_path / "kick.bvh")]


def test_every_command_path_is_in_each_script() -> None:
    parser = build_parser()
    nodes = command_tree(parser)
    paths = {" ".join(n.path) for n in nodes}
    assert {"", "expert import", "studio simulate", "eval scoring", "bench live"} <= paths
    bash_text = completion_script(parser, "bash")
    zsh_text = completion_script(parser, "zsh")
    fish_text = completion_script(parser, "fish")
    for node in nodes:
        assert f'"{" ".join(node.path)}")' in bash_text
    assert "bashcompinit" in zsh_text and bash_text in zsh_text
    fish = [shlex.split(line) for line in fish_text.splitlines() if line.startswith("complete")]
    top = {f[f.index("-a") + 1] for f in fish if "__fish_use_subcommand" in f and "-a" in f}
    assert top == set(nodes[0].subcommands)
    # A nested command's flag is offered only after both of its words.
    title = [f for f in fish if "-l" in f and f[f.index("-l") + 1] == "title"]
    assert any("__fish_seen_subcommand_from expert" in f[f.index("-n") + 1] for f in title)
    with pytest.raises(ValueError, match="no completion for shell"):
        completion_script(parser, "tcsh")


def test_an_unknown_shell_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["completion", "tcsh"])
    assert stop.value.code == 2 and "invalid choice: 'tcsh'" in capsys.readouterr().err
