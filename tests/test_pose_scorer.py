"""The pose scorer (``scoring.pose*``), the student's scale and the scorers' interface."""

from __future__ import annotations

import numpy as np
import pytest

from capture.clip import MotionClip, clip_from_positions
from capture.geometry import yaw_rotation
from capture.skeleton import Joint as J
from scoring.errors import ScoringError
from scoring.features import FEATURE_NAMES
from scoring.pose import POINT_COUNT, frame_pose_points, limb_distances, pose_points
from scoring.pose_live import PoseLiveScorer
from scoring.pose_session import compare_poses, move_scores, move_windows, score_pose_session
from scoring.scale import SCALE_R50, distance_of, fit_scale, score_of
from scoring.scorers import DEFAULT_SCORER, SCORERS, scorer_named


def moved(
    clip: MotionClip, shift_m: tuple[float, float, float], yaw: float, scale: float
) -> MotionClip:
    """The same motion elsewhere in the room, turned about the vertical, and resized about
    the spine base: what another performer of another size in another place would be."""
    pos = clip.positions_m.astype(np.float64)
    base = pos[:, J.SpineBase : J.SpineBase + 1]
    out = (pos - base) * scale @ yaw_rotation(yaw).T + base + np.asarray(shift_m)
    return clip.with_positions(out.astype(np.float32))


def with_arm_raised(clip: MotionClip, start: int, stop: int) -> MotionClip:
    """The left arm held straight up over frames ``start``-``stop`` (a wrong move)."""
    pos = clip.positions_m.astype(np.float64).copy()
    for k in range(start, stop):
        shoulder = pos[k, J.ShoulderLeft]
        for joint, up in ((J.ElbowLeft, 0.28), (J.WristLeft, 0.55), (J.HandLeft, 0.62)):
            pos[k, joint] = shoulder + np.array([0.0, up, 0.0])
    return clip.with_positions(pos.astype(np.float32))


def test_the_frame_form_of_the_points_is_the_batch_form(precog_kicks: MotionClip) -> None:
    pos = precog_kicks.positions_m.astype(np.float64)
    batch = pose_points(pos, 1.3, 0.4)
    frames = np.stack([frame_pose_points(p, 1.3, 0.4) for p in pos])
    assert batch.shape == (pos.shape[0], POINT_COUNT, 3)
    np.testing.assert_allclose(frames, batch, atol=1e-12)


def test_place_facing_and_size_do_not_count(precog_kicks: MotionClip) -> None:
    same = score_pose_session(precog_kicks, precog_kicks)
    assert same.overall_pct == pytest.approx(100.0, abs=1e-6)
    other = score_pose_session(precog_kicks, moved(precog_kicks, (1.2, 0.0, -0.7), 0.9, 1.15))
    assert other.overall_pct > 99.9
    assert min(other.per_limb_pct.values()) > 99.9


