"""The scoring core on real clips: self-match, lag, noise, invariances, mirror, worst
moments, the live scorer and its speed."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from conftest import DATA

from capture.clip import MotionClip, clip_from_positions
from capture.geometry import yaw_rotation
from capture.mirror import mirror_clip
from capture.placement import standardize
from capture.skeleton import MIRROR
from capture.skeleton import Joint as J
from expert_db.readers import read_clip
from scoring.alignment import timing_score
from scoring.bench import time_scorers
from scoring.errors import ScoringError
from scoring.features import FEATURE_NAMES, feature_vectors
from scoring.live import LiveScorer
from scoring.session import SessionScore, score_session

FRAME_MS = 1000.0 / 30.0


def delayed(clip: MotionClip, delay_s: float) -> MotionClip:
    """The same performance ``delay_s`` later (the first pose held while waiting)."""
    t = clip.times_s - delay_s
    src = np.clip(t * clip.fps, 0.0, clip.frame_count - 1)
    lo = np.floor(src).astype(int)
    hi = np.minimum(lo + 1, clip.frame_count - 1)
    w = (src - lo)[:, None, None]
    pos = (1.0 - w) * clip.positions_m[lo] + w * clip.positions_m[hi]
    return clip_from_positions(pos, clip.fps)


def noisy(clip: MotionClip, sigma_m: float, seed: int = 7) -> MotionClip:
    z = np.random.default_rng(seed).normal(size=clip.positions_m.shape)
    return clip_from_positions(clip.positions_m + sigma_m * z, clip.fps)


def labelled_segment(clip: MotionClip, label: int, margin: int = 8) -> MotionClip:
    labels = np.asarray(clip.metadata.labels)
    where = np.flatnonzero(labels == label)
    return clip.sliced(max(0, int(where[0]) - margin), int(where[-1]) + 1 + margin)


def test_feature_vectors_are_unit_and_nan_where_missing(precog_kicks: MotionClip) -> None:
    v = feature_vectors(precog_kicks.positions_m)
    assert v.shape == (precog_kicks.frame_count, 5, 3)
    assert np.allclose(np.linalg.norm(v, axis=-1), 1.0)
    pos = precog_kicks.positions_m.copy()
    pos[3, J.WristLeft] = np.nan
    v = feature_vectors(pos)
    assert np.isnan(v[3, FEATURE_NAMES.index("left_arm")]).all()
    assert np.isfinite(v[3, FEATURE_NAMES.index("right_arm")]).all()


def test_self_scores_100(precog_kicks: MotionClip, salsa_follow: MotionClip) -> None:
    for clip in (precog_kicks, salsa_follow):
        result = score_session(clip, clip)
        assert result.overall_pct == pytest.approx(100.0, abs=1e-6)
        assert all(v == pytest.approx(100.0, abs=1e-6) for v in result.per_limb_pct.values())
        assert result.lag_ms == pytest.approx(0.0, abs=1.0)
        assert result.timing_score_pct == pytest.approx(100.0)
        assert result.tempo_ratio == pytest.approx(1.0, abs=1e-3)
        # At the scoring rate (30 fps): the salsa's 60 fps is resampled.
        assert result.aligned_frames == pytest.approx(clip.duration_s * 30.0, abs=1.0)


def test_delay_of_300_ms_is_found_and_forgiven(
    precog_kicks: MotionClip, salsa_follow: MotionClip
) -> None:
    for clip in (precog_kicks, salsa_follow):
        result = score_session(clip, delayed(clip, 0.3))
        print(f"300 ms delay: {result.overall_pct:.2f} %, lag {result.lag_ms:.1f} ms")
        assert result.overall_pct >= 99.0
        assert abs(result.lag_ms - 300.0) <= FRAME_MS
        # 200 ms beyond the 100 ms grace at 0.1 points per ms.
        assert result.timing_score_pct == pytest.approx(80.0, abs=FRAME_MS * 0.1)
    early = score_session(salsa_follow, delayed(salsa_follow, -0.25))
    assert abs(early.lag_ms + 250.0) <= FRAME_MS and early.overall_pct >= 99.0


def test_noise_lowers_the_score_steadily(salsa_follow: MotionClip) -> None:
    sigmas = [0.0, 0.01, 0.02, 0.04, 0.08]
    scores = [score_session(salsa_follow, noisy(salsa_follow, s)).overall_pct for s in sigmas]
    print("noise sigma (m) -> score:", dict(zip(sigmas, np.round(scores, 2), strict=True)))
    assert scores[0] == pytest.approx(100.0, abs=1e-6)
    assert all(a > b for a, b in itertools.pairwise(scores))
    assert scores[-1] < 97.0


def test_invariant_to_place_size_and_facing(salsa_follow: MotionClip) -> None:
    student = noisy(salsa_follow, 0.02)
    base = score_session(salsa_follow, student)
    pos = student.positions_m.astype(np.float64)
    moved = pos + np.array([1.7, 0.3, -2.4])
    scaled = 1.25 * pos
    turned = pos @ yaw_rotation(np.deg2rad(130.0)).T
    for variant in (moved, scaled, turned):
        other = score_session(salsa_follow, clip_from_positions(variant, student.fps))
        assert other.overall_pct == pytest.approx(base.overall_pct, abs=1e-3)
        for k in FEATURE_NAMES:
            assert other.per_limb_pct[k] == pytest.approx(base.per_limb_pct[k], abs=1e-3)
        assert other.lag_ms == pytest.approx(base.lag_ms, abs=0.5)


def test_a_turn_done_wrong_later_still_costs(salsa_follow: MotionClip) -> None:
    pos = salsa_follow.positions_m.astype(np.float64).copy()
    half = pos.shape[0] // 2
    pos[half:] = pos[half:] @ yaw_rotation(np.deg2rad(90.0)).T
    result = score_session(salsa_follow, clip_from_positions(pos, salsa_follow.fps))
    assert result.overall_pct < 97.0


def test_mirror_swaps_and_reflects(precog_kicks: MotionClip) -> None:
    std = standardize(precog_kicks)
    mir = mirror_clip(std)
    expect = std.positions_m[:, list(MIRROR)] * np.array([-1.0, 1.0, 1.0], dtype=np.float32)
    assert np.allclose(mir.positions_m, expect, atol=1e-3, equal_nan=True)
    twice = mirror_clip(mirror_clip(precog_kicks))
    assert np.allclose(twice.positions_m, precog_kicks.positions_m, atol=1e-4, equal_nan=True)
    # The labels swap side: front right kick (3) <-> front left kick (4).
    labels = np.asarray(precog_kicks.metadata.labels)
    assert np.array_equal(np.asarray(mirror_clip(precog_kicks).metadata.labels) == 3, labels == 4)


def test_mirrored_kick_matches_the_other_side(precog_kicks: MotionClip) -> None:
    right_kick = labelled_segment(precog_kicks, 3)
    # The same kick mirrored is a left kick that matches perfectly only when mirrored.
    synthetic_left = mirror_clip(right_kick)
    assert score_session(right_kick, synthetic_left, mirror=True).overall_pct == pytest.approx(
        100.0, abs=1e-6
    )
    assert score_session(right_kick, synthetic_left).overall_pct < 95.0


def test_real_left_kick_matches_the_mirrored_right_kick() -> None:
    """Every PRECOG performer's front left kick against their own front right kick."""
    legs_better = overall_better = 0
    performers = (1, 2, 3, 4, 5, 6, 7, 8, 10)
    for p in performers:
        clip = read_clip(DATA / "precog_fight" / f"Seq3_{p}.csv")
        right_kick, left_kick = labelled_segment(clip, 3), labelled_segment(clip, 4)
        plain = score_session(right_kick, left_kick)
        mirror = score_session(right_kick, left_kick, mirror=True)

        def legs(r: SessionScore) -> float:
            return (r.per_limb_pct["left_leg"] + r.per_limb_pct["right_leg"]) / 2.0

        print(
            f"performer {p}: overall plain {plain.overall_pct:.1f} mirrored "
            f"{mirror.overall_pct:.1f}; legs plain {legs(plain):.1f} mirrored {legs(mirror):.1f}"
        )
        legs_better += legs(mirror) > legs(plain)
        overall_better += mirror.overall_pct > plain.overall_pct
    # The kicking leg is the movement: the mirror wins there for every performer. The arms
    # hold a fighting guard that the performers did not switch sides for the left kick,
    # so overall the mirror wins for most, not all.
    assert legs_better == len(performers)
    assert overall_better > len(performers) // 2


