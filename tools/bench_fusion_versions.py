"""The robust fusion of this checkout against the code before the one robust core, in one
process: the two run on the same inputs, alternating call by call.

    git worktree add /tmp/before 51be3c8
    python3 tools/bench_fusion_versions.py --before /tmp/before [--pairs 40] [--passes 5]

Timing two checkouts in two processes, one after the other, mixes the code with the
process: on a shared machine the two can read 1.4x apart for the same code. Here the older
code (``capture/fusion.py``, ``fusion_robust.py`` and ``fusion_batch.py`` of ``--before``, a
checkout from before ``capture/fusion/`` was a package) is loaded under other names beside
this checkout's, and each figure is the median of the paired ratios now/before, measured
in both orders. The inputs are the benchmark's: ten seconds of the bundled salsa take in
the four- and eight-sensor studios (``capture.bench.fusion``).
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from capture.bench.fusion import BENCH_SECONDS, BENCH_SEED, LAYOUTS, _reference  # noqa: E402
from capture.clip import MotionClip  # noqa: E402
from capture.fusion.batch import fuse_robust_batch  # noqa: E402
from capture.fusion.robust import RobustFuser  # noqa: E402
from capture.layout import load_layout  # noqa: E402
from capture.sim.synced import synced_views  # noqa: E402
from expert_db.readers import read_clip  # noqa: E402
from trainer.paths import DEMO_CLIP, DEMO_CLIP_FPS  # noqa: E402

# The older modules' imports of each other, pointed at the names they are loaded under.
_RENAMES = (
    ("from capture.fusion import", "from before_fusion import"),
    ("from capture.fusion_robust import", "from before_fusion_robust import"),
)


def _load(name: str, source: Path, folder: Path) -> ModuleType:
    text = source.read_text()
    for old, new in _RENAMES:
        text = text.replace(old, new)
    path = folder / f"{name}.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _paired(now: Callable[[], object], before: Callable[[], object], pairs: int) -> float:
    """Median of now/before over ``pairs`` alternations, half of them in each order."""
    ratios = []
    for i in range(pairs):
        order = (now, before) if i % 2 == 0 else (before, now)
        spent = {}
        for f in order:
            start = time.perf_counter()
            f()
            spent[f] = time.perf_counter() - start
        ratios.append(spent[now] / spent[before])
    return statistics.median(ratios)


def _compare(
    clip: MotionClip,
    layout: str,
    before: tuple[ModuleType, ModuleType, ModuleType],
    pairs: int,
    passes: int,
) -> list[str]:
    """The table's rows for one studio layout (``SENSORS`` where its sensor count goes)."""
    fusion, robust, batch = before
    views, truth = synced_views(clip, load_layout(layout), seconds=BENCH_SECONDS, seed=BENCH_SEED)
    ref = _reference(truth)
    ref_before = fusion.ReferenceModel.from_t_pose(ref.t_pose)
    arrays = (
        np.stack([v.joints for v in views]),
        np.stack([v.tracking for v in views]),
        views[0].sensor_positions,
        views[0].sensor_forward,
        np.array([v.time_s for v in views]),
    )
    views_before = [
        fusion.SensorView(v.time_s, v.joints, v.tracking, v.sensor_positions, v.sensor_forward)
        for v in views
    ]

    def batch_now() -> object:
        return fuse_robust_batch(*arrays, ref)[0]

    def batch_before() -> object:
        return batch.fuse_robust_batch(*arrays, ref_before)[0]

    def live_now() -> None:
        fuser = RobustFuser()
        fuser.reset(ref)
        for v in views:
            fuser.step(v)

    def live_before() -> None:
        fuser = robust.RobustFuser()
        fuser.reset(ref_before)
        for v in views_before:
            fuser.step(v)

    diff = float(np.nanmax(np.abs(np.asarray(batch_now()) - np.asarray(batch_before()))))
    return [
        f"| batch | SENSORS | {_paired(batch_now, batch_before, pairs):.3f} | {diff:.2g} m |",
        f"| live | SENSORS | {_paired(live_now, live_before, passes):.3f} | |",
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", required=True, help="a checkout of the code before the core")
    parser.add_argument("--pairs", type=int, default=40, help="batch calls per form (40)")
    parser.add_argument("--passes", type=int, default=5, help="live passes of the take (5)")
    args = parser.parse_args()
    old = Path(args.before) / "capture"
    if not (old / "fusion_batch.py").is_file():
        raise SystemExit(f"{old}: no fusion_batch.py; --before needs a checkout such as 51be3c8")
    with tempfile.TemporaryDirectory() as tmp:
        fusion = _load("before_fusion", old / "fusion.py", Path(tmp))
        robust = _load("before_fusion_robust", old / "fusion_robust.py", Path(tmp))
        batch = _load("before_fusion_batch", old / "fusion_batch.py", Path(tmp))
        clip = read_clip(DEMO_CLIP, fps=DEMO_CLIP_FPS)
        print("| form | sensors | now / before | largest difference |")
        print("| --- | --- | --- | --- |")
        for sensors, layout in LAYOUTS.items():
            for line in _compare(clip, layout, (fusion, robust, batch), args.pairs, args.passes):
                print(line.replace("SENSORS", str(sensors)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
