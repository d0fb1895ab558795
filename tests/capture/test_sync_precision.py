"""Sync that never aligns silently wrong: sub-frame event timing, drift only where the events can
tell it, refusal when the events disagree, the protocol's moves (head nods too) found and
paired with the cues by their separation."""

from __future__ import annotations

import re

import numpy as np
import pytest

from kinesics.capture.sync import (
    MotionEventConfig,
    align_take,
    fit_clock,
    motion_event_candidates,
    pair_events,
)
from kinesics.errors import CaptureError
from tests.capture.synthetic import fake_speech, insert_sync_moves, listener_motion, synthetic_take

SR = 16000.0


def _nearest(events, t):
    return min(events, key=lambda e: abs(e.time_s - t))


def test_onsets_are_timed_between_frames_whatever_the_phase():
    """At 24 fps a move can start anywhere inside a 42 ms frame; the fitted onset follows it.
    The old rising-edge estimate erred by up to 18 ms with 5.5 ms spread between the two ends
    (83 ppm of drift over 66 s); this stays within a millisecond."""
    fps = 24.0
    err, sig = [], []
    for k, phase in enumerate(np.linspace(0.0, 1.0, 12, endpoint=False)):
        ev = [4.0 + phase / fps, 70.0 + ((7.3 * phase) % 1.0) / fps]
        m = listener_motion(75.0, ev, fps=fps, seed=k)
        found = motion_event_candidates(m)
        e0, e1 = _nearest(found, ev[0]), _nearest(found, ev[1])
        err.append([e0.time_s - ev[0], e1.time_s - ev[1]])
        sig.append([e0.sigma_s, e1.sigma_s])
    err, sig = np.array(err), np.array(sig)
    assert np.max(np.abs(err)) < 0.002  # 2 ms, a twentieth of a frame
    assert np.std(err[:, 1] - err[:, 0]) < 0.0012  # -> under 20 ppm over 66 s
    assert np.all(np.abs(err) < 3 * sig)  # the stated uncertainty covers the error


@pytest.mark.parametrize("joint", ["Head", "Spine", "LShoulder"])
def test_a_20_degree_move_of_one_joint_is_the_sync_event(joint):
    """A head nod or turn (Head), a lean (Spine), an arm (LShoulder): 20 degrees of one joint is
    enough; the old detector, averaging speed over all joints, never saw a head nod."""
    ev = [5.437, 41.211]
    base = listener_motion(46.0, [], fps=30.0, seed=4, sway_deg=3.0)
    m = insert_sync_moves(base, ev, [joint], angle_deg=20.0, seed=2)
    found = motion_event_candidates(m)
    for t in ev:
        e = _nearest(found, t)
        assert abs(e.time_s - t) < 0.01 and e.joint == joint
        assert 17.0 < e.angle_deg < 23.0 and e.hold_s >= 1.5


def test_moves_too_small_or_slow_are_not_events():
    ev = [5.0, 30.0]
    base = listener_motion(35.0, [], fps=30.0, seed=1, sway_deg=3.0)
    small = insert_sync_moves(base, ev, ["Head"], angle_deg=5.0)
    assert not [e for e in motion_event_candidates(small) if min(abs(e.time_s - t)
                                                                 for t in ev) < 0.2]
    slow = insert_sync_moves(base, ev, ["Head"], angle_deg=20.0, move_s=2.5)
    assert not [e for e in motion_event_candidates(slow) if min(abs(e.time_s - t)
                                                                for t in ev) < 0.3]


def _take_with_moves(m_events, offset=0.6, drift=1.0, fps=30.0, seed=3):
    """The stimulus recording of a synthetic take, and a motion whose moves are at
    ``m_events(true motion events)``."""
    tk = synthetic_take(fake_speech(40.0, SR, seed=2), SR, offset_s=offset, drift=drift,
                        fps=fps, seed=seed)
    ev = m_events(list(tk.motion_events_s))
    motion = listener_motion(tk.motion.duration_s, ev, fps=fps, seed=seed)
    return tk, motion, ev


def test_an_end_move_150_ms_late_is_refused_not_fitted_as_drift():
    tk, motion, _ = _take_with_moves(lambda e: [e[0], e[1] + 0.15])
    # the message names both moves (the right partners) and the amount
    with pytest.raises(CaptureError, match=r"the sync events disagree: the end move [\d.]+ s "
                                           r"\(hold [\d.]+ s, RShoulder 70 deg\) comes \+15\d "
                                           r"ms later after its cue than the start move [\d.]+ s "
                                           r".*would need a clock drift of -\d+ ppm.*reacted "
                                           r"later at one cue.*--drift none.*--start-move"):
        align_take(motion, tk.audio, SR)
    _, _, rep = align_take(motion, tk.audio, SR, drift="none")
    assert rep.drift_ppm == 0.0 and not rep.drift_fitted
    assert rep.disagreement_s == pytest.approx(-0.15, abs=0.003)
    # the offset is their mean: each end off by half the disagreement, and the report says so
    # (a weighted mean: the events' uncertainties differ a little)
    assert sum(np.abs(rep.residuals_s)) == pytest.approx(0.15, abs=0.003)
    assert np.abs(rep.residuals_s) == pytest.approx([0.075, 0.075], abs=0.006)
    assert any(re.search(r"off by up to 7\d ms", w) for w in rep.warnings)