def test_worst_moment_points_at_the_perturbed_limb(salsa_follow: MotionClip) -> None:
    pos = salsa_follow.positions_m.copy()
    fps = salsa_follow.fps
    bad = slice(round(20.0 * fps), round(21.0 * fps))
    # The right arm pointing the other way from the shoulder for one second.
    for joint in (J.ElbowRight, J.WristRight, J.HandRight, J.HandTipRight, J.ThumbRight):
        pos[bad, joint] = 2.0 * pos[bad, J.ShoulderRight] - pos[bad, joint]
    result = score_session(salsa_follow, clip_from_positions(pos, fps))
    worst = result.worst_moments
    assert len(worst) == 3
    assert worst[0].limb == "right_arm"
    assert worst[0].start_s < 21.0 and worst[0].end_s > 20.0
    assert worst[0].similarity_pct < worst[1].similarity_pct <= worst[2].similarity_pct
    starts = sorted(m.start_s for m in worst)
    assert all(b - a >= 1.0 - 1e-9 for a, b in itertools.pairwise(starts))
    assert result.per_limb_pct["right_arm"] < min(
        v for k, v in result.per_limb_pct.items() if k != "right_arm"
    )


def test_report_is_json_ready(precog_kicks: MotionClip) -> None:
    result = score_session(precog_kicks, noisy(precog_kicks, 0.02))
    data = json.loads(json.dumps(result.to_dict()))
    assert set(data["per_limb_pct"]) == set(FEATURE_NAMES)
    assert len(data["worst_moments"]) == 3
    assert "overall" in result.to_text()