def test_a_wrong_arm_costs_that_arm_most(precog_kicks: MotionClip) -> None:
    n = precog_kicks.frame_count
    wrong = score_pose_session(precog_kicks, with_arm_raised(precog_kicks, n // 3, n // 2))
    limbs = wrong.per_limb_pct
    assert min(limbs, key=lambda k: limbs[k]) == "left_arm"
    assert all(limbs["left_arm"] < v - 10.0 for k, v in limbs.items() if k != "left_arm")
    # The overall asks whether these were the right moves: kicks with an arm held up are
    # still the kicks (the arms weigh little where the legs carry the move).
    assert limbs["left_arm"] < wrong.overall_pct < 100.0
    worst = wrong.worst_moments[0]
    assert worst.limb == "left_arm"
    assert n // 3 / 30.0 - 1.0 <= worst.start_s <= n // 2 / 30.0


def test_a_session_is_the_mean_of_its_moves() -> None:
    right = np.full((300, 5), 0.4)  # ten seconds of right moves
    one_wrong = right.copy()
    one_wrong[120:150] = 1.4  # one second wrong
    overall, limbs = move_scores(move_windows(right, right[:, 0], 0))
    assert overall == pytest.approx(float(score_of(0.4))) and limbs.shape == (5,)
    # The wrong second costs about a tenth of the session, not what its share of the mean
    # distance would (the score of the mean distance 0.5 is above 99).
    windows = move_windows(one_wrong, one_wrong[:, 0], 0)
    assert 85.0 < move_scores(windows)[0] < 93.0 < float(score_of(one_wrong.mean()))
    # The worst moment is that second, and the timeline dips there.
    worst = windows.worst_moments(30.0)[0]
    assert (worst.start_s, worst.end_s) == pytest.approx((4.0, 5.0))
    low = min(windows.timeline(30.0), key=lambda tp: tp[1])
    assert worst.start_s <= low[0] <= worst.end_s and low[1] == worst.similarity_pct


def test_the_scale_reads_as_documented() -> None:
    assert float(score_of(0.0)) == 100.0 and float(score_of(SCALE_R50)) == pytest.approx(50.0)
    r = np.linspace(0.0, 3.0, 61)
    assert np.all(np.diff(score_of(r)) <= 0.0)
    assert np.isnan(score_of(np.nan))
    for pct in (10.0, 50.0, 75.0, 90.0, 99.0):
        assert float(score_of(distance_of(pct))) == pytest.approx(pct)


def test_fitting_the_scale_finds_a_logistic_it_was_drawn_from() -> None:
    rng = np.random.default_rng(3)
    r = np.exp(rng.uniform(np.log(0.3), np.log(3.0), 20000))
    p_right = 1.0 / (1.0 + (r / 0.8) ** 6.0)
    right = rng.random(r.size) < p_right
    # Balanced classes, as the fit weights them.
    r50, k = fit_scale(r[right], r[~right])
    n_right, n_wrong = right.sum(), (~right).sum()
    # Weighting the classes equally multiplies the odds by n_wrong / n_right.
    expected_r50 = 0.8 * (n_wrong / n_right) ** (1.0 / 6.0)
    assert r50 == pytest.approx(expected_r50, rel=0.05) and k == pytest.approx(6.0, rel=0.1)


def test_the_live_pose_scorer_follows_a_late_student(precog_kicks: MotionClip) -> None:
    expert = precog_kicks
    late_frames = 9  # 300 ms
    pos = expert.positions_m
    student = np.concatenate([np.repeat(pos[:1], late_frames, axis=0), pos])
    live = PoseLiveScorer(expert, window_s=1.0)
    scores = [live.update(student[k], k / expert.fps) for k in range(student.shape[0])]
    settled = scores[60:]
    assert all(s.similarity_pct > 99.0 for s in settled)
    assert np.median([s.lag_ms for s in settled]) == pytest.approx(300.0, abs=34.0)
    assert set(settled[-1].per_limb_pct) == set(FEATURE_NAMES)
    # Nothing seen yet: no score.
    unseen = PoseLiveScorer(expert, window_s=1.0).update(np.full((25, 3), np.nan), 0.0)
    assert np.isnan(unseen.similarity_pct)


def test_the_live_window_holds_the_batch_distances_of_every_lag(precog_kicks: MotionClip) -> None:
    """The live scorer's running sums per lag and limb are the batch form's limb distances
    over the window's frames, unseen joints included (they leave their limb out)."""
    expert = precog_kicks
    rng = np.random.default_rng(3)
    student = expert.positions_m.astype(np.float64)[::-1].copy()
    student += rng.normal(0.0, 0.02, student.shape)
    student[rng.random(student.shape[:2]) < 0.03] = np.nan
    live = PoseLiveScorer(expert, window_s=1.0)
    n = student.shape[0]
    for k in range(n):
        live.update(student[k], k / expert.fps)
    ref = live._reference
    assert live._size_m is not None  # measured and frozen long before the window
    points = pose_points(student, live._size_m, live._student_yaw)
    window = [k for k in range(n) if k / expert.fps >= (n - 1) / expert.fps - 1.0]
    sums = np.zeros((live._lags.size, 5))
    counts = np.zeros((live._lags.size, 5))
    for k in window:
        for c, lag in enumerate(live._lags):
            row = k - int(lag)
            if 0 <= row < expert.frame_count:
                d = limb_distances(ref.points[row], points[k]) / ref.denominator
                sums[c] += np.where(np.isfinite(d), d, 0.0)
                counts[c] += np.isfinite(d)
    assert counts.min() < counts.max()  # some limbs and lags were left out
    np.testing.assert_array_equal(live._count, counts)
    np.testing.assert_allclose(live._sum, sums, rtol=1e-12, atol=1e-12)


def test_the_live_pose_scorer_tells_a_wrong_arm(precog_kicks: MotionClip) -> None:
    n = precog_kicks.frame_count
    wrong = with_arm_raised(precog_kicks, 0, n).positions_m
    live = PoseLiveScorer(precog_kicks, window_s=1.0)
    last = [live.update(wrong[k], k / precog_kicks.fps) for k in range(n)][-1]
    assert last.per_limb_pct["left_arm"] < 50.0 < last.per_limb_pct["right_leg"]


def test_the_scorers_share_one_interface(precog_kicks: MotionClip) -> None:
    assert DEFAULT_SCORER == "pose" and set(SCORERS) == {"pose", "paper"}
    clip = precog_kicks.sliced(0, 120)
    for name, scorer in SCORERS.items():
        score = scorer.score(clip, clip, False)
        assert (score.scorer, score.scorer_version) == (scorer.name, scorer.version)
        assert scorer.label == f"{name} v{scorer.version}"
        assert score.to_dict()["scorer"] == name
        meter = scorer.live(clip, 2.0, False)
        live = [meter.update(clip.positions_m[k], k / clip.fps) for k in range(60)]
        # Live, the student's size and start facing come from their first frames only.
        assert live[-1].similarity_pct == pytest.approx(100.0, abs=0.5)
    with pytest.raises(ScoringError, match="no scorer 'best' \\(known: pose, paper\\)"):
        scorer_named("best")


def test_clips_with_no_limb_in_common_are_refused() -> None:
    empty = clip_from_positions(np.full((40, 25, 3), np.nan), 30.0)
    with pytest.raises(ScoringError):
        compare_poses(empty, empty)