def test_two_events_of_a_short_take_cannot_tell_a_small_drift():
    tk = synthetic_take(fake_speech(40.0, SR, seed=2), SR, offset_s=-0.4, drift=1 + 60e-6,
                        fps=24.0, seed=8)
    _, _, rep = align_take(tk.motion, tk.audio, SR)
    span = tk.motion_events_s[1] - tk.motion_events_s[0]
    assert not rep.drift_fitted and rep.drift_ppm == 0.0
    assert rep.drift_sigma_ppm > 60.0 / 2  # 60 ppm is within two standard deviations
    assert abs(rep.offset_s - (-0.4 + 60e-6 * np.mean(tk.motion_events_s))) < 0.003
    assert max(np.abs(rep.residuals_s)) < 60e-6 * span / 2 + 0.003


def test_fit_clock_rules_by_hand():
    sig = [0.005, 0.005]
    # 60 s apart, 50 ppm (3 ms): within 2 sigma (sigma_d = 1e6 * 0.00707 / 60 = 118 ppm)
    c = fit_clock([10.0 + 0.5, 70.003 + 0.5], [10.0, 70.0], sig)
    assert not c.drift_fitted and c.drift_ppm == 0.0
    assert c.drift_sigma_ppm == pytest.approx(1e6 * np.sqrt(2) * 0.005 / 60, rel=1e-6)
    assert c.offset_s == pytest.approx(0.5015) and c.residuals_s == pytest.approx((-0.0015,
                                                                                   0.0015))
    # an hour apart, 100 ppm: identifiable and fitted, sigma 2 ppm
    c = fit_clock([0.5, 0.5 + 3600 * (1 + 100e-6)], [0.0, 3600.0], sig)
    assert c.drift_fitted and c.drift_ppm == pytest.approx(100.0, abs=1e-6)
    assert c.drift_sigma_ppm == pytest.approx(1e6 * np.sqrt(2) * 0.005 / 3600, rel=1e-6)
    # 150 ms over 75 s: 2000 ppm, beyond any clock
    with pytest.raises(CaptureError, match="disagree"):
        fit_clock([1.0, 76.15], [1.0, 76.0], sig)
    # forced either way
    assert fit_clock([10.5, 70.503], [10.0, 70.0], sig, drift="fit").drift_fitted
    assert not fit_clock([1.0, 76.15], [1.0, 76.0], sig, drift="none").drift_fitted
    # a large but possible drift is fitted with a warning (beyond the default 300 ppm limit:
    # allowed explicitly)
    c = fit_clock([0.0, 600.0 * (1 + 500e-6)], [0.0, 600.0], sig, max_drift_ppm=1000.0)
    assert c.drift_fitted and any("larger than usual" in w for w in c.warnings)


def test_a_natural_move_elsewhere_is_not_taken_for_a_sync_move():
    """A big move after a long hold in the middle of the take (the old detector took the first
    hold-then-move of each half) does not pair with either cue."""
    tk, motion, ev = _take_with_moves(lambda e: [e[0], e[0] + 0.37 * (e[1] - e[0]), e[1]])
    found = motion_event_candidates(motion)
    assert len([e for e in found if e.hold_s >= 1.5 and e.rank == 0]) == 3
    _, _, rep = align_take(motion, tk.audio, SR)
    assert rep.motion_events_s == pytest.approx((ev[0], ev[2]), abs=0.005)
    assert abs(rep.offset_s - tk.offset_s) < 0.005


def test_a_short_hold_is_found_and_said():
    tk = synthetic_take(fake_speech(40.0, SR, seed=2), SR, offset_s=0.6, fps=30.0, seed=3)
    motion = listener_motion(tk.motion.duration_s, list(tk.motion_events_s), fps=30.0, seed=3,
                             hold_s=1.0, sway_deg=6.0)
    _, _, rep = align_take(motion, tk.audio, SR)
    assert rep.motion_events_s == pytest.approx(tk.motion_events_s, abs=0.005)
    assert any("follows a hold of only" in w and "asks for 1.5 s" in w for w in rep.warnings)


def test_when_no_pair_fits_the_message_says_what_was_wrong():
    tk, motion, ev = _take_with_moves(lambda e: [e[0], e[0] + 12.0])  # no move at the end cue
    with pytest.raises(CaptureError, match=r"no pair of sync moves in the motion matches the "
                                           r"cues: the audio cues are [\d.]+ s apart.*The start "
                                           r"move [\d.]+ s \(hold [\d.]+ s, \w+ \d+ deg\) has "
                                           r"no matching end move: it would be at [\d.]+ \+- 2 s "
                                           r"in the motion.*Expected: the actor holds still for "
                                           r">= 1\.5 s.*--start-move S --end-move S"):
        align_take(motion, tk.audio, SR)


def test_pairing_prefers_protocol_holds_and_drift_sized_separations():
    from kinesics.capture.sync import MotionEvent

    def ev(t, hold, angle=20.0):
        return MotionEvent(t, 0.005, hold, angle, "j", 100.0)

    cands = [ev(5.0, 0.8, 40.0), ev(5.2, 3.0), ev(65.21, 3.0), ev(65.0, 0.8, 40.0)]
    s, e, warn = pair_events((2.0, 62.0), sorted(cands, key=lambda x: x.time_s))
    assert (s.time_s, e.time_s) == (5.2, 65.21) and warn == []
    # a hold shorter than the protocol's 1.5 s but >= pair_hold_s (1 s) is paired with a
    # warning; a shorter one is refused (the old code paired a 0.8 s hold: that is how a
    # nod's return after a 1 s dwell was taken for the end move)
    s, e, warn = pair_events((2.0, 62.0), [ev(5.0, 1.2), ev(65.0, 3.0)], MotionEventConfig())
    assert s.time_s == 5.0 and "hold of only 1.2 s" in warn[0]
    with pytest.raises(CaptureError, match=r"its hold lasts only 0\.8 s"):
        pair_events((2.0, 62.0), [ev(5.0, 3.0), ev(65.0, 0.8)], MotionEventConfig(),
                    motion_duration_s=70.0)
