"""Robust fusion of a whole recording at once (the ``robust`` method, vectorized over frames).

:func:`fuse_robust_batch` reconstructs every frame of a synchronized, calibrated recording
with the rules of :class:`capture.fusion.robust.RobustFuser` (``docs/fusion_robust.md``),
but computes each rule for all frames in one array operation instead of frame by frame.
The rules and their constants are the live method's, imported from
``capture.fusion.robust``; what changes is where the live method leans on its own previous
output, which a batch computation does not have before it is done:

1. **Facing** comes from the sensors in every frame: a sign-free consensus of the
   shoulder and hip lines, followed continuously through the take, signed by the
   label-free forward cue of the feet and knees (each cue vector weighted by its joints'
   tracking states). The live method signs it with a guard that averages the cue over
   half a second; here the whole take is at hand, so the sign is the most likely sequence
   over the take (:func:`_sign_path`): changing it costs :data:`SIGN_CHANGE_M_S` of cue,
   a take starts facing the reference sensor unless its first frame's cue is clear by the
   live rule (``start_sign_evidence``), and a body reacquired after a gap faces as it
   did. A wrong stretch is thus undone where it began, and half a second of noisy feet
   no longer turns the body round. This is the one rule that looks further ahead than
   the next frame.
2. **Swaps.** The live method judges a sensor's labels against the filter's prediction,
   which follows from the previous frames' decisions. Here the same log-odds are summed
   from what needs no previous output: the angle prior; the sensor's own facing against
   the consensus (first pass, :data:`FIRST_PASS_FACING_LOGIT`) or the live paired-joint
   label cost against the first pass's fused pose of the same frame (second pass); the
   live hysteresis bonus (:data:`SWAP_STICKY_LOGIT`); and, standing in for the
   prediction's continuity, the live label cost of the sensor's labels against its own
   previous frame put right by its previous decision (a tracker that flips its labels
   shows it as a jump of every paired joint to the other side). Given the evidence, each
   frame maps the previous decision to the next one by one of four rules (swapped, not
   swapped, keep, invert), so the whole sequence is a cumulative count between the frames
   that decide on their own, with no loop over frames. Frames whose decisions changed in
   the second pass are fused again.
3. **Weights, robust median, Tukey reweighting and the bone check** are the live rules,
   applied to all frames at once. The prediction does not join the median (there is none);
   the weighted median is found with a sorting network over the sensors.
4. **Temporal filter**: per joint and axis, a weighted straight-line fit through the fused
   joint at frames t-1, t and t+1 (one frame of delay), evaluated at t. Each frame counts
   with the fused joint's inverse variance (the live measurement variance), the two
   neighbours also with the constant-velocity model's process noise over their time step
   (the live :data:`ACCEL_Q`), and after a manoeuvre (the second difference far beyond its
   expected size, the live :data:`MANOEUVRE_NIS` rule) the neighbours count less. A line
   fit follows constant velocity without lag whatever the weights.
5. **Joints nobody sees** keep their last seen offset from their parent (the live method
   lets their velocity relax to the parent's); with no body in any sensor the whole pose
   is held for up to :data:`LOST_S`, then the take is lost (NaN, state 0) until the body
   is seen again.
6. **Bone lengths**: the live rounds of variance-shared distance-constraint projection and
   the walk from SpineBase, as matrix products over all frames at once; every bone ends at
   the reference length.

Measured (``capture.bench.fusion``, salsa clip, 300 frames, a shared 2-core machine):
about 30 us per frame with eight sensors and 20 with four, a tenth of the live method.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from capture.fusion.model import Array, ReferenceModel
from capture.fusion.robust import (
    _BONE_CHILDREN,
    _BONE_DIFF,
    _BONE_INV_SIGMA,
    _BONE_PARENTS,
    _CUE,
    _CUE_NEEDS,
    _INCIDENCE_CHILD,
    _INCIDENCE_PARENT,
    _INCIDENT,
    _MIRROR,
    _PAIR_LEFT,
    _PAIR_RIGHT,
    _PAIRED,
    _PAIRED_INV_SIGMA,
    _PAIRED_MIRROR,
    _PATHS,
    _STATE_WEIGHT,
    ACCEL_Q,
    BACK_VIEW_EXTRA,
    BONE_CHECK_C,
    BONE_ITERATIONS,
    DEFAULT_DT_S,
    DISTANCE_GAIN_PER_M,
    FACING_LINE_SCALE_M,
    FORWARD_CUE_CLIP_M,
    GUARD_FLIP_M,
    LOST_S,
    MANOEUVRE_GAIN,
    MANOEUVRE_NIS,
    MAX_DT_S,
    MIN_BONE_VAR_M2,
    MIN_DISTANCE_GAIN,
    MIN_SCALE_M,
    REACQUIRE_S,
    REFERENCE_DISTANCE_M,
    ROBUST_ITERATIONS,
    SIGMA_M,
    SWAP_COST_CLIP,
    SWAP_COST_LOGIT,
    SWAP_MID_DEG,
    SWAP_STICKY_LOGIT,
    SWAP_WIDTH_DEG,
    TUKEY_C,
    UNKNOWN_BONE_VAR_M2,
    RobustFuserError,
    reference_bone_lengths,
    start_sign_evidence,
    toward_reference,
)
from capture.skeleton import (
    BONES,
    INFERRED,
    JOINT_COUNT,
    NOT_TRACKED,
    TRACKED,
    J,
)

BoolArray = npt.NDArray[np.bool_]
IndexArray = npt.NDArray[np.intp]
StateArray = npt.NDArray[np.uint8]
F32Array = npt.NDArray[np.float32]

# First-pass swap evidence: log-odds for a sensor's own facing (from its labels) against
# the consensus, at full strength once its shoulder + hip line is FACING_LINE_SCALE_M
# long. Larger than the live first-frame SWAP_FACING_LOGIT (6): it must outweigh the angle
# prior at its extremes (-10.5 at 0 degrees, +7.5 at 180) plus the hysteresis bonus, so
# that a front sensor reporting swapped labels is undone in the first pass too. The
# paired-joint label costs (+-40 in a clear case: against the first pass's fused pose in
# the second pass, against the sensor's own previous frame in both) outweigh it.
FIRST_PASS_FACING_LOGIT = 15.0
# The weighted median packs each candidate into one 64-bit integer key: its coordinate in
# micrometres (far below any tracker error; the median only starts the Tukey rounds,
# whose means use the exact coordinates) above WEIGHT_BITS bits of its median weight
# (in [0, 1], to one part in a million). A network of min/max operations then sorts the
# keys, and each sorted key still carries its weight.
MEDIAN_KEY_PER_M = 1e6
WEIGHT_BITS = 20
WEIGHT_LEVELS = (1 << WEIGHT_BITS) - 1
# Above every key: coordinates within COORD_LIMIT_M give keys below 2^54, and a key plus
# this still fits in 63 bits.
KEY_CEILING = 1 << 62
# Coordinates are clipped to this (m) before the invalid ones are zeroed, so that a NaN or
# an infinity from a sensor cannot leak into the sums; far beyond any studio.
COORD_LIMIT_M = 1e4
# Residual given to a bone that is not complete (its joints not both reported): larger
# than any real residual, so the bone check ignores it.
NO_BONE = 1e6
# Floors that keep divisions finite (weights, lengths); far below any real value. A joint
# counts as seen when its summed final weight exceeds WEIGHT_SEEN (the live threshold).
TINY = 1e-12
WEIGHT_SEEN = 1e-9
_CUBE_THIRD = 1.0 / 3.0  # white-acceleration position variance over tau: q tau^3 / 3
_JOINT_INV_TUKEY2 = (1.0 / (TUKEY_C * SIGMA_M) ** 2).astype(np.float32)
_MAX_INV_TUKEY2 = np.float32(1.0 / (TUKEY_C * MIN_SCALE_M) ** 2)
_BONE_INV_SIGMA32 = _BONE_INV_SIGMA.astype(np.float32)
_CUE_T = np.ascontiguousarray(_CUE.T, dtype=np.float32)  # (25, 4)
_CUE_NEEDS32 = _CUE_NEEDS.astype(np.float32)
# The facing's sign over a take (offline, so every frame's cue counts): changing it costs
# as much forward cue as 1.5 s at the live guard's threshold (GUARD_FLIP_M per vector)
# against the sign held. Noise in the feet of four sensors (an ankle's error is 7 cm, a foot
# offset 7-10 cm) can hold the cue backward for half a second; it rarely holds it for
# longer, and a real wrong sign keeps it backward for as long as it lasts.
SIGN_CHANGE_M_S = GUARD_FLIP_M * 1.5
# A take's start is held to face the reference sensor by this much cue (the two signs'
# scores differ by twice it). Under half the change cost, so that the take's first frames
# can never dodge the prior by a change of sign just after them: they take the sign the
# rest of the take settles on.
SIGN_START_PRIOR_M_S = SIGN_CHANGE_M_S / 4


# --- helpers --------------------------------------------------------------------------------


def _sorting_network(n: int) -> list[tuple[int, int]]:
    """Compare-exchange pairs ``(i, j)``, ``i < j``, that sort ``n`` values (Batcher's
    odd-even merge sort, built for the next power of two and pruned to indices below
    ``n``, as if padded with +inf, which never moves)."""
    size = 1
    while size < n:
        size *= 2
    pairs: list[tuple[int, int]] = []

    def merge(lo: int, hi: int, r: int) -> None:
        step = r * 2
        if step < hi - lo:
            merge(lo, hi, step)
            merge(lo + r, hi, step)
            pairs.extend((i, i + r) for i in range(lo + r, hi - r, step))
        else:
            pairs.append((lo, lo + r))

    def sort(lo: int, hi: int) -> None:
        if hi - lo >= 1:
            mid = lo + (hi - lo) // 2
            sort(lo, mid)
            sort(mid + 1, hi)
            merge(lo, hi, 1)

    sort(0, size - 1)
    return [(i, j) for i, j in pairs if j < n]


def weighted_median(values: npt.NDArray[np.floating], weights: npt.NDArray[np.floating]) -> Array:
    """Weighted median over axis 0 of ``values`` ``(S, ...)``; ``weights`` in [0, 1]
    broadcast to it.

    The lower weighted median: the smallest value whose cumulative weight reaches half the
    total, to about a micrometre (:data:`MEDIAN_KEY_PER_M`; float32 values above 16 m lose
    some of it). Where every weight is 0: the smallest value. ``|values|`` must stay
    within :data:`COORD_LIMIT_M`.
    """
    n = values.shape[0]
    shape = values.shape[1:]
    coords = np.rint(values * MEDIAN_KEY_PER_M).astype(np.int64)
    share = np.clip(weights, 0.0, 1.0)
    levels = np.rint(np.broadcast_to(share, values.shape) * WEIGHT_LEVELS).astype(np.int64)
    keys = np.left_shift(coords, WEIGHT_BITS) + levels
    rows = list(keys.reshape(n, -1))
    for i, j in _sorting_network(n):
        low = np.minimum(rows[i], rows[j])
        rows[j] = np.maximum(rows[i], rows[j])
        rows[i] = low
    total = levels.reshape(n, -1).sum(axis=0)
    cum = np.zeros_like(total)
    chosen = np.full_like(total, KEY_CEILING)
    for row in rows:
        cum += row & WEIGHT_LEVELS
        before = (2 * cum < total).astype(np.int64)
        chosen = np.minimum(chosen, row + before * KEY_CEILING)
    return np.asarray(np.right_shift(chosen, WEIGHT_BITS) / MEDIAN_KEY_PER_M).reshape(shape)


def _swap_scan(
    evidence: Array, flip: Array, decide: BoolArray, take_start: IndexArray
) -> BoolArray:
    """Swap decisions ``(T, S)`` from per-frame evidence and label continuity.

    As the live decision: swapped when ``evidence + sticky + cost > 0``, where ``sticky``
    is +-SWAP_STICKY_LOGIT for the previous decision and ``cost`` is the label cost of this
    frame against the previous one put right by its decision (here in the place of the
    prediction). ``flip`` is that cost against the previous frame's raw labels (positive:
    this frame's labels are the mirror of the previous frame's), so ``cost`` is ``flip``
    after an unswapped frame and ``-flip`` after a swapped one. Each frame thus maps the
    previous decision to the next by one of four rules (always swapped, never, keep,
    invert); a frame that does not depend on the previous decision resets the chain, and
    in between the decision is the last reset's value inverted once per "invert" frame,
    which a cumulative sum counts. A frame where the sensor does not see the body keeps
    the decision.
    """
    after_plain = evidence - SWAP_STICKY_LOGIT + flip > 0
    after_swapped = evidence + SWAP_STICKY_LOGIT - flip > 0
    after_plain &= decide
    after_swapped |= ~decide
    resets = after_plain == after_swapped
    inverts = np.cumsum(after_plain & ~after_swapped, axis=0)
    frames = np.arange(evidence.shape[0])[:, None]
    sensors = np.arange(evidence.shape[1])[None, :]
    last = np.maximum.accumulate(np.where(resets, frames, -1), axis=0)
    in_take = last >= take_start[:, None]
    value = after_plain[np.maximum(last, 0), sensors] & in_take
    # Inverts counted since the last reset, or since the take began.
    before_take = np.where(take_start > 0, take_start - 1, 0)[:, None]
    since = np.where(in_take, last, before_take)
    counted = inverts[since, sensors] * (in_take | (take_start[:, None] > 0))
    odd = (inverts - counted) % 2 == 1
    return np.asarray((value ^ odd) & decide)


def _label_flip(x: F32Array, valid: F32Array, trust_w: F32Array, times: Array) -> Array:
    """``(T, S)``: the live label-cost term of each frame's labels against the previous
    frame of the same sensor (raw labels both): positive where they are mirrored."""
    n = x.shape[2]
    out = np.zeros((n, x.shape[0]))
    if n < 2:
        return out
    step = np.diff(times)
    cand = x[:, :, 1:][..., _PAIRED]  # (S, 3, T-1, 14)
    prev = x[:, :, :-1]
    inv_sigma = _PAIRED_INV_SIGMA.astype(np.float32)
    direct = np.sqrt(np.square(cand - prev[..., _PAIRED]).sum(axis=1)) * inv_sigma
    crossed = np.sqrt(np.square(cand - prev[..., _PAIRED_MIRROR]).sum(axis=1)) * inv_sigma
    trust = trust_w[:, 1:, _PAIRED] * valid[:, :-1, _PAIRED] * valid[:, :-1, _PAIRED_MIRROR]
    margin = np.minimum(direct, SWAP_COST_CLIP) - np.minimum(crossed, SWAP_COST_CLIP)
    cost = SWAP_COST_LOGIT * (trust * margin).sum(axis=-1)  # (S, T-1)
    out[1:] = (cost * (step <= MAX_DT_S)).T
    return out


def _forward_fill_index(have: BoolArray, take_start: IndexArray) -> IndexArray:
    """``(T, K)``: the latest frame up to each frame (same take) where ``have``; -1 if none."""
    frames = np.arange(have.shape[0])[:, None]
    last = np.maximum.accumulate(np.where(have, frames, -1), axis=0)
    return np.asarray(np.where(last >= take_start[:, None], last, -1))


def _mirror(values: npt.NDArray[np.float32], swapped: F32Array) -> F32Array:
    """Mirror the joint labels (last axis) where ``swapped`` (1.0, broadcast) is set."""
    return np.asarray(values + swapped * (values[..., _MIRROR] - values), dtype=np.float32)


# --- takes, facing, swaps ------------------------------------------------------------------


def _takes(times: list[float], body: list[bool]) -> tuple[IndexArray, BoolArray, BoolArray]:
    """Per frame: the first frame of its take (-1: none), whether it has a skeleton, and
    whether facing is found afresh there (a take's start or a gap over REACQUIRE_S)."""
    n = len(times)
    take_start = np.full(n, -1, dtype=np.intp)
    fresh = np.zeros(n, dtype=bool)
    start = -1
    last_body = -math.inf
    starts: list[int] = [-1] * n
    for i in range(n):
        t = times[i]
        if body[i]:
            if start < 0:
                start = i
                fresh[i] = True
            elif t - last_body > REACQUIRE_S:
                fresh[i] = True
            last_body = t
        elif start >= 0 and t - last_body > LOST_S:
            start = -1
        starts[i] = start
    take_start[:] = starts
    return take_start, take_start >= 0, fresh


def _facing(
    x: F32Array,
    valid: F32Array,
    state_w: F32Array,
    times: list[float],
    fresh: BoolArray,
    starts: BoolArray,
    positions: Array,
) -> tuple[Array, F32Array]:
    """Facing ``(T, 2)`` (x, z) from the sensors, and each sensor's left-minus-right
    ``(S, 3, T)`` of its shoulders plus hips (complete pairs only).

    The axis is the sign-free consensus of the shoulder and hip lines, followed
    continuously from each fresh frame (a take's start or a reacquired body). Its sign is
    the most likely one over the whole take given the forward cue (:func:`_sign_path`): a
    take starts facing the reference sensor and a reacquired body as it faced before the
    gap, unless the cue says otherwise.
    """
    pairs = valid[..., _PAIR_LEFT] * valid[..., _PAIR_RIGHT]  # (S, T, 2)
    lr = (pairs[:, None] * (x[..., _PAIR_LEFT] - x[..., _PAIR_RIGHT])).sum(axis=-1)
    fx, fz = -lr[:, 2], lr[:, 0]
    mag = np.maximum(np.hypot(fx, fz), TINY)
    # Doubled angles (a line and its reverse agree), weighted by the line's length.
    c2 = ((fz * fz - fx * fx) / mag).sum(axis=0)
    s2 = (2.0 * fx * fz / mag).sum(axis=0)
    defined = (np.hypot(c2, s2) > TINY).tolist()
    doubled = np.arctan2(s2, c2).tolist()

    # The label-free forward cue of every sensor (the live rule), each vector weighted by
    # its joints' tracking-state weights (an inferred foot is a guess with 2.5x the error).
    vectors = np.matmul(x, _CUE_T)  # (S, 3, T, 4)
    complete = np.matmul(1.0 - valid, _CUE_NEEDS32) == 0  # (S, T, 4)
    cue_w = complete * np.exp(np.matmul(np.log(np.maximum(state_w, TINY)), _CUE_NEEDS32))
    length = np.sqrt(np.square(vectors).sum(axis=1))
    scale = cue_w * np.minimum(1.0, FORWARD_CUE_CLIP_M / np.maximum(length, TINY))
    cue = np.einsum("stc,sktc->kt", scale, vectors)  # (3, T)
    weight = cue_w.sum(axis=(0, 2)).tolist()
    cue_x = cue[0].tolist()
    cue_z = cue[2].tolist()
    flags = fresh.tolist()
    begins = starts.tolist()

    # Along the continuous axis: the cue (m per vector, times the frame's time step) and,
    # at each stretch's first frame with an axis, how its sign relates to what came before.
    n = len(times)
    axis = np.zeros((n, 2))
    evidence = np.zeros(n)
    link = np.ones(n)  # +-1: the sign that keeps the facing as it was; 0: a take's start
    angle = 0.0
    axis_on = False  # the axis is followed continuously since the last fresh frame
    anchored = False  # this stretch's sign has been tied to what came before
    start_pending = False
    previous: tuple[float, float] | None = None  # the axis at the last frame with one
    for i in range(n):
        if flags[i]:
            axis_on = anchored = False
            start_pending = bool(begins[i])
        if defined[i]:
            a = doubled[i]
            if axis_on:
                a = angle + math.remainder(a - angle, 2.0 * math.pi)
            angle = a
            axis_on = True
        sx, sz = math.sin(0.5 * angle), math.cos(0.5 * angle)
        axis[i] = sx, sz
        if not axis_on:
            continue
        along = (cue_x[i] * sx + cue_z[i] * sz) / weight[i] if weight[i] > 0 else 0.0
        if not anchored:
            anchored = True
            if start_pending:
                # The live start rule: a take faces the reference sensor (its T-pose) unless
                # the first frame's cue is clear and seen by enough sensors. Here that is
                # a prior, which the rest of the take's cue can still overturn.
                link[i] = 0.0
                joints = x[:, :, i].transpose(0, 2, 1).astype(np.float64)  # (S, 25, 3)
                known = valid[:, i] > 0
                side = toward_reference((sx, sz), joints, known, positions)
                seen = int(known.any(axis=1).sum())
                if start_sign_evidence(along, seen, x.shape[0], side) != along:
                    evidence[i] += side * SIGN_START_PRIOR_M_S
            elif previous is not None:  # reacquired: facing as it did before the gap
                link[i] = 1.0 if sx * previous[0] + sz * previous[1] >= 0.0 else -1.0
        dt = times[i] - times[i - 1] if i and times[i] > times[i - 1] else DEFAULT_DT_S
        evidence[i] += along * min(dt, MAX_DT_S)
        previous = (sx, sz)
    return axis * _sign_path(evidence, link)[:, None], np.asarray(lr, dtype=np.float32)


def _sign_path(evidence: Array, link: Array) -> Array:
    """The most likely signs ``(T,)`` (+-1) of the facing axis (Viterbi, two states).

    ``evidence[t]``: cue along the axis (m per vector times s; positive favours +1),
    gained by the state that agrees with it. ``link[t]``: +-1, the sign at t that keeps
    the previous frame's facing (any other costs SIGN_CHANGE_M_S); 0, no tie to the
    previous frame (a take's start). So a stretch facing the wrong way is overturned
    once its cue against the sign held exceeds SIGN_CHANGE_M_S, and it is overturned
    where it began, not half a second later.
    """
    n = evidence.size
    plus = minus = 0.0
    from_plus: list[tuple[bool, bool]] = [(True, False)] * n  # per state: came from +1?
    e_list = evidence.tolist()
    l_list = link.tolist()
    for i in range(n):
        e, tie = e_list[i], l_list[i]
        if tie == 0.0:  # a new take: both states start from the best so far
            best = plus >= minus
            came = (best, best)
            p_prev = m_prev = max(plus, minus)
        elif tie > 0:
            p_stay, p_swap = plus, minus - SIGN_CHANGE_M_S
            m_stay, m_swap = minus, plus - SIGN_CHANGE_M_S
            came = (p_stay >= p_swap, m_swap > m_stay)
            p_prev, m_prev = max(p_stay, p_swap), max(m_stay, m_swap)
        else:  # the facing keeps by the sign changing
            p_keep, p_other = minus, plus - SIGN_CHANGE_M_S
            m_keep, m_other = plus, minus - SIGN_CHANGE_M_S
            came = (p_other >= p_keep, m_keep >= m_other)
            p_prev, m_prev = max(p_keep, p_other), max(m_keep, m_other)
        from_plus[i] = came
        plus, minus = p_prev + e, m_prev - e
    signs = np.ones(n)
    state = plus >= minus
    for i in range(n - 1, -1, -1):
        signs[i] = 1.0 if state else -1.0
        state = from_plus[i][0 if state else 1]
    return signs


def _cos_view(x: F32Array, valid: F32Array, positions: Array, facing: Array) -> Array:
    """``(S, T)`` cosine between the facing and the direction to each sensor, seen from the
    frame's centre (the sensors' mean SpineMid, else their mean joint)."""
    mid = valid[:, :, J.SpineMid]  # (S, T)
    n_mid = mid.sum(axis=0)
    centre_mid = (mid[:, None] * x[..., J.SpineMid]).sum(axis=0) / np.maximum(n_mid, 1.0)
    centre_all = x.sum(axis=(0, 3)) / np.maximum(valid.sum(axis=(0, 2)), 1.0)
    centre = np.where(n_mid > 0, centre_mid, centre_all)  # (3, T)
    to_x = positions[:, 0, None] - centre[None, 0]
    to_z = positions[:, 2, None] - centre[None, 2]
    dot = to_x * facing[None, :, 0] + to_z * facing[None, :, 1]
    return np.asarray(np.clip(dot / np.maximum(np.hypot(to_x, to_z), 1e-9), -1.0, 1.0))


def _angle_prior(cos_view: Array) -> Array:
    """The live angle prior: log-odds that a sensor at this view angle reports swapped."""
    return np.asarray((np.degrees(np.arccos(cos_view)) - SWAP_MID_DEG) / SWAP_WIDTH_DEG)


def _label_cost(x: F32Array, trust_w: F32Array, ref: F32Array, ref_ok: BoolArray) -> Array:
    """``(S, T)`` the live label-cost term: direct minus crossed distance to ``ref``
    ``(3, T, 25)``, per paired joint in units of its error, clipped, weighted by trust."""
    cand = x[..., _PAIRED]  # (S, 3, T, 14)
    trust = trust_w[..., _PAIRED] * (ref_ok[:, _PAIRED] & ref_ok[:, _PAIRED_MIRROR])
    inv_sigma = _PAIRED_INV_SIGMA.astype(np.float32)
    direct = np.sqrt(np.square(cand - ref[..., _PAIRED]).sum(axis=1)) * inv_sigma
    crossed = np.sqrt(np.square(cand - ref[..., _PAIRED_MIRROR]).sum(axis=1)) * inv_sigma
    margin = np.minimum(direct, SWAP_COST_CLIP) - np.minimum(crossed, SWAP_COST_CLIP)
    return np.asarray(SWAP_COST_LOGIT * (trust * margin).sum(axis=-1), dtype=np.float64)


# --- fusion of many frames ----------------------------------------------------------------


def _fuse_frames(
    x: F32Array,
    valid: F32Array,
    state_w: F32Array,
    tracked_in: F32Array,
    positions: Array,
    cos_view: Array,
    lengths: Array,
) -> tuple[F32Array, F32Array, BoolArray]:
    """Robust location per frame and joint ``(3, T, 25)``, the summed final weights
    ``(T, 25)`` and whether a tracked report survived ``(T, 25)``.

    ``x`` ``(S, 3, T, 25)`` with labels put right and 0 where not ``valid``; ``valid``,
    ``state_w`` (the state weight, 0 where not valid) and ``tracked_in`` ``(S, T, 25)``.
    """
    # Inverse-variance weights: tracking state, view angle, distance (the live rules).
    pos = positions.astype(np.float32)
    off2 = np.square(x[:, 0] - pos[:, 0, None, None])
    off2 += np.square(x[:, 1] - pos[:, 1, None, None])
    off2 += np.square(x[:, 2] - pos[:, 2, None, None])
    dist_gain = np.maximum(
        np.float32(MIN_DISTANCE_GAIN),
        np.float32(1.0 - DISTANCE_GAIN_PER_M * REFERENCE_DISTANCE_M)
        + np.float32(DISTANCE_GAIN_PER_M) * np.sqrt(off2),
    )
    view_gain = (1.0 + (0.5 * BACK_VIEW_EXTRA) * (1.0 - cos_view)).astype(np.float32)
    w = state_w / np.square(view_gain[..., None] * dist_gain)

    # The bone check: a candidate whose every bone misses the reference length gets no
    # weight in the median (the live rule).
    vec = x[..., _BONE_CHILDREN] - x[..., _BONE_PARENTS]  # (S, 3, T, 24)
    complete = valid[..., _BONE_CHILDREN] * valid[..., _BONE_PARENTS]
    blen = np.sqrt(np.square(vec).sum(axis=1))
    resid = np.abs(blen - lengths.astype(np.float32)) * _BONE_INV_SIGMA32
    resid = resid * complete + (1.0 - complete) * np.float32(NO_BONE)
    padded = np.concatenate([resid, np.full((*resid.shape[:2], 1), NO_BONE, np.float32)], -1)
    best = padded[..., _INCIDENT[:, 0]]
    for col in range(1, _INCIDENT.shape[1]):
        best = np.minimum(best, padded[..., _INCIDENT[:, col]])
    u = np.minimum(best * np.float32(1.0 / BONE_CHECK_C), np.float32(1.0))
    plausible = np.square(1.0 - u * u) + (best >= NO_BONE)

    # Weighted coordinate-wise median over the sensors, then Tukey-biweight rounds.
    centre = weighted_median(x, (state_w * plausible)[:, None]).astype(np.float32)
    inv_scale2 = np.minimum(w * _JOINT_INV_TUKEY2, _MAX_INV_TUKEY2)
    robust_w = w
    total = w.sum(axis=0)
    for _ in range(ROBUST_ITERATIONS):
        d2 = np.square(x[:, 0] - centre[0])
        d2 += np.square(x[:, 1] - centre[1])
        d2 += np.square(x[:, 2] - centre[2])
        u2 = np.minimum(d2 * inv_scale2, np.float32(1.0))
        robust_w = w * np.square(1.0 - u2)
        total = robust_w.sum(axis=0)
        has = total > WEIGHT_SEEN
        inverse = has / np.maximum(total, np.float32(TINY))
        mean = (robust_w[:, None] * x).sum(axis=0) * inverse
        centre = mean + (~has) * centre
    tracked = (tracked_in * robust_w).max(axis=0) > 0
    return np.asarray(centre, dtype=np.float32), np.asarray(total, dtype=np.float32), tracked


# --- the temporal filter and the bones ------------------------------------------------------


def _line_fit(z: Array, info: Array, times: Array) -> tuple[Array, Array]:
    """Fit a line per joint and axis through frames t-1, t, t+1 and evaluate it at t.

    ``z`` ``(3, T, 25)`` fused joints, ``info`` ``(T, 25)`` their inverse variance per axis
    (0 where unseen). Returns the filtered joints and their inverse variance (the fit's
    weights summed).
    """
    n = z.shape[1]
    if n < 2:
        return z, info
    step = np.diff(times)
    step = np.where(step > 0, step, DEFAULT_DT_S)
    usable = (step <= MAX_DT_S)[:, None]
    seen = info > 0
    var = 1.0 / np.maximum(info, TINY)
    # Neighbour weights: their own variance plus the constant-velocity model's error.
    model = ACCEL_Q[None, :] * (step**3 * _CUBE_THIRD)[:, None]  # (T-1, 25)
    link = seen[:-1] & seen[1:] & usable
    w_prev = np.zeros_like(info)
    w_next = np.zeros_like(info)
    w_prev[1:] = link / (var[:-1] + model)
    w_next[:-1] = link / (var[1:] + model)
    tau_prev = np.zeros(n)
    tau_next = np.zeros(n)
    tau_prev[1:] = -step
    tau_next[:-1] = step
    z_prev = np.zeros_like(z)
    z_next = np.zeros_like(z)
    z_prev[:, 1:] = z[:, :-1]
    z_next[:, :-1] = z[:, 1:]

    # A manoeuvre: frame t far from the line through its neighbours (the live NIS rule).
    both = (w_prev > 0) & (w_next > 0)
    span = tau_next - tau_prev
    a = (tau_next / np.where(span > 0, span, 1.0))[:, None]  # interpolation weights
    b = 1.0 - a
    resid = z - (a * z_prev + b * z_next)
    expected = var + a * a / np.maximum(w_prev, TINY) + b * b / np.maximum(w_next, TINY)
    nis = np.square(resid).sum(axis=0) / (3.0 * expected)
    damp = 1.0 / (1.0 + MANOEUVRE_GAIN * np.maximum(0.0, nis - MANOEUVRE_NIS) * both)
    w_prev *= damp
    w_next *= damp

    # Weighted least squares line at tau = 0, as weights on the three frames.
    w0 = info
    sw = w0 + w_prev + w_next
    st = w_prev * tau_prev[:, None] + w_next * tau_next[:, None]
    stt = w_prev * tau_prev[:, None] ** 2 + w_next * tau_next[:, None] ** 2
    det = sw * stt - st * st
    line = det > 1e-9 * sw * stt
    inv_det = line / np.where(line, det, 1.0)
    c_prev = w_prev * (stt - st * tau_prev[:, None]) * inv_det
    c_next = w_next * (stt - st * tau_next[:, None]) * inv_det
    c_here = 1.0 - c_prev - c_next
    out = c_prev * z_prev + c_here * z + c_next * z_next
    return out, sw * seen


def _hold_unseen(
    y: Array, seen: BoolArray, live: BoolArray, take_start: IndexArray, t_pose: Array
) -> tuple[Array, BoolArray]:
    """Fill the joints nobody sees with their last seen offset from the parent (the root:
    its last position), in frames that have a skeleton.

    ``y`` ``(T, 25, 3)``. Returns the filled pose (a joint not seen yet in its take hangs
    off its parent with the reference T-pose's bone) and which joints are known (seen
    earlier in the take).
    """
    known = _forward_fill_index(seen, take_start) >= 0
    need = np.flatnonzero(live & ~seen.all(axis=1))
    if need.size == 0:
        return y, known
    out = y.copy()
    bone_seen = seen[:, _BONE_CHILDREN] & seen[:, _BONE_PARENTS]
    bone_last = _forward_fill_index(bone_seen, take_start)[need]  # (n, 24)
    vectors = y[:, _BONE_CHILDREN] - y[:, _BONE_PARENTS]
    held = vectors[np.maximum(bone_last, 0), np.arange(len(BONES))[None, :]]
    fallback = (t_pose[_BONE_CHILDREN] - t_pose[_BONE_PARENTS])[None]
    held = np.where((bone_last >= 0)[..., None], held, fallback)
    root_last = _forward_fill_index(seen[:, [J.SpineBase]], take_start)[need, 0]
    root = y[np.maximum(root_last, 0), J.SpineBase]
    # A take whose root was not seen yet: hang the pose from its first seen joint.
    anything = np.asarray(seen.any(axis=1, keepdims=True))
    any_last = _forward_fill_index(anything, take_start)[need, 0]
    frame = np.maximum(any_last, 0)
    first = np.argmax(seen[frame], axis=1)
    walked = np.einsum("jb,nbk->njk", _PATHS, held)
    anchor = y[frame, first] - walked[np.arange(need.size), first]
    root = np.where((root_last >= 0)[:, None], root, anchor)
    walked += root[:, None, :]
    out[need] = np.where(seen[need][..., None], y[need], walked)
    return out, known


def _bones(y: Array, var: Array, lengths: Array) -> Array:
    """All frames at the reference bone lengths: the live projection rounds and the walk.

    ``y`` ``(T, 25, 3)`` finite, ``var`` ``(T, 25)`` each joint's variance (it shares the
    corrections: the better known joint moves less), ``lengths`` ``(24,)``.
    """
    n = y.shape[0]
    bones = len(BONES)
    var_child = var[:, _BONE_CHILDREN].T  # (24, T)
    var_parent = var[:, _BONE_PARENTS].T
    total = var_child + var_parent
    share_parent = (var_parent / total)[:, None, :]  # (24, 1, T)
    share_child = (var_child / total)[:, None, :]
    target = lengths[:, None]
    pose = np.ascontiguousarray(y.transpose(1, 2, 0)).reshape(JOINT_COUNT, 3 * n)
    for _ in range(BONE_ITERATIONS):
        d = (_BONE_DIFF @ pose).reshape(bones, 3, n)
        length = np.sqrt(np.square(d).sum(axis=1)) + TINY  # (24, T)
        corr = (1.0 - target / length)[:, None, :] * d
        pose = pose + _INCIDENCE_PARENT @ (corr * share_parent).reshape(bones, 3 * n)
        pose = pose - _INCIDENCE_CHILD @ (corr * share_child).reshape(bones, 3 * n)
    d = (_BONE_DIFF @ pose).reshape(bones, 3, n)
    length = np.sqrt(np.square(d).sum(axis=1)) + TINY
    unit_bones = (d * (target / length)[:, None, :]).reshape(bones, 3 * n)
    out = (pose[J.SpineBase][None, :] + _PATHS @ unit_bones).reshape(JOINT_COUNT, 3, n)
    return np.ascontiguousarray(out.transpose(2, 0, 1))


# --- the whole recording -------------------------------------------------------------------


def fuse_robust_batch(
    sequence_joints: npt.ArrayLike,
    tracking: npt.ArrayLike,
    sensor_positions: npt.ArrayLike,
    sensor_forward: npt.ArrayLike,
    times_s: npt.ArrayLike,
    reference: ReferenceModel,
) -> tuple[Array, StateArray]:
    """Fuse a whole recording: joints ``(T, 25, 3)`` and states ``(T, 25)``.

    ``sequence_joints`` ``(T, S, 25, 3)`` world metres (NaN where a sensor has no value),
    ``tracking`` ``(T, S, 25)`` Kinect states, ``sensor_positions`` and ``sensor_forward``
    ``(S, 3)`` (the forward axes are checked but not used, as in the live method),
    ``times_s`` ``(T,)`` increasing. The output follows the live method's contract: every
    bone at the reference length, state 2 where a tracked report survived, 1 where inferred
    or held, 0 with NaN before a joint was seen and once the take is lost. Frame t uses
    frames up to t + 1, except for the facing's sign, which weighs the whole take. Raises
    :class:`~capture.fusion.robust.RobustFuserError` for arrays of the wrong shapes or
    states, or a reference without 24 positive bone lengths.
    """
    raw = np.asarray(sequence_joints, dtype=np.float64)
    states_in = np.asarray(tracking)
    positions = np.asarray(sensor_positions, dtype=np.float64)
    forward = np.asarray(sensor_forward, dtype=np.float64)
    times = np.asarray(times_s, dtype=np.float64)
    lengths = reference_bone_lengths(reference)
    _check(raw, states_in, positions, forward, times, lengths)
    n_frames, n_sensors = raw.shape[:2]
    out = np.full((n_frames, JOINT_COUNT, 3), np.nan)
    out_states = np.zeros((n_frames, JOINT_COUNT), dtype=np.uint8)
    if n_frames == 0 or n_sensors == 0:
        return out, out_states

    # Sensor-major arrays: x (S, 3, T, 25), per candidate (S, T, 25).
    x = np.ascontiguousarray(raw.transpose(1, 3, 0, 2), dtype=np.float32)
    states = np.ascontiguousarray(states_in.transpose(1, 0, 2)).astype(np.intp)
    valid_b = (states != NOT_TRACKED) & np.isfinite(x.sum(axis=1))
    valid = valid_b.astype(np.float32)
    x = np.fmin(np.fmax(x, -COORD_LIMIT_M), COORD_LIMIT_M) * valid[:, None]
    state_w = _STATE_WEIGHT.astype(np.float32)[states] * valid
    tracked_in = (states == TRACKED) * valid
    body = valid_b.any(axis=2).T  # (T, S)
    time_list = times.tolist()
    take_start, live, fresh = _takes(time_list, body.any(axis=1).tolist())
    decide = body & live[:, None]

    # Facing and the first pass of swap decisions, from the sensors alone.
    starts = fresh & (take_start == np.arange(n_frames))
    facing, lr = _facing(x, valid, state_w, time_list, fresh, starts, positions)
    cos_view = _cos_view(x, valid, positions, facing)
    prior = _angle_prior(cos_view)
    own = -lr[:, 2] * facing[None, :, 0] + lr[:, 0] * facing[None, :, 1]
    first = prior - FIRST_PASS_FACING_LOGIT * np.clip(own / FACING_LINE_SCALE_M, -1.0, 1.0)
    flip = _label_flip(x, valid, state_w, times)
    swapped1 = _swap_scan(first.T, flip, decide, take_start)

    def fuse(
        frames: IndexArray | slice, swapped: BoolArray
    ) -> tuple[F32Array, F32Array, BoolArray]:
        m = swapped.T.astype(np.float32)[..., None]  # (S, T, 1)
        return _fuse_frames(
            _mirror(x[:, :, frames], m[:, None]),
            _mirror(valid[:, frames], m),
            _mirror(state_w[:, frames], m),
            _mirror(tracked_in[:, frames], m),
            positions,
            cos_view[:, frames],
            lengths,
        )

    fused, weight, tracked = fuse(slice(None), swapped1)

    # Second pass: the live label cost against the first pass's fused pose, same continuity.
    second = prior + _label_cost(x, state_w, fused, weight > WEIGHT_SEEN)
    swapped = _swap_scan(second.T, flip, decide, take_start)
    redo = np.flatnonzero((swapped != swapped1).any(axis=1))
    if redo.size:
        fused[:, redo], weight[redo], tracked[redo] = fuse(redo, swapped[redo])

    # Temporal filter, joints nobody sees, bones.
    seen = (weight > WEIGHT_SEEN) & live[:, None]
    info = seen * (3.0 * weight / np.square(SIGMA_M))
    filtered, info_f = _line_fit(fused.astype(np.float64) * seen, info, times)
    filled, known = _hold_unseen(
        np.ascontiguousarray(filtered.transpose(1, 2, 0)), seen, live, take_start, reference.t_pose
    )
    var = np.where(
        seen, np.maximum(1.0 / np.maximum(info_f, TINY), MIN_BONE_VAR_M2), UNKNOWN_BONE_VAR_M2
    )
    constrained = _bones(filled, var, lengths)

    show = known & live[:, None]
    out = np.where(show[..., None], constrained, np.nan)
    out_states = np.where(tracked & seen, TRACKED, np.where(show, INFERRED, NOT_TRACKED)).astype(
        np.uint8
    )
    return out, out_states


def _check(
    raw: Array,
    states: npt.NDArray[np.generic],
    positions: Array,
    forward: Array,
    times: Array,
    lengths: Array,
) -> None:
    """Raise :class:`RobustFuserError` unless the arrays fit together."""
    if raw.ndim != 4:
        raise RobustFuserError(
            f"sequence_joints must be (T, S, {JOINT_COUNT}, 3), got shape {raw.shape}"
        )
    n_frames, n_sensors = raw.shape[:2]
    if (
        raw.shape[2:] != (JOINT_COUNT, 3)
        or states.shape != (n_frames, n_sensors, JOINT_COUNT)
        or positions.shape != (n_sensors, 3)
        or forward.shape != (n_sensors, 3)
        or times.shape != (n_frames,)
    ):
        raise RobustFuserError(
            f"fuse_robust_batch needs joints (T, S, {JOINT_COUNT}, 3), tracking (T, S, "
            f"{JOINT_COUNT}), sensor_positions and sensor_forward (S, 3), times_s (T,); got "
            f"{raw.shape}, {states.shape}, {positions.shape}, {forward.shape}, {times.shape}"
        )
    if states.size and (int(states.max()) > TRACKED or int(states.min()) < NOT_TRACKED):
        raise RobustFuserError(
            f"tracking states must be {NOT_TRACKED}, {INFERRED} or {TRACKED} (Kinect SDK); "
            f"got values from {int(states.min())} to {int(states.max())}"
        )
    if n_frames > 1 and not (np.diff(times) >= 0).all():
        raise RobustFuserError("times_s must not decrease (frames in time order)")
