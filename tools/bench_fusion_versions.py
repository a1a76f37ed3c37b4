"""The robust fusion of this checkout against the code before the one robust core, in one
process: the two run on the same inputs, alternating call by call.

    git worktree add /tmp/before 51be3c8
    python3 tools/bench_fusion_versions.py --before /tmp/before [--pairs 40] [--passes 25]
    python3 tools/bench_fusion_versions.py --before /tmp/before --control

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

from capture.arrays import FloatArray  # noqa: E402
from capture.bench.fusion import BENCH_SECONDS, BENCH_SEED, LAYOUTS, _reference  # noqa: E402
from capture.fusion.batch import fuse_robust_batch  # noqa: E402
from capture.fusion.model import ReferenceModel, SensorView  # noqa: E402
from capture.fusion.robust import RobustFuser  # noqa: E402
from capture.layout import load_layout  # noqa: E402
from capture.sim.synced import synced_views  # noqa: E402
from expert_db.readers import read_clip  # noqa: E402
from trainer.paths import DEMO_CLIP, DEMO_CLIP_FPS  # noqa: E402


def _load(name: str, source: Path, folder: Path) -> ModuleType:
    """``source`` loaded as module ``name``, its imports of the other older modules pointed
    at the names they are loaded under (the prefix of ``name``: ``before_``, ``control_``)."""
    prefix = name.split("_", 1)[0]
    text = source.read_text()
    for old in ("fusion", "fusion_robust"):
        text = text.replace(f"from capture.{old} import", f"from {prefix}_{old} import")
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


Forms = tuple[Callable[[], object], Callable[[], object]]  # (batch, live) of one take


def _today(views: list[SensorView], ref: ReferenceModel) -> Forms:
    arrays = _arrays(views)

    def batch_form() -> object:
        return fuse_robust_batch(*arrays, ref)[0]

    def live_form() -> object:
        fuser = RobustFuser()
        fuser.reset(ref)
        return [fuser.step(v) for v in views]

    return batch_form, live_form


def _older(
    modules: tuple[ModuleType, ModuleType, ModuleType], views: list[SensorView], ref: ReferenceModel
) -> Forms:
    fusion, robust, batch = modules
    arrays = _arrays(views)
    ref_old = fusion.ReferenceModel.from_t_pose(ref.t_pose)
    views_old = [
        fusion.SensorView(v.time_s, v.joints, v.tracking, v.sensor_positions, v.sensor_forward)
        for v in views
    ]

    def batch_form() -> object:
        return batch.fuse_robust_batch(*arrays, ref_old)[0]

    def live_form() -> object:
        fuser = robust.RobustFuser()
        fuser.reset(ref_old)
        return [fuser.step(v) for v in views_old]

    return batch_form, live_form


def _arrays(
    views: list[SensorView],
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    return (
        np.stack([v.joints for v in views]),
        np.stack([v.tracking for v in views]),
        views[0].sensor_positions,
        views[0].sensor_forward,
        np.array([v.time_s for v in views]),
    )


def _compare(now: Forms, before: Forms, pairs: int, passes: int) -> list[str]:
    """The table's rows for one studio layout (``SENSORS`` where its sensor count goes)."""
    diff = float(np.nanmax(np.abs(np.asarray(now[0]()) - np.asarray(before[0]()))))
    return [
        f"| batch | SENSORS | {_paired(now[0], before[0], pairs):.3f} | {diff:.2g} m |",
        f"| live | SENSORS | {_paired(now[1], before[1], passes):.3f} | |",
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", required=True, help="a checkout of the code before the core")
    parser.add_argument("--pairs", type=int, default=40, help="batch calls per form (40)")
    parser.add_argument("--passes", type=int, default=25, help="live passes of the take (25)")
    parser.add_argument(
        "--control",
        action="store_true",
        help="time a second copy of the older code in place of this checkout's: the ratios "
        "the same code reads against itself, the noise of the measurement",
    )
    args = parser.parse_args()
    old = Path(args.before) / "capture"
    if not (old / "fusion_batch.py").is_file():
        raise SystemExit(f"{old}: no fusion_batch.py; --before needs a checkout such as 51be3c8")
    with tempfile.TemporaryDirectory() as tmp:
        copies: dict[str, tuple[ModuleType, ModuleType, ModuleType]] = {
            prefix: tuple(  # type: ignore[misc]
                _load(f"{prefix}_{name}", old / f"{name}.py", Path(tmp))
                for name in ("fusion", "fusion_robust", "fusion_batch")
            )
            for prefix in (("before", "control") if args.control else ("before",))
        }
        clip = read_clip(DEMO_CLIP, fps=DEMO_CLIP_FPS)
        label = "control / before" if args.control else "now / before"
        print(f"| form | sensors | {label} | largest difference |")
        print("| --- | --- | --- | --- |")
        for sensors, layout in LAYOUTS.items():
            views, truth = synced_views(
                clip, load_layout(layout), seconds=BENCH_SECONDS, seed=BENCH_SEED
            )
            ref = _reference(truth)
            before = _older(copies["before"], views, ref)
            now = _older(copies["control"], views, ref) if args.control else _today(views, ref)
            for line in _compare(now, before, args.pairs, args.passes):
                print(line.replace("SENSORS", str(sensors)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
