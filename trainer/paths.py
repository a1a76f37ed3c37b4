"""Where the trainer's files are: the bundled assets, the real-data folder, the demo clips."""

from __future__ import annotations

from pathlib import Path
from typing import Final

from assets import ASSETS_DIR

ASSETS: Final = ASSETS_DIR
# The real motion recordings (``../shared/data`` beside a checkout); evaluations and some
# benchmarks read them, nothing else does.
SHARED_DATA: Final = Path(__file__).resolve().parents[2] / "shared" / "data"
# The simulated studio's default performer: CMU salsa 61_01.
DEMO_CLIP: Final = ASSETS / "clips" / "61_01_scaled.bvh"
DEMO_CLIP_FPS: Final = 60.0  # CMU salsa: the file says 120 fps, the capture ran at 60
# The wand-calibration phase's performer (a PRECOG take: someone standing in the studio).
WAND_CLIP: Final = ASSETS / "clips" / "Seq1_1.csv"
