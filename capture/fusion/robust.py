"""Robust multi-sensor posture reconstruction (``robust``).

Per frame, in this order (the reasons and the measurements are in
``docs/fusion_robust.md``):

1. **Predict** every joint from a constant-velocity Kalman filter (previous frames only).
2. **Facing**: the prediction's shoulder and hip lines give the way the performer faces.
   On a take's first frame (or after the body was lost) there is no prediction: the
   sensors' shoulder and hip lines give the facing up to its sign (a sign-free consensus),
   and the feet and knees give the sign: feet lie ahead of the ankles and bent knees ahead
   of the hip-ankle line whichever side a tracker calls left. At a take's start a weak cue,
   or one from under half the sensors, gives way to the reference sensor's side (the
   T-pose faces it).
3. **Swaps**: per sensor, is it reporting left and right swapped (a Kinect seeing the
   performer's back assumes it sees the front)? The evidence, summed as log-odds: the angle
   between the facing and the direction to the sensor, the sensor's decision in the
   previous frame (the tracker keeps its hypothesis), and which labelling of the sensor's
   joints lies nearer the prediction (on a first frame: whether the sensor's own facing
   agrees with the consensus). Swapped sensors get their labels mirrored.
4. **Weights**: tracking state (inferred far below tracked), view angle (front over side
   over back) and distance (near over far), as inverse variances.
5. **Robust fusion** per joint: a weighted coordinate-wise median (the prediction joins it
   as one light candidate), then rounds of a Tukey-biweight mean in which candidates far
   from the consensus get no weight.
6. **Filter update**. A joint nobody sees coasts on the prediction and follows its
   parent's velocity; when no sensor sees the body the whole pose coasts, and after
   :data:`LOST_S` the take is lost (no skeleton until the body is seen again). After a
   gap of more than :data:`REACQUIRE_S`, facing and swaps are found again from the sensors
   as on a first frame (the prediction is too old to judge labels by).
7. **Bone lengths**: a few rounds of distance-constraint projection share each bone's
   length error between its two joints by their variances, then the walk from SpineBase
   places every child along its parent->child direction at the reference length. All 24
   bones end at the reference model's lengths (the 19 joints of the paper and the six
   extremities: hand tips, thumbs and feet are fused and constrained the same way).

A slow guard compares the sensors' feet and knees (the label-free forward cue, weighted by
tracking state) with the fused facing, and mirrors the whole state if they disagree for a
while, so that a wholesale left/right error cannot persist.

Delay: none. Frame t is computed from frames up to t, and the filter follows a joint that
moves at constant velocity without lag.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from capture.errors import CaptureError
from capture.fusion.model import Array, FusedFrame, ReferenceModel, SensorView, empty_frame
from capture.skeleton import (
    BONES,
    INFERRED,
    JOINT_COUNT,
    JOINT_GROUPS,
    LEFT_JOINTS,
    MIRROR,
    NOT_TRACKED,
    PARENTS,
    RECONSTRUCTION_JOINTS,
    TRACKED,
    J,
)

BoolArray = npt.NDArray[np.bool_]
IndexArray = npt.NDArray[np.intp]
StateArray = npt.NDArray[np.uint8]

# --- what one sensor's tracker gets wrong (the scales of weights and thresholds) -------
# Front-view 3-D error (m) per joint group: Kinect v2 joint errors of a few centimetres,
# torso best, ankles and feet worst (Wang et al. 2015; Otte et al. 2016).
GROUP_SIGMA_M: dict[str, float] = {
    "torso": 0.025,
    "shoulders_hips": 0.035,
    "elbows_knees": 0.040,
    "wrists_hands": 0.050,
    "ankles_feet": 0.070,
}
# An inferred (occluded) joint is guessed from the pose prior, with about 2.5 times the
# error of a tracked one: 1 / 2.5^2 of its inverse-variance weight.
INFERRED_WEIGHT = 0.16
# The tracker is trained on front views: its error grows toward the side (about x1.4)
# and the back (about x1.7) (Wang et al. 2015, three viewpoints). Modelled smoothly as the
# gain 1 + BACK_VIEW_EXTRA * (1 - cos(angle)) / 2, angle between facing and sensor.
BACK_VIEW_EXTRA = 0.7
# Error grows with range (depth noise grows with distance): +15% per metre beyond 2.5 m,
# never below 0.8 of the reference.
DISTANCE_GAIN_PER_M = 0.15
REFERENCE_DISTANCE_M = 2.5
MIN_DISTANCE_GAIN = 0.8

# --- robust fusion ----------------------------------------------------------------------
# Tukey biweight cut-off in units of the candidate's expected error: 4.685 keeps 95%
# efficiency on Gaussian data; farther candidates (a mis-fitted limb's 30 cm outlier, a
# swap left undone) get no weight.
TUKEY_C = 4.685
# Reweighting rounds after the median: two settle the estimate (a third changes the mean
# error by under 0.1 mm).
ROBUST_ITERATIONS = 2
# Floor (m) on a candidate's error scale: sensors whose per-session biases differ by a few
# centimetres must not reject each other.
MIN_SCALE_M = 0.03
# The prediction joins the median only, as one candidate with this share of the sensors'
# total weight: it breaks ties when few sensors see a joint, and never enters the mean.
PREDICTION_MEDIAN_SHARE = 0.3

# A candidate whose own bones (to its parent and children) all miss the reference length
# by more than this many combined joint errors gets no weight in the median: a single
# misplaced joint breaks every bone it is in, and the median must not start from it.
BONE_CHECK_C = 4.0

# --- left/right swaps of sensors that see the back --------------------------------------
# Logistic prior on the angle between the facing and the direction to the sensor: even
# odds at SWAP_MID_DEG (between the side and the back), one unit of log-odds per
# SWAP_WIDTH_DEG. Weak on purpose: the data terms below decide in the band in between.
SWAP_MID_DEG = 105.0
SWAP_WIDTH_DEG = 10.0
# The tracker keeps its hypothesis for a while: log-odds bonus for the previous decision.
SWAP_STICKY_LOGIT = 1.5
# Log-odds per unit of label-cost margin: the sum over paired joints of distance / sigma
# to the predicted joint, each clipped at SWAP_COST_CLIP so one outlier counts little. A
# clear case (shoulders 35 cm apart, sigma 3.5 cm) gives about 4 per pair.
SWAP_COST_LOGIT = 0.4
SWAP_COST_CLIP = 6.0
# Without a prediction (first frame): log-odds for the sensor's own facing (from its
# labels) against the consensus, at full strength once its shoulder + hip line is
# FACING_LINE_SCALE_M long.
SWAP_FACING_LOGIT = 6.0
FACING_LINE_SCALE_M = 0.15

# A take starts facing the reference sensor (the studio's front, by the screen: the T-pose
# that measures the performer is done facing it). An ankle's and a foot's tracker error
# is as large as the foot's forward offset, so the label-free cue of one sensor, or of
# four in a straight-legged stance, can point either way. At a take's first frame the cue
# decides the sign only when it is clear (beyond GUARD_FLIP_M per cue vector) and comes
# from at least this share of the sensors; otherwise the sign that faces the reference
# sensor is taken, and the guard corrects it from the moving body as ever.
START_CUE_SENSOR_SHARE = 0.5

# --- the guard against a wholesale mirror --------------------------------------------
# Each forward-cue vector (foot - ankle, knee - hip/ankle midpoint) is clipped to this
# length (m), so one outlier cannot dominate.
FORWARD_CUE_CLIP_M = 0.2
# The guard averages the cue exponentially over this time (s): long enough to ride out
# stretches where the feet and knees say little (a straight-legged stance seen by four
# sensors), short enough to undo a wholesale mirror within a second.
GUARD_TIME_S = 0.5
# Mirror the whole state when the averaged cue (per vector, m, along the fused facing)
# points backward by more than this.
GUARD_FLIP_M = 0.02

# --- temporal filter (a constant-velocity Kalman filter per joint) ------------------------
# White-acceleration spectral density (m^2/s^3) per group: the torso moves smoothly, hands
# and feet accelerate hard (kicks and punches reach 100 m/s^2 for a few frames).
GROUP_ACCEL_Q: dict[str, float] = {
    "torso": 2.0,
    "shoulders_hips": 4.0,
    "elbows_knees": 15.0,
    "wrists_hands": 40.0,
    "ankles_feet": 40.0,
}
# A large innovation means a manoeuvre: the next prediction's process noise is raised by
# 1 + MANOEUVRE_GAIN * max(0, nis - MANOEUVRE_NIS) (nis: normalised innovation squared,
# per axis).
MANOEUVRE_NIS = 4.0
MANOEUVRE_GAIN = 1.0
# A joint nobody sees moves with its parent: its velocity relaxes to the parent's, keeping
# this share per second of its own.
COAST_VELOCITY_KEEP_PER_S = 0.05
# With no body in any sensor, the whole pose coasts with its velocity decaying to this
# share per second: a dancer does not keep moving in a straight line for long.
BODY_COAST_VELOCITY_KEEP_PER_S = 0.01
# After a gap longer than this (s) with no body in any sensor, the prediction is too old to
# judge labels by (the performer may have turned): facing and swaps are found again from
# the sensors, as on a first frame, while the filter carries on.
REACQUIRE_S = 0.2
# With no body in any sensor for longer than this (s) the take is lost: no output, and the
# facing and swap states start afresh when the body comes back.
LOST_S = 0.5
# Time step when the views' times do not advance (s): the Kinect's 30 fps; and the most a
# single prediction may extrapolate.
DEFAULT_DT_S = 1.0 / 30.0
MAX_DT_S = 0.2
# Velocity variance ((m/s)^2) of a newly seen joint: a limb can be moving at 1 m/s.
INITIAL_VELOCITY_VAR = 1.0

# --- bone lengths ------------------------------------------------------------------------
# Rounds of simultaneous distance-constraint projection before the walk. Without them the
# walk pushes every bone's length error down the chain to the hands and feet; six rounds
# take most of the gain (more change the result by well under a millimetre).
BONE_ITERATIONS = 6
# Each joint moves by the mean of its bones' corrections times this (over-relaxed Jacobi:
# a joint shared by two bones would otherwise move only half way).
BONE_RELAXATION = 2.0
# Variance floor (m^2) when sharing a correction, and the variance given to a joint not
# seen yet (it follows its bones entirely).
MIN_BONE_VAR_M2 = 1e-6
UNKNOWN_BONE_VAR_M2 = 1.0


def _per_joint(table: dict[str, float]) -> Array:
    out = np.zeros(JOINT_COUNT)
    for group, members in JOINT_GROUPS.items():
        out[list(members)] = table[group]
    return out


SIGMA_M = _per_joint(GROUP_SIGMA_M)
ACCEL_Q = _per_joint(GROUP_ACCEL_Q)
_MIRROR = np.array(MIRROR)
_IDENTITY = np.arange(JOINT_COUNT)
_PARENT = np.array([max(p, 0) for p in PARENTS])
_PAIRED = np.array(
    sorted(
        j for j in set(LEFT_JOINTS) | {MIRROR[j] for j in LEFT_JOINTS} if j in RECONSTRUCTION_JOINTS
    )
)
_PAIRED_MIRROR = _MIRROR[_PAIRED]
_STATE_WEIGHT = np.zeros(max(NOT_TRACKED, INFERRED, TRACKED) + 1)
_STATE_WEIGHT[INFERRED] = INFERRED_WEIGHT
_STATE_WEIGHT[TRACKED] = 1.0
_PAIRED_INV_SIGMA = 1.0 / SIGMA_M[_PAIRED]
_PAIR_LEFT = np.array([J.ShoulderLeft, J.HipLeft])
_PAIR_RIGHT = np.array([J.ShoulderRight, J.HipRight])
# Left-minus-right of the shoulders plus the hips, as one weighted sum over joints.
_LEFT_RIGHT = np.zeros(JOINT_COUNT)
_LEFT_RIGHT[_PAIR_LEFT] = 1.0
_LEFT_RIGHT[_PAIR_RIGHT] = -1.0
_FEET = np.array([J.FootLeft, J.FootRight])
_ANKLES = np.array([J.AnkleLeft, J.AnkleRight])
_KNEES = np.array([J.KneeLeft, J.KneeRight])
_HIPS = np.array([J.HipLeft, J.HipRight])
_BONE_PARENTS = np.array([p for p, _ in BONES])
_BONE_CHILDREN = np.array([c for _, c in BONES])
_BONE_INV_SIGMA = 1.0 / np.hypot(SIGMA_M[_BONE_CHILDREN], SIGMA_M[_BONE_PARENTS])
_JJ = np.arange(JOINT_COUNT)[None, :, None]
_JJ0 = np.arange(JOINT_COUNT)[:, None]
_KK0 = np.arange(3)[None, :]


def _incidence() -> tuple[Array, Array]:
    """``(25, 24)`` bone->joint incidence (parent side, child side), Jacobi-averaged."""
    child = np.zeros((JOINT_COUNT, len(BONES)))
    parent = np.zeros((JOINT_COUNT, len(BONES)))
    child[_BONE_CHILDREN, np.arange(len(BONES))] = 1.0
    parent[_BONE_PARENTS, np.arange(len(BONES))] = 1.0
    degree = child.sum(axis=1) + parent.sum(axis=1)
    scale = BONE_RELAXATION / degree[:, None]
    return parent * scale, child * scale


_INCIDENCE_PARENT, _INCIDENCE_CHILD = _incidence()


def _root_paths() -> Array:
    """``(25, 24)``: 1 where a bone lies on the path from SpineBase to a joint."""
    paths = np.zeros((JOINT_COUNT, len(BONES)))
    bone_of_child = {child: i for i, (_, child) in enumerate(BONES)}
    for joint in range(JOINT_COUNT):
        k = joint
        while PARENTS[k] >= 0:
            paths[joint, bone_of_child[k]] = 1.0
            k = PARENTS[k]
    return paths


_PATHS = _root_paths()


def _incident_bones() -> IndexArray:
    """``(25, k)``: the bones touching each joint, padded with the index ``len(BONES)``."""
    touching = [[b for b, (p, c) in enumerate(BONES) if j in (p, c)] for j in range(JOINT_COUNT)]
    width = max(len(t) for t in touching)
    return np.array([t + [len(BONES)] * (width - len(t)) for t in touching])


_INCIDENT = _incident_bones()
# ``(24, 25)``: bone vectors (child - parent) as one product.
_BONE_DIFF = np.zeros((len(BONES), JOINT_COUNT))
_BONE_DIFF[np.arange(len(BONES)), _BONE_CHILDREN] = 1.0
_BONE_DIFF[np.arange(len(BONES)), _BONE_PARENTS] = -1.0


def _norm(v: Array) -> Array:
    """Lengths of the vectors along the last axis of a 2-D or 3-D array."""
    if v.ndim == 3:
        return np.asarray(np.sqrt(np.einsum("sjk,sjk->sj", v, v)))
    return np.asarray(np.sqrt(np.einsum("jk,jk->j", v, v)))


def _forward_cue_matrix() -> Array:
    """``(4, 25)``: foot - ankle (left, right), knee - (hip + ankle) / 2 (left, right)."""
    m = np.zeros((4, JOINT_COUNT))
    for side in range(2):
        m[side, _FEET[side]] = 1.0
        m[side, _ANKLES[side]] = -1.0
        m[2 + side, _KNEES[side]] = 1.0
        m[2 + side, _HIPS[side]] = -0.5
        m[2 + side, _ANKLES[side]] = -0.5
    return m


_CUE = _forward_cue_matrix()
_CUE_NEEDS = (_CUE != 0).astype(np.float64).T  # (25, 4): joints each cue vector needs


def forward_cue(
    joints: Array, valid: BoolArray, state_w: Array | None = None
) -> tuple[Array, float]:
    """Label-free horizontal vector toward the performer's front, and the vectors' weight.

    ``joints``: ``(25, 3)`` or ``(S, 25, 3)``, finite (any value where not ``valid``).
    Feet lie ahead of the ankles and bent knees ahead of the hip-ankle midpoint whichever
    side a tracker calls left, so swapping the labels leaves the cue unchanged. Each of
    the four vectors per skeleton is clipped to :data:`FORWARD_CUE_CLIP_M`. With
    ``state_w`` (tracking-state weights, shaped as ``valid``) each vector counts with the
    product of its joints' weights (an inferred foot is a guess with 2.5x the error);
    without, every complete vector counts 1, and the weight is how many made it.
    """
    vectors = np.matmul(_CUE, joints)  # (..., 4, 3)
    w = (np.matmul(~valid, _CUE_NEEDS) == 0).astype(np.float64)  # (..., 4)
    if state_w is not None:
        w *= np.exp(np.matmul(np.log(np.maximum(state_w, 1e-12)), _CUE_NEEDS))
    scale = w * np.minimum(1.0, FORWARD_CUE_CLIP_M / np.maximum(_norm(vectors), 1e-12))
    total = (scale[..., None] * vectors).reshape(-1, 3).sum(axis=0)
    total[1] = 0.0
    return np.asarray(total), float(w.sum())


def toward_reference(
    axis: tuple[float, float], joints: Array, valid: BoolArray, positions: Array
) -> float:
    """+1 if the horizontal ``axis`` points from the body toward sensor 0 (the reference),
    -1 if away, 0 when unknown. ``joints`` ``(S, 25, 3)``, ``valid`` ``(S, 25)``; the body's
    centre is the sensors' mean SpineMid where known, else the mean of every known joint."""
    mid = valid[:, J.SpineMid]
    if mid.any():
        centre = joints[mid, J.SpineMid].mean(axis=0)
    elif valid.any():
        centre = joints[valid].mean(axis=0)
    else:
        return 0.0
    dot = axis[0] * float(positions[0, 0] - centre[0]) + axis[1] * float(
        positions[0, 2] - centre[2]
    )
    return float(np.sign(dot))


