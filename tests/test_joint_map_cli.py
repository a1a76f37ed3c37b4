"""`dojo expert import --show-map / --write-map`: the mapping an import chose, printed and
written as a --joint-map file that reads the file back the same way."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import DATA
from test_readers_bvh import CONVENTIONS, _load, _renamed

from expert_db.bvh import bvh_to_text
from expert_db.readers import read_clip
from trainer.cli import main
from trainer.commands.expert import load_joint_map


def test_the_chosen_map_is_shown_and_written_as_an_editable_joint_map(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base = _load(DATA / "cmu_131" / "scaled_131_02.bvh")
    rig = tmp_path / "unity.bvh"
    rig.write_text(bvh_to_text(_renamed(base.bvh, CONVENTIONS["unity"])))
    written = tmp_path / "map.toml"
    argv = ["expert", "import", str(rig), "--title", "Walk", "--style", "dance", "--show-map"]
    argv += ["--write-map", str(written), "--data-dir", str(tmp_path / "lib"), "--no-builtin"]
    assert main(argv) == 0
    shown = capsys.readouterr().out
    assert "joint mapping (unity):" in shown and "ShoulderLeft   <- UpperArm_L" in shown
    assert "HandLeft       <- synthesized" in shown
    joint_map = load_joint_map(written)
    assert joint_map["UpperArm_L"] == "ShoulderLeft" and "Head/End" not in joint_map
    # The written map alone reads the rig as the naming did.
    by_naming = read_clip(rig)
    by_map = read_clip(rig, joint_map=joint_map)
    np.testing.assert_allclose(by_map.positions_m, by_naming.positions_m, atol=1e-9, equal_nan=True)
    # Nothing is overwritten, and a folder has no one map.
    assert main(argv) == 1
    assert "exists; choose another --write-map file" in capsys.readouterr().err
    folder = ["expert", "import", str(tmp_path), "--style", "dance", "--show-map"]
    assert main([*folder, "--data-dir", str(tmp_path / "lib")]) == 1
    assert "apply to one file" in capsys.readouterr().err
