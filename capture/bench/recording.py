"""How fast recordings are written and read: depth MB/s and skeleton frames/s.

``measure_write_throughput`` writes synthetic frames for a fixed time and reports rates;
a benchmark command prints them. The depth images look like a Kinect's view of a room
(walls, floor, a body, distance-dependent noise, dropouts), so the compression ratio and
speed are those of real content rather than of random or constant pixels.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import numpy.typing as npt

from capture.frames import KINECT_V2_DEPTH, DepthFrame, Intrinsics, SensorInfo, SkeletonFrame
from capture.recording.reader import Recording
from capture.recording.writer import RecordingWriter
from capture.skeleton import JOINT_COUNT, TRACKED

BYTES_PER_MB = 1e6
NS_PER_FRAME = 33_333_333  # 30 fps
DEPTH_POOL = 8  # distinct noisy images cycled through (noise is drawn once, outside timing)
CAMERA_HEIGHT_M = 1.0  # above the floor
WALL_DISTANCE_M = 4.0
BODY_DISTANCE_M = 2.5
DROPOUT_SHARE = 0.02  # pixels with no return
REAL_TIME_DEPTH_MB_PER_S = 8 * 30 * 512 * 424 * 2 / BYTES_PER_MB  # eight sensors at 30 fps


def synthetic_depth(
    rng: np.random.Generator, intrinsics: Intrinsics = KINECT_V2_DEPTH
) -> npt.NDArray[np.uint16]:
    """A plausible depth image in mm: back wall, floor, an upright body, Kinect-like noise."""
    v, u = np.mgrid[0 : intrinsics.height, 0 : intrinsics.width].astype(np.float64)
    ray_y = -(v - intrinsics.cy) / intrinsics.fy
    with np.errstate(divide="ignore"):
        floor = np.where(ray_y < 0, CAMERA_HEIGHT_M / -ray_y, np.inf)
    z = np.minimum(WALL_DISTANCE_M, floor)
    across = (u - intrinsics.cx) / 60.0
    body = across**2 + ((v - intrinsics.cy) / 150.0) ** 2 < 1.0
    z = np.where(body, BODY_DISTANCE_M - 0.1 * np.sqrt(np.clip(1 - across**2, 0, 1)), z)
    sigma_m = (1.5 - 0.5 * z + 0.3 * z**2) / 1000.0  # axial noise (docs/simulator.md)
    depth_mm: npt.NDArray[np.float64] = np.round(
        (z + rng.normal(0.0, 1.0, z.shape) * sigma_m) * 1000.0
    )
    depth_mm[(z > intrinsics.max_range_m) | (rng.random(z.shape) < DROPOUT_SHARE)] = 0
    return depth_mm.astype(np.uint16)


def _skeleton(rng: np.random.Generator, index: int) -> SkeletonFrame:
    joints = rng.normal(0.0, 0.5, (JOINT_COUNT, 3)).astype(np.float32)
    tracking = np.full(JOINT_COUNT, TRACKED, np.uint8)
    t = index * NS_PER_FRAME
    return SkeletonFrame("s0", index, t, t, True, joints, tracking)


def measure_write_throughput(
    tmp_dir: str | os.PathLike[str], seconds: float = 2.0, seed: int = 0
) -> dict[str, float]:
    """Write depth frames, then skeleton frames, for ``seconds / 2`` each; read both back.

    Returns raw depth MB/s written and read (MB = 10^6 bytes of uncompressed pixels), the
    depth compression ratio, skeleton frames/s written and read, and the real-time depth
    rate of eight sensors for comparison. The files are deleted afterwards.
    """
    rng = np.random.default_rng(seed)
    sensors = (SensorInfo("s0", KINECT_V2_DEPTH),)
    pool = [synthetic_depth(rng) for _ in range(DEPTH_POOL)]
    skeletons = [_skeleton(rng, i) for i in range(DEPTH_POOL)]
    budget_s = seconds / 2
    folder = Path(tmp_dir)
    depth_path, skel_path = folder / "bench-depth.mcap", folder / "bench-skeleton.mcap"

    start = time.perf_counter()
    depth_count = 0
    with RecordingWriter(depth_path, sensors, overwrite=True) as writer:
        while time.perf_counter() - start < budget_s or depth_count == 0:
            t = depth_count * NS_PER_FRAME
            writer.write(DepthFrame("s0", depth_count, t, t, pool[depth_count % DEPTH_POOL]))
            depth_count += 1
    depth_write_s = time.perf_counter() - start
    raw_mb = depth_count * pool[0].nbytes / BYTES_PER_MB
    ratio = depth_count * pool[0].nbytes / depth_path.stat().st_size

    start = time.perf_counter()
    read = sum(1 for _ in Recording(depth_path).frames())
    depth_read_s = time.perf_counter() - start

    start = time.perf_counter()
    skel_count = 0
    with RecordingWriter(skel_path, sensors, overwrite=True) as writer:
        while time.perf_counter() - start < budget_s or skel_count == 0:
            s = skeletons[skel_count % DEPTH_POOL]
            t = skel_count * NS_PER_FRAME
            writer.write(
                SkeletonFrame("s0", skel_count, t, t, True, s.joints_in_sensor, s.tracking)
            )
            skel_count += 1
    skel_write_s = time.perf_counter() - start

    start = time.perf_counter()
    read_skel = sum(1 for _ in Recording(skel_path).frames())
    skel_read_s = time.perf_counter() - start
    depth_path.unlink()
    skel_path.unlink()
    assert read == depth_count and read_skel == skel_count
    return {
        "depth_write_mb_per_s": raw_mb / depth_write_s,
        "depth_write_frames_per_s": depth_count / depth_write_s,
        "depth_read_mb_per_s": raw_mb / depth_read_s,
        "depth_compression_ratio": ratio,
        "depth_real_time_mb_per_s_8_sensors": REAL_TIME_DEPTH_MB_PER_S,
        "skeleton_write_frames_per_s": skel_count / skel_write_s,
        "skeleton_read_frames_per_s": read_skel / skel_read_s,
    }


def main(argv: list[str] | None = None) -> int:
    """``python -m capture.bench.recording [--seconds S]``: print the throughput figures."""
    import argparse
    import tempfile

    parser = argparse.ArgumentParser(
        prog="python -m capture.bench.recording",
        description="Write synthetic room depth, then skeleton frames, to recordings in a "
        "temporary folder (removed afterwards) and print write and read throughput.",
    )
    parser.add_argument(
        "--seconds",
        type=float,
        default=4.0,
        help="seconds of writing in all, half depth and half skeletons (default 4)",
    )
    args = parser.parse_args(argv)
    if not args.seconds > 0:
        parser.error(f"--seconds must be above 0, got {args.seconds}")
    with tempfile.TemporaryDirectory() as tmp:
        for name, value in measure_write_throughput(tmp, seconds=args.seconds).items():
            print(f"{name:38s}{value:12.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