def start_sign_evidence(along: float, seen: int, sensors: int, toward: float) -> float:
    """At a take's first frame: the cue (m per vector along the axis) where it is clear and
    seen by enough sensors, else the reference sensor's side (START_CUE_SENSOR_SHARE)."""
    clear = abs(along) > GUARD_FLIP_M and seen >= START_CUE_SENSOR_SHARE * sensors
    return along if clear or toward == 0.0 else toward


def _facing_of(left_minus_right: Array) -> tuple[float, float] | None:
    """Horizontal unit facing ``(x, z)`` from a left-minus-right vector; None if vertical."""
    fx, fz = -float(left_minus_right[2]), float(left_minus_right[0])
    n = math.hypot(fx, fz)
    return (fx / n, fz / n) if n > 1e-6 else None


class RobustFuserError(CaptureError, RuntimeError):
    """The fuser was used out of order or given arrays of the wrong shape."""


def reference_bone_lengths(reference: ReferenceModel) -> npt.NDArray[np.float64]:
    """The reference's bone lengths, checked: one positive length per bone, in BONES order."""
    lengths = np.asarray(reference.bone_lengths_m, dtype=np.float64)
    if lengths.shape != (len(BONES),) or not (np.isfinite(lengths).all() and (lengths > 0).all()):
        raise RobustFuserError(
            f"the reference model needs {len(BONES)} positive bone lengths in BONES order, "
            f"got shape {lengths.shape}; build it with ReferenceModel.from_t_pose"
        )
    return lengths


