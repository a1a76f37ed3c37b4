"""The lock check (tools/check_lock.py) and the package's optional parts (trainer/extras.py)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.version import Version

from capture.frames import SkeletonFrame
from capture.layout import load_layout
from capture.net.server import NetworkStudio, Received
from capture.net.studio_file import NodeEntry, ServerConfig, StudioFile
from tools.check_lock import (
    ALL_LOCK,
    BUILD_IN,
    NODE_LOCK,
    PYPROJECT,
    LockFileError,
    RequiresOf,
    all_extras,
    compare_installed,
    compare_locks,
    declared,
    installed_requires,
    lock_problems,
    needed,
    read_lock,
)
from trainer.extras import OPTIONAL_MODULES

ROOT = Path(__file__).resolve().parents[1]
HASH = "--hash=sha256:" + "0" * 64


def lock_text(*pins: str) -> str:
    return "".join(f"{pin} \\\n    {HASH}\n    # via something\n" for pin in pins)


def graph(edges: dict[str, list[str]]) -> RequiresOf:
    def requires_of(name: str) -> list[Requirement]:
        return [Requirement(text) for text in edges.get(name, [])]

    return requires_of


@pytest.fixture
def project(tmp_path: Path) -> Path:
    (tmp_path / "pyproject.toml").write_text(
        textwrap.dedent(
            """
            [project]
            name = "p"
            dependencies = ["alpha>=1,<2"]
            [project.optional-dependencies]
            extra = ["beta>=2"]
            """
        )
    )
    (tmp_path / "build.in").write_text("# tools\npip\n")
    return tmp_path


EDGES = {"alpha": ["gamma>=1", "delta; extra == 'fast'"], "beta": ["alpha[fast]"]}


def test_the_committed_locks_agree_with_pyproject() -> None:
    extras = all_extras(PYPROJECT)
    assert {"trainer", "viewer", "dev"} <= set(extras)
    assert lock_problems(ALL_LOCK, declared(PYPROJECT, extras, BUILD_IN), installed_requires) == []
    assert lock_problems(NODE_LOCK, declared(PYPROJECT, [], BUILD_IN), installed_requires) == []
    assert compare_locks(ALL_LOCK, NODE_LOCK) == []


def test_the_node_lock_holds_none_of_the_extras() -> None:
    node = {pin.name for pin in read_lock(NODE_LOCK)}
    for optional in OPTIONAL_MODULES:
        assert optional.distribution not in node
    assert {"numpy", "scipy", "pyzmq", "mcap", "lz4", "pyserial"} <= node


def test_a_consistent_lock_passes(project: Path) -> None:
    lock = project / "lock.txt"
    lock.write_text(lock_text("alpha==1.5", "beta==2.0", "gamma==1.0", "delta==3", "pip==26"))
    direct = declared(project / "pyproject.toml", ["extra"], project / "build.in")
    assert lock_problems(lock, direct, graph(EDGES)) == []


def test_a_dependency_added_to_pyproject_only_is_reported(project: Path) -> None:
    lock = project / "lock.txt"
    lock.write_text(lock_text("alpha==1.5", "gamma==1.0", "pip==26"))
    direct = declared(project / "pyproject.toml", ["extra"], project / "build.in")
    problems = lock_problems(lock, direct, graph(EDGES))
    assert len(problems) == 1
    assert problems[0].startswith("lock.txt: beta>=2 is declared but not locked")


def test_a_package_added_to_the_lock_only_is_reported(project: Path) -> None:
    lock = project / "lock.txt"
    lock.write_text(lock_text("alpha==1.5", "gamma==1.0", "pip==26", "stray==0.1"))
    direct = declared(project / "pyproject.toml", [], project / "build.in")
    problems = lock_problems(lock, direct, graph(EDGES))
    assert problems == ["lock.txt:10: stray is locked but nothing declared needs it: run make lock"]


def test_an_extra_of_a_dependency_is_followed_and_only_when_asked(project: Path) -> None:
    lock = project / "lock.txt"
    lock.write_text(lock_text("alpha==1.5", "gamma==1.0", "delta==3", "pip==26"))
    direct = declared(project / "pyproject.toml", [], project / "build.in")
    problems = lock_problems(lock, direct, graph(EDGES))
    assert [p.split(": ")[1] for p in problems] == ["delta is locked but nothing declared needs it"]
    found = needed([Requirement("beta")], graph(EDGES))
    assert found == {"beta", "alpha", "gamma", "delta"}


def test_a_pin_outside_the_declared_range_is_reported(project: Path) -> None:
    lock = project / "lock.txt"
    lock.write_text(lock_text("alpha==2.0", "gamma==1.0", "pip==26"))
    direct = declared(project / "pyproject.toml", [], project / "build.in")
    problems = lock_problems(lock, direct, graph(EDGES))
    assert problems == ["lock.txt:1: alpha==2.0 is outside the declared alpha<2,>=1: run make lock"]


def test_a_pin_for_another_platform_is_not_required_here(project: Path) -> None:
    lock = project / "lock.txt"
    other = "sys_platform == 'no-such-platform'"
    lock.write_text(lock_text("alpha==1.5", "gamma==1.0", "pip==26", f"winonly==1 ; {other}"))
    direct = declared(project / "pyproject.toml", [], project / "build.in")
    assert lock_problems(lock, direct, graph(EDGES)) == []


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("alpha>=1.5 \\\n    " + HASH + "\n", "lock.txt:1: 'alpha>=1.5' is not pinned with =="),
        ("alpha==1.5\n", "lock.txt:1: alpha has no --hash"),
        ("\n\nalpha=1.5 \\\n    " + HASH + "\n", "lock.txt:3: not a requirement"),
    ],
)
def test_a_lock_that_is_not_a_hashed_pin_list_is_refused(
    project: Path, text: str, expected: str
) -> None:
    lock = project / "lock.txt"
    lock.write_text(text)
    with pytest.raises(LockFileError) as info:
        read_lock(lock)
    assert str(info.value).startswith(f"{project}/{expected}")


def test_installed_packages_are_compared_with_the_lock(project: Path) -> None:
    lock = project / "lock.txt"
    lock.write_text(lock_text("alpha==1.5", "gamma==1.0"))
    frozen = {"alpha": Version("1.5"), "gamma": Version("1.1"), "extra-thing": Version("3")}
    assert compare_installed(lock, frozen) == [
        "installed extra-thing==3 is not in lock.txt",
        "installed gamma==1.1 but lock.txt:4 pins 1.0",
    ]
    assert compare_installed(lock, {"alpha": Version("1.5")}) == [
        "lock.txt: gamma is not installed"
    ]


def test_the_node_lock_must_follow_the_full_lock(project: Path) -> None:
    (project / "all.txt").write_text(lock_text("alpha==1.5", "gamma==1.0"))
    (project / "node.txt").write_text(lock_text("alpha==1.4"))
    assert compare_locks(project / "all.txt", project / "node.txt") == [
        "node.txt:1: alpha==1.4 but all.txt pins 1.5"
    ]


def test_each_optional_module_belongs_to_its_extra_in_pyproject() -> None:
    project = tomllib.loads(PYPROJECT.read_text())["project"]
    core = {Requirement(text).name for text in project["dependencies"]}
    for optional in OPTIONAL_MODULES:
        names = {Requirement(t).name for t in project["optional-dependencies"][optional.extra]}
        assert optional.distribution in names
        assert optional.distribution not in core
    listed = {o.distribution for o in OPTIONAL_MODULES}
    for extra in ("trainer", "viewer"):
        for text in project["optional-dependencies"][extra]:
            assert Requirement(text).name in listed  # each has its one-line message


# A child interpreter in which every optional module fails to import, as on a node's install.
WITHOUT_EXTRAS = """
import importlib.abc, sys
BLOCKED = {blocked!r}
class Absent(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None
sys.meta_path.insert(0, Absent())
from trainer.cli import main
sys.exit(main(sys.argv[1:]))
"""


def without_extras(*argv: str) -> list[str]:
    code = WITHOUT_EXTRAS.format(blocked=sorted(o.module for o in OPTIONAL_MODULES))
    return [sys.executable, "-c", code, *argv]


def run_without_extras(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(without_extras(*argv), capture_output=True, text=True, timeout=120)


def test_a_node_without_the_extras_sends_its_sensor_to_the_server() -> None:
    layout = load_layout("four")
    studio_file = StudioFile(
        layout.name, layout, ServerConfig("tcp://127.0.0.1:0"), (NodeEntry("front"),)
    )
    got: list[Received] = []
    with NetworkStudio(studio_file, wait_for_nodes_s=20) as studio:
        node = subprocess.Popen(
            without_extras(
                "node",
                "--driver",
                "sim:front",
                "--layout",
                "four",
                "--seconds",
                "1",
                "--server",
                studio.endpoint,
            ),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            out, err = node.communicate(timeout=60)
            deadline = time.monotonic() + 2
            while time.monotonic() < deadline:
                got += studio.poll_received(0.02)
        finally:
            node.kill()
    assert node.returncode == 0, err
    assert "the driver's input ended" in out
    skeletons = [r.frame for r in got if isinstance(r.frame, SkeletonFrame)]
    assert len(skeletons) >= 25 and {f.sensor_id for f in skeletons} == {"front"}


def test_without_the_extras_the_node_runs_and_other_commands_say_what_to_install() -> None:
    help_text = run_without_extras("node", "--help")
    assert help_text.returncode == 0, help_text.stderr
    assert "--driver" in help_text.stdout
    clips = ROOT / "assets" / "clips"
    scored = run_without_extras("score", str(clips / "Seq1_1.csv"), str(clips / "Seq1_2.csv"))
    assert scored.returncode == 1
    assert scored.stderr.strip().splitlines() == [
        "dojo: error: scoring (its time alignment) needs dtaidistance, which is not installed "
        "here: install the 'trainer' extra (pip install 'dojo-studio[trainer]', or from a "
        "checkout pip install -e '.[trainer]')"
    ]


def test_version_comes_from_the_package_metadata() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "trainer.cli", "--version"], capture_output=True, text=True
    )
    version = tomllib.loads(PYPROJECT.read_text())["project"]["version"]
    assert out.returncode == 0
    assert out.stdout.strip() == f"dojo {version}"
