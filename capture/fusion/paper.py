"""Posture reconstruction after section V of Kim, Baek and Bae (ETRI Journal, 2017).

:class:`PaperFuser` turns the synchronized, calibrated skeletons of every sensor (one
:class:`~capture.fusion.model.SensorView` per instant, in time order) into one skeleton of the
19 reconstruction joints (:data:`~capture.skeleton.RECONSTRUCTION_JOINTS`), in four stages
that follow the skeleton from its root outward:

1. **Centre** (SpineBase, HipLeft, HipRight). Every sensor that tracks all three offers a
   candidate triangle. Its hips are put in the previous frame's left/right order, its side
   lengths are compared with the reference model's triangle, and candidates whose sides
   differ by more than :data:`TRIANGLE_TOLERANCE` are rejected; the centre is the mean of
   the accepted triangles, the hips then put at their bone length from the SpineBase.
2. **Torso chain** (SpineMid, SpineShoulder, Neck, Head and the two shoulders). Per joint
   the candidates within :data:`TORSO_INLIER_RADIUS_M` of their component-wise median are
   averaged; the joint is then moved to its bone length along the direction from its
   (already reconstructed) parent.
3. **Limbs** (elbows, knees, wrists, ankles, hands). The left and right candidates of all
   sensors are pooled and split into two clusters by 2-means; eq. 8 decides which
   cluster is the left side by matching the clusters against the previous frame's left
   and right parents; eq. 9 picks, within each side, the candidate whose bone (parent to
   joint) turned least since the previous frame; the joint is moved to its bone length.
4. **Gaps.** A joint no sensor tracks is blended from frames t-2 and t-1: its bone vector
   is extrapolated linearly in time and hung, at its bone length, from the current parent.

Every reconstructed bone has the reference model's length. The six joints the paper
leaves out (hand tips, thumbs, feet) are output as NaN with state 0.

Readings of the paper
---------------------
Where section V is brief, these readings are taken (the most literal one each time):

- *Candidates* are the joints a sensor reports as **tracked**. A joint no sensor tracks
  (inferred or missing everywhere) is one "nobody tracks" and is blended from the two
  previous frames, so the SDK's inferred guesses are not used, with one exception: on a
  take's first frame, with nothing to blend from, the SpineBase may come from any report of
  it and a joint nobody tracks takes the reference pose's bone direction.
- *Centre triangle*: a candidate is one sensor's (SpineBase, HipLeft, HipRight); the
  comparison with the reference is the largest relative difference of its three side
  lengths (``|l / l_ref - 1|``). The accepted candidates are averaged; when every candidate
  is rejected, the most similar one is kept. Side lengths cannot tell a left hip from a
  right one, so a candidate's hips are first put in the previous frame's left/right order
  (eq. 8's matching against the previous frame, applied to the centre).
- *Torso chain*: "the mean of candidates within a threshold" is taken around the
  component-wise median of the candidates (robust, and needs no history). The shoulders
  belong to this group: their parent is the SpineShoulder for both sides, so eq. 8's
  matching against left and right parents cannot separate them; like the hips, a sensor's
  shoulder pair is put in the previous frame's left/right order, and a sensor reporting
  only one shoulder offers no shoulder candidate.
- *k-means (k = 2)* runs on the pooled candidates of a left/right joint pair (both labels,
  all sensors), seeded with the two candidates farthest apart and iterated until no
  candidate changes cluster (at most :data:`KMEANS_MAX_ITERATIONS` rounds).
- *Eq. 8*: of the two ways to give the clusters to the sides, the one with the smaller
  summed distance from the cluster centroids to the previous frame's left and right parent
  joints wins.
- *Eq. 9*: a candidate's rotation change is the angle between its bone (from the parent
  reconstructed in this frame) and the same bone in the previous frame; the candidate with
  the least angle is the joint. It is a selection, not an average.
- *Blending from t-2 and t-1*: linear extrapolation of the bone vector (of the position,
  for the SpineBase), scaled by the time since t-1 over the time from t-2 to t-1 (at most
  :data:`BLEND_MAX_TIME_RATIO`); with only one previous frame the bone is held.
- *First frame*: the "previous frame" is the reference T-pose (the calibration pose a take
  starts from, facing the front sensor), moved to the current SpineBase.

Beyond the paper: the left/right order of the hips and shoulders is taken from the
previous frame's hip-to-hip **plus** shoulder-to-shoulder axis, not the hips' alone. The
hips are only 10-17 cm apart, against a tracker error of several centimetres per joint;
with few sensors the fused hip axis can swing through zero and lock the whole lower body
onto the wrong sides (seen with four sensors on the PRECOG kicks: 59 mm mean joint error
with the combined axis, 87 mm with the hips' alone).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from capture.arrays import FloatArray
from capture.errors import CaptureError
from capture.fusion.model import FusedFrame, ReferenceModel, SensorView, empty_frame
from capture.skeleton import INFERRED, JOINT_COUNT, PARENTS, RECONSTRUCTION_JOINTS, TRACKED
from capture.skeleton import Joint as J

Mask = npt.NDArray[np.bool_]
Counts = npt.NDArray[np.int64]
States = npt.NDArray[np.uint8]
Index = npt.NDArray[np.intp]

# A candidate centre triangle is rejected when one of its sides differs from the reference
# triangle's by more than this share. The sides are short (about 10, 10 and 17 cm on a
# 1.75 m adult) against the tracker's hip error of a few cm, so normal noise already moves
# them by a third; 0.5 keeps those and rejects triangles with an outlier or a collapsed hip.
TRIANGLE_TOLERANCE = 0.5
# Torso candidates farther than this from the candidates' median are left out of the mean:
# about three times the tracker's torso error seen from the side (2.5 cm x 1.4), well
# inside the 30 cm of a gross outlier.
TORSO_INLIER_RADIUS_M = 0.10
# 2-means stops when no candidate changes cluster, or after this many rounds (two clusters
# of at most 16 points settle in two or three).
KMEANS_MAX_ITERATIONS = 8
# Blending: the time step from t-1 to t is at most this many times that from t-2 to t-1
# (a take resumed after a long gap does not fling the limbs).
BLEND_MAX_TIME_RATIO = 2.0
# Vectors shorter than this have no direction (a candidate on top of its parent).
MIN_NORM_M = 1e-9


class PaperFuserError(CaptureError, RuntimeError):
    """The fuser was used out of order (a step before any reset)."""


_SB, _HL, _HR = int(J.SpineBase), int(J.HipLeft), int(J.HipRight)
_SL, _SR = int(J.ShoulderLeft), int(J.ShoulderRight)
_CENTER: Index = np.array([_SB, _HL, _HR], dtype=np.intp)
_HIPS: Index = np.array([_HL, _HR], dtype=np.intp)
# The torso chain in parent-before-child order; the shoulders are its last two rows.
_TORSO: Index = np.array(
    [J.SpineMid, J.SpineShoulder, J.Neck, J.Head, J.ShoulderLeft, J.ShoulderRight],
    dtype=np.intp,
)
_TORSO_ROWS: tuple[tuple[int, int, int], ...] = tuple(
    (row, int(j), PARENTS[int(j)]) for row, j in enumerate(_TORSO)
)
_SHOULDER_ROWS = [4, 5]  # rows of ShoulderLeft, ShoulderRight in _TORSO
_SL_ROW, _SR_ROW = _SHOULDER_ROWS
_SHOULDER_SWAP = [0, 1, 2, 3, 5, 4]
# Limb pairs (left, right), root outward. The rows of a level have their parents
# reconstructed once the levels before it are done.
_LIMB_JOINTS: Index = np.array(
    [
        [J.ElbowLeft, J.ElbowRight],
        [J.KneeLeft, J.KneeRight],
        [J.WristLeft, J.WristRight],
        [J.AnkleLeft, J.AnkleRight],
        [J.HandLeft, J.HandRight],
    ],
    dtype=np.intp,
)
_LIMB_PARENTS: Index = np.array([[PARENTS[j] for j in row] for row in _LIMB_JOINTS], np.intp)
# One row per limb joint (left, right alternating), and the rows of each level.
_LIMB_FLAT: Index = _LIMB_JOINTS.ravel()
_LIMB_FLAT_PARENTS: Index = _LIMB_PARENTS.ravel()
_LIMB_LEVELS: tuple[slice, ...] = (slice(0, 4), slice(4, 8), slice(8, 10))
_ROWS: Index = np.arange(len(_LIMB_FLAT), dtype=np.intp)
_LIMB_LEFT: Index = _LIMB_JOINTS[:, 0].copy()
_LIMB_RIGHT: Index = _LIMB_JOINTS[:, 1].copy()
# Parent of every joint, the root its own (its "bone" is then its position's change).
_PARENT_OR_SELF: Index = np.array([max(p, 0) for p in PARENTS], dtype=np.intp)


def _norms(v: FloatArray) -> FloatArray:
    return np.asarray(np.sqrt(np.einsum("...d,...d->...", v, v)), dtype=np.float64)


def _hang(
    parents: FloatArray, vectors: FloatArray, lengths: FloatArray, fallback: FloatArray
) -> FloatArray:
    """``parents + lengths * unit(vectors)`` per row; ``fallback`` unit vectors where a
    vector is too short to have a direction."""
    n = _norms(vectors)[:, None]
    use = n > MIN_NORM_M
    unit = np.where(use, vectors / np.where(use, n, 1.0), fallback)
    return np.asarray(parents + lengths[:, None] * unit, dtype=np.float64)


def triangle_sides(triangles: FloatArray) -> FloatArray:
    """Side lengths ``(n, 3)`` of centre triangles ``(n, 3, 3)`` (SpineBase, HipLeft,
    HipRight): SpineBase-HipLeft, SpineBase-HipRight, HipLeft-HipRight."""
    a = triangles[:, 1] - triangles[:, 0]
    b = triangles[:, 2] - triangles[:, 0]
    c = triangles[:, 1] - triangles[:, 2]
    squared = np.stack([(a * a).sum(-1), (b * b).sum(-1), (c * c).sum(-1)], axis=1)
    return np.asarray(np.sqrt(squared), dtype=np.float64)


def choose_center(
    triangles: FloatArray, side_axis: FloatArray, reference_sides: FloatArray
) -> tuple[FloatArray, Mask]:
    """The centre joints (SpineBase, HipLeft, HipRight) ``(3, 3)`` from candidate triangles.

    ``triangles`` ``(n, 3, 3)``, one per sensor; each candidate's hips are first put in the
    order of ``side_axis`` (the previous frame's right-to-left axis), then compared with
    ``reference_sides`` (the reference triangle's :func:`triangle_sides`): candidates with
    a side more than :data:`TRIANGLE_TOLERANCE` off are rejected, the rest averaged; if all
    are rejected the most similar one is kept. Returns the centre and the accepted mask.
    """
    tri = triangles.copy()
    flip = ((tri[:, 1] - tri[:, 2]) @ side_axis) < 0.0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    mismatch = np.abs(triangle_sides(tri) / reference_sides - 1.0).max(axis=1)
    accept = mismatch <= TRIANGLE_TOLERANCE
    if not accept.any():
        accept = mismatch == mismatch.min()
    return np.asarray(tri[accept].mean(axis=0), dtype=np.float64), accept


def robust_mean(candidates: FloatArray, mask: Mask) -> tuple[FloatArray, Counts]:
    """Per joint, the mean of the candidates near their component-wise median.

    ``candidates`` ``(S, K, 3)``, ``mask`` ``(S, K)``. Candidates farther than
    :data:`TORSO_INLIER_RADIUS_M` from the median are left out (the median itself stands
    when none is near). Returns the estimates ``(K, 3)`` (NaN where a joint has no
    candidate) and the number of candidates per joint ``(K,)``.
    """
    s, k = mask.shape
    count = mask.sum(axis=0)
    ranked = np.sort(np.where(mask[..., None], candidates, np.nan), axis=0)  # NaN last
    cols = np.arange(k)
    lo = ranked[np.maximum(count - 1, 0) // 2, cols]
    hi = ranked[np.minimum(count // 2, s - 1), cols]
    median = 0.5 * (lo + hi)
    d = candidates - median[None]
    near = mask & ((d * d).sum(axis=-1) <= TORSO_INLIER_RADIUS_M**2)
    n_near = near.sum(axis=0)
    mean = np.where(near[..., None], candidates, 0.0).sum(axis=0) / np.maximum(n_near, 1)[:, None]
    return np.where((n_near > 0)[:, None], mean, median), count


def two_means(points: FloatArray, mask: Mask) -> tuple[Mask, FloatArray, Counts]:
    """2-means on each row of ``points`` ``(R, N, 3)``, over the entries where ``mask``.

    Seeded with the two valid points farthest apart, iterated until no point changes
    cluster. Returns ``in_second`` ``(R, N)`` (True: in cluster 1; False where not
    ``mask``), the centroids ``(R, 2, 3)`` and the cluster sizes ``(R, 2)``.
    """
    rows, n = mask.shape
    pts = np.where(mask[..., None], points, 0.0)
    diff = pts[:, :, None, :] - pts[:, None, :, :]
    d2 = np.where(
        mask[:, :, None] & mask[:, None, :], np.einsum("rijd,rijd->rij", diff, diff), -1.0
    )
    flat = d2.reshape(rows, n * n).argmax(axis=1)
    r = np.arange(rows)
    c0 = pts[r, flat // n]
    c1 = pts[r, flat % n]
    weights = mask.astype(np.float64)
    total = np.einsum("rn,rnd->rd", weights, pts)
    n_all = mask.sum(axis=1)
    in_second = np.zeros((rows, n), dtype=np.bool_)
    n1 = np.zeros(rows, dtype=np.int64)
    for iteration in range(KMEANS_MAX_ITERATIONS):
        # Nearer to c1 than to c0  <=>  p . (c1 - c0) > (|c1|^2 - |c0|^2) / 2.
        threshold = 0.5 * (np.einsum("rd,rd->r", c1, c1) - np.einsum("rd,rd->r", c0, c0))
        new = mask & (np.einsum("rnd,rd->rn", pts, c1 - c0) > threshold[:, None])
        if iteration > 0 and not (new ^ in_second).any():
            break
        in_second = new
        n1 = new.sum(axis=1)
        s1 = np.einsum("rn,rnd->rd", new.astype(np.float64), pts)
        n0 = n_all - n1
        c1 = np.where((n1 > 0)[:, None], s1 / np.maximum(n1, 1)[:, None], c1)
        c0 = np.where((n0 > 0)[:, None], (total - s1) / np.maximum(n0, 1)[:, None], c0)
    counts = np.stack([n_all - n1, n1], axis=1)
    return in_second, np.stack([c0, c1], axis=1), counts


def assign_sides(centroids: FloatArray, counts: Counts, prev_parents: FloatArray) -> Mask:
    """Eq. 8: per row, True where cluster 1 is the **left** side (cluster 0 the right).

    ``centroids`` ``(R, 2, 3)``, ``counts`` ``(R, 2)``, ``prev_parents`` ``(R, 2, 3)``: the
    previous frame's left and right parent joint. Of the two ways to give the clusters to
    the sides, the one with the smaller summed centroid-to-parent distance wins; an empty
    cluster adds nothing.
    """
    to_parent = centroids[:, :, None, :] - prev_parents[:, None, :, :]  # (R, cluster, side, 3)
    d = _norms(to_parent) * (counts > 0)[:, :, None]
    straight = d[:, 0, 0] + d[:, 1, 1]  # cluster 0 left, cluster 1 right
    crossed = d[:, 0, 1] + d[:, 1, 0]
    return np.asarray(crossed < straight)


def least_rotation(bones: FloatArray, mask: Mask, prev_bones: FloatArray) -> Index:
    """Eq. 9: per row, the index of the candidate whose bone turned least since t-1.

    ``bones`` ``(R, N, 3)``: each candidate minus the parent joint reconstructed in this
    frame; ``mask`` ``(R, N)``: the candidates of the row's side; ``prev_bones`` ``(R, 3)``:
    the bone (parent to joint) in the previous frame. The rotation change is the angle
    between a candidate's bone and the previous bone; the least angle is the largest cosine
    (the previous bone's length is the same for the whole row, so it is left out). Rows
    without candidates get index 0.
    """
    dots = np.einsum("rnd,rd->rn", bones, prev_bones)
    lengths = np.sqrt(np.maximum(np.einsum("rnd,rnd->rn", bones, bones), MIN_NORM_M**2))
    return np.asarray(np.where(mask, dots / lengths, -np.inf).argmax(axis=1), dtype=np.intp)


class PaperFuser:
    """Kim, Baek and Bae's posture reconstruction (section V); see the module docstring.

    ``reset(reference)`` takes the performer's T-pose model (bone lengths, the centre
    triangle) and forgets the previous frames; ``step(view)`` reconstructs one instant.
    Joints come out ``TRACKED`` where some sensor tracked them and ``INFERRED`` where they
    were blended from the previous frames (or, on a take's first frame, taken from the
    reference pose). A step with no SpineBase at all, before any frame was reconstructed,
    returns an empty frame.
    """

    name = "paper"

    def __init__(self) -> None:
        self._reference: ReferenceModel | None = None
        self._t_pose = np.zeros((JOINT_COUNT, 3))
        self._lengths = np.zeros(JOINT_COUNT)
        self._ref_dirs = np.zeros((JOINT_COUNT, 3))
        self._ref_sides = np.ones(3)
        self._prev: FloatArray | None = None
        self._prev2: FloatArray | None = None
        self._prev_time = 0.0
        self._prev2_time = 0.0

    def reset(self, reference: ReferenceModel) -> None:
        t_pose = np.asarray(reference.t_pose, dtype=np.float64)
        self._reference = reference
        self._t_pose = t_pose
        self._lengths = np.zeros(JOINT_COUNT)
        self._ref_dirs = np.zeros((JOINT_COUNT, 3))
        for j in RECONSTRUCTION_JOINTS:
            p = PARENTS[j]
            if p >= 0:
                self._lengths[j] = reference.bone_length(p, j)
                bone = t_pose[j] - t_pose[p]
                self._ref_dirs[j] = bone / max(float(np.linalg.norm(bone)), MIN_NORM_M)
        self._ref_sides = np.maximum(triangle_sides(t_pose[_CENTER][None])[0], MIN_NORM_M)
        self._prev = None
        self._prev2 = None

    def step(self, view: SensorView) -> FusedFrame:
        if self._reference is None:
            raise PaperFuserError("PaperFuser.step before reset: call reset(reference) first")
        joints = np.asarray(view.joints, dtype=np.float64).reshape(-1, JOINT_COUNT, 3)
        tracking = np.asarray(view.tracking).reshape(-1, JOINT_COUNT)
        if len(joints) == 0:  # no sensor reported: as if one sensor saw nothing
            joints = np.full((1, JOINT_COUNT, 3), np.nan)
            tracking = np.zeros((1, JOINT_COUNT), dtype=np.uint8)
        finite: Mask = np.asarray(np.isfinite(joints).all(axis=-1))
        tracked: Mask = finite & (tracking == TRACKED)
        out = np.full((JOINT_COUNT, 3), np.nan)
        states = np.zeros(JOINT_COUNT, dtype=np.uint8)
        blended = self._blended_bones(view.time_s)

        if not self._center(joints, tracked, finite, blended, out, states):
            return empty_frame(view.time_s)
        prev = (
            self._prev if self._prev is not None else self._t_pose + (out[_SB] - self._t_pose[_SB])
        )
        self._torso(joints, tracked, blended, out, states)
        self._limbs(joints, tracked, prev, blended, out, states)

        self._prev2, self._prev2_time = self._prev, self._prev_time
        self._prev, self._prev_time = out, view.time_s
        return FusedFrame(view.time_s, out.copy(), states)

    # -- the stages ------------------------------------------------------------------------

    def _center(
        self,
        joints: FloatArray,
        tracked: Mask,
        finite: Mask,
        blended: FloatArray,
        out: FloatArray,
        states: States,
    ) -> bool:
        complete = tracked[:, _CENTER].all(axis=1)
        if complete.any():
            center, _ = choose_center(
                joints[complete][:, _CENTER], self._side_axis(), self._ref_sides
            )
            out[_SB] = center[0]
            hip_vectors = center[1:] - center[0]
            states[_CENTER] = TRACKED
        else:
            # Nobody tracks the centre: blended, or on a first frame any report of the root.
            if self._prev is not None:
                out[_SB] = blended[_SB]
            elif finite[:, _SB].any():
                out[_SB] = joints[finite[:, _SB], _SB].mean(axis=0)
            else:
                return False
            hip_vectors = blended[_HIPS]
            states[_CENTER] = INFERRED
        out[_HIPS] = _hang(out[_SB][None], hip_vectors, self._lengths[_HIPS], self._ref_dirs[_HIPS])
        return True

    def _torso(
        self,
        joints: FloatArray,
        tracked: Mask,
        blended: FloatArray,
        out: FloatArray,
        states: States,
    ) -> None:
        cand = joints[:, _TORSO]  # (S, 6, 3), a copy
        mask = tracked[:, _TORSO]
        pair = mask[:, _SL_ROW] & mask[:, _SR_ROW]
        mask[:, _SHOULDER_ROWS] = pair[:, None]
        flip = pair & (((cand[:, _SL_ROW] - cand[:, _SR_ROW]) @ self._side_axis()) < 0.0)
        cand[flip] = cand[flip][:, _SHOULDER_SWAP]
        estimate, count = robust_mean(cand, mask)

        # The chain is sequential and short: plain floats beat small-array calls here.
        est = estimate.tolist()
        seen = (count > 0).tolist()
        fallback = blended.tolist()
        pos = out.tolist()
        for row, j, p in _TORSO_ROWS:
            px, py, pz = pos[p]
            if seen[row]:
                vx, vy, vz = est[row][0] - px, est[row][1] - py, est[row][2] - pz
            else:
                vx, vy, vz = fallback[j]
            n = math.sqrt(vx * vx + vy * vy + vz * vz)
            if n <= MIN_NORM_M:
                vx, vy, vz = self._ref_dirs[j].tolist()
                n = 1.0
            scale = float(self._lengths[j]) / n
            pos[j] = [px + scale * vx, py + scale * vy, pz + scale * vz]
        out[_TORSO] = [pos[j] for j in _TORSO]
        states[_TORSO] = np.where(count > 0, TRACKED, INFERRED)

    def _limbs(
        self,
        joints: FloatArray,
        tracked: Mask,
        prev: FloatArray,
        blended: FloatArray,
        out: FloatArray,
        states: States,
    ) -> None:
        # Both labels of every pair, all sensors pooled: (rows, 2S, 3), left labels first.
        pooled = np.concatenate([joints[:, _LIMB_LEFT], joints[:, _LIMB_RIGHT]]).transpose(1, 0, 2)
        mask = np.concatenate([tracked[:, _LIMB_LEFT], tracked[:, _LIMB_RIGHT]]).T
        in_second, centroids, counts = two_means(pooled, mask)
        second_is_left = assign_sides(centroids, counts, prev[_LIMB_PARENTS])
        left = mask & (in_second == second_is_left[:, None])
        # One row per joint from here on (left, right, left, right, ...).
        sides = np.stack([left, mask & ~left], axis=1).reshape(-1, mask.shape[1])
        seen: Mask = np.asarray(sides.any(axis=1))
        cands = np.repeat(pooled, 2, axis=0)
        prev_bones = prev[_LIMB_FLAT] - prev[_LIMB_FLAT_PARENTS]
        lengths = self._lengths[_LIMB_FLAT]
        for level in _LIMB_LEVELS:
            jts = _LIMB_FLAT[level]
            parents_now = out[_LIMB_FLAT_PARENTS[level]]
            bones = cands[level] - parents_now[:, None, :]
            best = least_rotation(bones, sides[level], prev_bones[level])
            chosen = bones[_ROWS[: len(best)], best]
            vectors = np.where(seen[level, None], chosen, blended[jts])
            norm = np.sqrt(np.maximum(np.einsum("rd,rd->r", vectors, vectors), MIN_NORM_M**2))
            out[jts] = parents_now + (lengths[level] / norm)[:, None] * vectors
        states[_LIMB_FLAT] = np.where(seen, TRACKED, INFERRED)

    # -- history ---------------------------------------------------------------------------

    def _side_axis(self) -> FloatArray:
        """The previous frame's right-to-left axis: hip to hip plus shoulder to shoulder
        (the reference pose's on a take's first frame)."""
        j = self._prev if self._prev is not None else self._t_pose
        return np.asarray(j[_HL] - j[_HR] + j[_SL] - j[_SR], dtype=np.float64)

    def _blended_bones(self, time_s: float) -> FloatArray:
        """Every joint's bone vector extrapolated from frames t-2 and t-1 ``(25, 3)``; for
        the SpineBase its extrapolated position.

        With one previous frame its bones are held; with none, the reference directions.
        """
        if self._prev is None:
            return self._ref_dirs
        last = self._prev - self._prev[_PARENT_OR_SELF]
        last[_SB] = self._prev[_SB]
        if self._prev2 is None:
            return np.asarray(last, dtype=np.float64)
        before = self._prev2 - self._prev2[_PARENT_OR_SELF]
        before[_SB] = self._prev2[_SB]
        span = self._prev_time - self._prev2_time
        ratio = 1.0 if span <= 0.0 else (time_s - self._prev_time) / span
        ratio = min(max(ratio, 0.0), BLEND_MAX_TIME_RATIO)
        return np.asarray(last + ratio * (last - before), dtype=np.float64)