class RobustFuser:
    """Swap-aware, weighted, outlier-rejecting, filtered, bone-constrained fusion."""

    name = "robust"

    def __init__(self) -> None:
        self._bone_lengths = np.zeros((len(BONES), 1))
        self._has_reference = False
        self._start()

    def reset(self, reference: ReferenceModel) -> None:
        """Start a new take with the performer's reference model (their bone lengths)."""
        lengths = reference_bone_lengths(reference)
        self._bone_lengths = lengths.reshape(len(BONES), 1).copy()
        self._has_reference = True
        self._start()

    def _start(self) -> None:
        """Forget the take (the reference model stays)."""
        self._x = np.zeros((JOINT_COUNT, 3))  # filtered positions
        self._v = np.zeros((JOINT_COUNT, 3))  # velocities
        self._p00 = np.zeros(JOINT_COUNT)  # per-axis covariance: position,
        self._p01 = np.zeros(JOINT_COUNT)  # position-velocity,
        self._p11 = np.zeros(JOINT_COUNT)  # velocity
        self._q_gain = np.ones(JOINT_COUNT)
        self._known = np.zeros(JOINT_COUNT, dtype=bool)
        self._running = False
        self._last_time: float | None = None
        self._last_body_time = -math.inf
        self._swapped = np.zeros(0, dtype=bool)
        self._guard = 0.0
        self._facing = (0.0, 1.0)  # (x, z): the calibration pose faces +z

    # --- the step ----------------------------------------------------------------------

    def step(self, view: SensorView) -> FusedFrame:
        """Fuse one instant of every sensor (call in time order, after :meth:`reset`)."""
        if not self._has_reference:
            raise RobustFuserError("call reset(reference) before the first step of a take")
        t = float(view.time_s)
        raw = np.asarray(view.joints, dtype=np.float64)
        states = np.asarray(view.tracking)
        n_sensors = raw.shape[0]
        if (
            raw.shape != (n_sensors, JOINT_COUNT, 3)
            or states.shape != (n_sensors, JOINT_COUNT)
            or np.shape(view.sensor_positions) != (n_sensors, 3)
        ):
            raise RobustFuserError(
                f"a view needs joints (S, {JOINT_COUNT}, 3), tracking (S, {JOINT_COUNT}) and "
                f"sensor_positions (S, 3); got {raw.shape}, {states.shape}, "
                f"{np.shape(view.sensor_positions)}"
            )
        if states.size and (int(states.max()) > TRACKED or int(states.min()) < NOT_TRACKED):
            raise RobustFuserError(
                f"tracking states must be {NOT_TRACKED}, {INFERRED} or {TRACKED} (Kinect SDK); "
                f"got values from {int(states.min())} to {int(states.max())}"
            )
        valid = (states != NOT_TRACKED) & np.isfinite(raw.sum(axis=-1))
        if self._swapped.shape[0] != n_sensors:
            self._swapped = np.zeros(n_sensors, dtype=bool)
        dt = DEFAULT_DT_S
        if self._last_time is not None and t > self._last_time:
            dt = min(MAX_DT_S, t - self._last_time)
        self._last_time = t

        if not valid.any():
            if self._running and t - self._last_body_time <= LOST_S:
                return self._coast(t, dt)
            self._start()
            self._last_time = t
            return empty_frame(t)
        gap = t - self._last_body_time
        self._last_body_time = t
        x = np.where(valid[..., None], raw, 0.0)
        positions = np.asarray(view.sensor_positions, dtype=np.float64)

        # The prediction judges labels and joins the median only while it is recent.
        pred: Array | None = None
        if self._running and gap <= REACQUIRE_S:
            pred = self._x + self._v * dt
            facing = _facing_of(_LEFT_RIGHT @ pred) or self._facing
            centre = pred[J.SpineMid]
        else:
            facing = self._first_facing(x, valid, None if self._running else positions)
            seen_mid = valid[:, J.SpineMid]
            centre = x[seen_mid, J.SpineMid].mean(axis=0) if seen_mid.any() else x[valid].mean(0)
        fx, fz = facing
        to_x = positions[:, 0] - centre[0]
        to_z = positions[:, 2] - centre[2]
        cos_view = np.clip((to_x * fx + to_z * fz) / np.maximum(np.hypot(to_x, to_z), 1e-9), -1, 1)

        swapped = self._swap_decisions(x, valid, states, facing, cos_view, pred)
        if swapped.any():
            perm = np.where(swapped[:, None], _MIRROR[None, :], _IDENTITY[None, :])
            rows = np.arange(n_sensors)[:, None]
            x, valid, states = x[rows, perm], valid[rows, perm], states[rows, perm]

        # Inverse-variance weights: tracking state, view angle, distance.
        view_gain = 1.0 + (0.5 * BACK_VIEW_EXTRA) * (1.0 - cos_view)
        dist_gain = np.maximum(
            MIN_DISTANCE_GAIN,
            (1.0 - DISTANCE_GAIN_PER_M * REFERENCE_DISTANCE_M)
            + DISTANCE_GAIN_PER_M * _norm(x - positions[:, None, :]),
        )
        state_w = _STATE_WEIGHT[states] * valid
        w = state_w / np.square(view_gain[:, None] * dist_gain)

        plausible = self._plausibility(x, valid)
        median_w = state_w * plausible
        fused, robust_w = self._robust_mean(x, w, median_w, pred)
        weight_sum = robust_w.sum(axis=0)
        seen = weight_sum > 1e-9
        tracked = ((states == TRACKED) & (robust_w > 0)).any(axis=0)

        self._update(fused, seen, weight_sum, dt)
        out = self._bones(self._x)
        self._guard_facing(out, dt, x, valid, state_w)
        out_states = np.where(
            tracked, TRACKED, np.where(self._known, INFERRED, NOT_TRACKED)
        ).astype(np.uint8)
        out[~self._known] = np.nan
        return FusedFrame(t, out, out_states)

    # --- facing and swaps ----------------------------------------------------------------

    def _first_facing(
        self, x: Array, valid: BoolArray, start_positions: Array | None = None
    ) -> tuple[float, float]:
        """Facing from the sensors alone: a sign-free line consensus, signed by the feet.

        ``start_positions`` (the sensors' positions, the reference sensor first) at a take's
        start: see START_CUE_SENSOR_SHARE.
        """
        lr = self._sensor_left_right(x, valid)
        fx, fz = -lr[:, 2], lr[:, 0]
        # Doubled angles make a line and its opposite agree; their mean halves back.
        ang = np.arctan2(fx, fz)
        mag = np.hypot(fx, fz)
        half = 0.5 * math.atan2(float(mag @ np.sin(2 * ang)), float(mag @ np.cos(2 * ang)))
        axis = (math.sin(half), math.cos(half))
        cue, count = forward_cue(x, valid)
        along = (float(cue[0]) * axis[0] + float(cue[2]) * axis[1]) / max(count, 1)
        if start_positions is not None:
            seen = int(valid.any(axis=1).sum())
            along = start_sign_evidence(
                along, seen, valid.shape[0], toward_reference(axis, x, valid, start_positions)
            )
        if along < 0:
            axis = (-axis[0], -axis[1])
        return axis

    @staticmethod
    def _sensor_left_right(x: Array, valid: BoolArray) -> Array:
        """``(S, 3)``: each sensor's shoulder + hip left-minus-right (complete pairs only)."""
        ok = valid[:, _PAIR_LEFT] & valid[:, _PAIR_RIGHT]
        return np.asarray(np.einsum("sp,spk->sk", ok, x[:, _PAIR_LEFT] - x[:, _PAIR_RIGHT]))

    def _swap_decisions(
        self,
        x: Array,
        valid: BoolArray,
        states: StateArray,
        facing: tuple[float, float],
        cos_view: Array,
        pred: Array | None,
    ) -> BoolArray:
        """Per sensor: are its left/right labels swapped in this frame?"""
        logit = (np.degrees(np.arccos(cos_view)) - SWAP_MID_DEG) / SWAP_WIDTH_DEG
        logit += np.where(self._swapped, SWAP_STICKY_LOGIT, -SWAP_STICKY_LOGIT)
        if pred is None:
            lr = self._sensor_left_right(x, valid)
            own = -lr[:, 2] * facing[0] + lr[:, 0] * facing[1]
            logit -= SWAP_FACING_LOGIT * np.clip(own / FACING_LINE_SCALE_M, -1.0, 1.0)
        else:
            cand = x[:, _PAIRED]
            trust = _STATE_WEIGHT[states[:, _PAIRED]] * valid[:, _PAIRED]
            direct = np.minimum(_norm(cand - pred[_PAIRED]) * _PAIRED_INV_SIGMA, SWAP_COST_CLIP)
            crossed = np.minimum(
                _norm(cand - pred[_PAIRED_MIRROR]) * _PAIRED_INV_SIGMA, SWAP_COST_CLIP
            )
            logit += SWAP_COST_LOGIT * np.einsum("sj,sj->s", trust, direct - crossed)
        body = valid.any(axis=1)
        swapped = (logit > 0) & body
        self._swapped = np.where(body, swapped, self._swapped)
        return np.asarray(swapped)

    def _plausibility(self, x: Array, valid: BoolArray) -> Array:
        """``(S, 25)`` in [0, 1]: how well a candidate's bones agree with the reference.

        A joint's residual is the smallest over its bones (to its parent and children) of
        the sensor's own bone length minus the reference length, in units of the two
        joints' combined error: a single misplaced joint breaks all its bones, while a
        joint next to a misplaced one keeps at least one good bone. Tukey-weighted; 1
        where no bone of the joint is complete.
        """
        vectors = np.matmul(_BONE_DIFF, x)
        complete = valid[:, _BONE_CHILDREN] & valid[:, _BONE_PARENTS]
        resid = np.abs(_norm(vectors) - self._bone_lengths[:, 0]) * _BONE_INV_SIGMA
        resid = np.where(complete, resid, np.inf)
        padded = np.concatenate([resid, np.full((x.shape[0], 1), np.inf)], axis=1)
        best = padded[:, _INCIDENT].min(axis=2)
        u = np.minimum(best * (1.0 / BONE_CHECK_C), 1.0)
        return np.where(np.isfinite(best), np.square(1.0 - u * u), 1.0)

    # --- the robust mean -----------------------------------------------------------------

    @staticmethod
    def _robust_mean(
        x: Array, w: Array, median_w: Array, pred: Array | None
    ) -> tuple[Array, Array]:
        """Per joint robust location ``(25, 3)`` and the candidates' final weights."""
        if pred is not None:
            values = np.concatenate([x, pred[None]], axis=0)
            share = PREDICTION_MEDIAN_SHARE * median_w.sum(axis=0)
            weights = np.concatenate([median_w, share[None]])
        else:
            values, weights = x, median_w
        order = np.argsort(values, axis=0)
        cum = np.cumsum(weights[order, _JJ], axis=0)
        idx = np.argmax(cum >= 0.5 * cum[-1:], axis=0)
        centre = values[order[idx, _JJ0, _KK0], _JJ0, _KK0]
        # Tukey biweight: residual over the candidate's expected error (from its weight).
        inv_scale2 = np.minimum(
            w * (1.0 / (TUKEY_C * SIGMA_M) ** 2)[None, :], 1.0 / (TUKEY_C * MIN_SCALE_M) ** 2
        )
        robust_w = w
        for _ in range(ROBUST_ITERATIONS):
            d = x - centre[None]
            u2 = np.minimum(np.einsum("sjk,sjk->sj", d, d) * inv_scale2, 1.0)
            robust_w = w * np.square(1.0 - u2)
            total = robust_w.sum(axis=0)
            mean = np.einsum("sj,sjk->jk", robust_w, x) / np.maximum(total, 1e-12)[:, None]
            centre = np.where((total > 1e-9)[:, None], mean, centre)
        return centre, robust_w

    # --- the filter ------------------------------------------------------------------------

    def _propagate(self, dt: float) -> None:
        q = ACCEL_Q * self._q_gain
        self._x = self._x + self._v * dt
        self._p00 = self._p00 + (2 * dt) * self._p01 + (dt * dt) * self._p11 + q * (dt**3 / 3)
        self._p01 = self._p01 + dt * self._p11 + q * (dt * dt / 2)
        self._p11 = self._p11 + q * dt

    def _update(self, z: Array, seen: BoolArray, weight_sum: Array, dt: float) -> None:
        # Measurement variance per axis: the inverse-variance formula for the fused mean.
        r = (SIGMA_M**2 / 3.0) / np.maximum(weight_sum, 1e-6)
        self._propagate(dt)
        upd = seen & self._known
        innov = z - self._x
        s = self._p00 + r
        k0 = np.where(upd, self._p00 / s, 0.0)
        k1 = np.where(upd, self._p01 / s, 0.0)
        nis = np.einsum("jk,jk->j", innov, innov) / (3.0 * s)
        self._x = self._x + k0[:, None] * innov
        self._v = self._v + k1[:, None] * innov
        p01 = self._p01
        self._p00 = (1 - k0) * self._p00
        self._p01 = (1 - k0) * p01
        self._p11 = self._p11 - k1 * p01
        self._q_gain = np.where(
            upd, 1.0 + MANOEUVRE_GAIN * np.maximum(0.0, nis - MANOEUVRE_NIS), 1.0
        )
        unseen = self._known & ~seen
        if unseen.any():
            keep = COAST_VELOCITY_KEEP_PER_S**dt
            self._v[unseen] = keep * self._v[unseen] + (1 - keep) * self._v[_PARENT[unseen]]
        new = seen & ~self._known
        if new.any():
            self._x[new] = z[new]
            self._v[new] = 0.0
            self._p00[new] = r[new]
            self._p01[new] = 0.0
            self._p11[new] = INITIAL_VELOCITY_VAR
            self._known |= new
            self._running = True
            # A joint not seen yet waits at its parent (placed root first).
            for joint in range(JOINT_COUNT):
                if not self._known[joint]:
                    self._x[joint] = self._x[_PARENT[joint]]

    def _coast(self, t: float, dt: float) -> FusedFrame:
        """No sensor sees the body: carry on from the filter's prediction."""
        self._propagate(dt)
        self._v = self._v * (BODY_COAST_VELOCITY_KEEP_PER_S**dt)
        out = self._bones(self._x)
        out[~self._known] = np.nan
        out_states = np.where(self._known, INFERRED, NOT_TRACKED).astype(np.uint8)
        return FusedFrame(t, out, out_states)

    # --- bones and the guard -------------------------------------------------------------

    def _bones(self, x: Array) -> Array:
        """The pose with every bone at its reference length, near ``x``.

        First rounds of simultaneous distance-constraint projection: each bone's length
        error is shared by its two joints in proportion to their variances (the better
        known joint moves less). Then the walk from SpineBase: every child along its
        parent->child direction at the reference length (the sums along the tree's paths,
        in one product), so every bone ends exactly at its reference length.
        """
        lengths = self._bone_lengths
        var = np.where(self._known, np.maximum(self._p00, MIN_BONE_VAR_M2), UNKNOWN_BONE_VAR_M2)
        var_child = var[_BONE_CHILDREN]
        var_parent = var[_BONE_PARENTS]
        total = var_child + var_parent
        move = _INCIDENCE_PARENT * (var_parent / total) - _INCIDENCE_CHILD * (var_child / total)
        y = x
        for _ in range(BONE_ITERATIONS):
            d = _BONE_DIFF @ y
            n2 = np.einsum("bk,bk->b", d, d)[:, None] + 1e-18
            y = y + move @ ((1.0 - lengths / np.sqrt(n2)) * d)
        d = _BONE_DIFF @ y
        n2 = np.einsum("bk,bk->b", d, d)[:, None] + 1e-18
        return np.asarray(y[J.SpineBase] + _PATHS @ (d * (lengths / np.sqrt(n2))))

    def _guard_facing(
        self, out: Array, dt: float, x: Array, valid: BoolArray, state_w: Array
    ) -> None:
        """Keep the fused facing; mirror the whole state if the forward cue says backward.

        The cue is the sensors' own (``x`` ``(S, 25, 3)``, ``valid``, ``state_w``), each
        vector weighted by its joints' tracking states, as in the batch form: the fused
        feet lie at the reference model's foot length and follow the filter, so they
        confirm the state more than they test it.
        """
        facing = _facing_of(_LEFT_RIGHT @ out)
        if facing is None:
            return
        cue, weight = forward_cue(x, valid, state_w)
        if weight > 0:
            a = math.exp(-dt / GUARD_TIME_S)
            along = (float(cue[0]) * facing[0] + float(cue[2]) * facing[1]) / weight
            self._guard = a * self._guard + (1 - a) * along
        if self._guard < -GUARD_FLIP_M:
            self._mirror_state()
            self._guard = -self._guard
            facing = (-facing[0], -facing[1])
        self._facing = facing

    def _mirror_state(self) -> None:
        """Swap left and right in the whole filter state (a wholesale mirror was found)."""
        self._x = self._x[_MIRROR]
        self._v = self._v[_MIRROR]
        self._p00 = self._p00[_MIRROR]
        self._p01 = self._p01[_MIRROR]
        self._p11 = self._p11[_MIRROR]
        self._q_gain = self._q_gain[_MIRROR]
        self._known = self._known[_MIRROR]
        self._swapped = ~self._swapped
