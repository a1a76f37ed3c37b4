"""The array type aliases every package uses (one home, so a shape's type reads the same
everywhere)."""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
import numpy.typing as npt

FloatArray: TypeAlias = npt.NDArray[np.float64]
F32Array: TypeAlias = npt.NDArray[np.float32]
IntArray: TypeAlias = npt.NDArray[np.int64]
IndexArray: TypeAlias = npt.NDArray[np.intp]
BoolArray: TypeAlias = npt.NDArray[np.bool_]
StateArray: TypeAlias = npt.NDArray[np.uint8]  # joint tracking states (capture.skeleton)