def test_no_body_is_refused(precog_kicks: MotionClip) -> None:
    empty = clip_from_positions(np.full_like(precog_kicks.positions_m, np.nan), 30.0)
    with pytest.raises(ScoringError):
        score_session(precog_kicks, empty)


def test_timing_score_definition() -> None:
    assert timing_score(0.0, 0.0) == 100.0
    assert timing_score(-100.0, 50.0) == 100.0
    assert timing_score(300.0, 0.0) == pytest.approx(80.0)
    assert timing_score(0.0, 250.0) == pytest.approx(80.0)
    assert timing_score(1500.0, 1000.0) == 0.0


def test_live_scorer_tracks_a_known_lag(salsa_follow: MotionClip) -> None:
    student = delayed(salsa_follow, 0.2).positions_m
    fps = salsa_follow.fps
    live = LiveScorer(salsa_follow, window_s=2.0)
    lags, sims = [], []
    for k in range(0, round(12.0 * fps), 2):  # the student arrives at 30 fps
        score = live.update(student[k], k / fps)
        if k / fps > 3.0:
            lags.append(score.lag_ms)
            sims.append(score.similarity_pct)
    assert np.median(np.abs(np.array(lags) - 200.0)) <= FRAME_MS / 2
    assert np.max(np.abs(np.array(lags) - 200.0)) <= FRAME_MS
    assert min(sims) > 99.0
    assert set(score.per_limb_pct) == set(FEATURE_NAMES)


def test_live_scorer_mirror_and_restart(precog_kicks: MotionClip) -> None:
    mirror_student = mirror_clip(precog_kicks).positions_m
    live = LiveScorer(precog_kicks, window_s=1.0, mirror=True)
    for k in range(60):
        score = live.update(mirror_student[k], k / 30.0)
    assert score.similarity_pct > 99.0
    # Back to the start: a fresh window, whose lag settles at zero again.
    for k in range(30):
        score = live.update(mirror_student[k], k / 30.0)
    assert score.similarity_pct > 99.0 and abs(score.lag_ms) < FRAME_MS


def test_speed_figures_for_every_scorer() -> None:
    results = time_scorers(repeats=1)
    assert set(results) == {"pose", "paper"}
    for figures in results.values():
        assert figures["session_frames"] == 5400.0
        assert figures["score_session_median_ms"] > 0.0
        assert figures["live_update_p99_us"] >= figures["live_update_median_us"] > 0.0


def test_tempo_drift_is_warped_and_measured(salsa_follow: MotionClip) -> None:
    excerpt = salsa_follow.sliced(0, round(10.0 * salsa_follow.fps))
    # The student 5% slower: frame k shows the expert's time k / 1.05.
    src = np.arange(int(excerpt.frame_count * 1.05)) / 1.05
    lo = np.minimum(np.floor(src).astype(int), excerpt.frame_count - 1)
    hi = np.minimum(lo + 1, excerpt.frame_count - 1)
    w = (src - lo)[:, None, None]
    slow = (1.0 - w) * excerpt.positions_m[lo] + w * excerpt.positions_m[hi]
    result = score_session(excerpt, clip_from_positions(slow, excerpt.fps))
    print(
        f"5% slower: form {result.overall_pct:.2f} %, tempo {result.tempo_ratio:.3f}, "
        f"timing {result.timing_score_pct:.1f} %"
    )
    assert result.overall_pct >= 99.0
    assert result.tempo_ratio == pytest.approx(1.0 / 1.05, abs=0.01)
    assert result.timing_score_pct < 90.0
