"""Sync on simulated sessions whose truth is known (tests/capture/sync_sim.py): holds with sway
and idle motion that resumes at the move, flawed end moves refused with the right events named,
uncertainty that covers the truth, hand-marked moves. A small subset of benchmarks/bench_sync.py.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from kinesics.capture.sync import (
    MotionEvent,
    MotionEventConfig,
    align_take,
    fit_clock,
    motion_event_candidates,
    pair_events,
)
from kinesics.errors import CaptureError
from tests.capture.sync_sim import SimSpec, misalignment, simulate


def _spec(seed: int, **kw) -> SimSpec:
    rng = np.random.default_rng(seed)
    args = dict(seed=seed, fps=float(rng.choice([24.0, 30.0, 60.0, 120.0])),
                offset_s=float(rng.uniform(-2, 2)), drift_ppm=float(rng.uniform(-150, 150)),
                axis=str(rng.choice(["x", "y", "z"])), move_s=float(rng.uniform(0.18, 0.35)),
                angle_deg=float(rng.uniform(16, 26)), speech_s=20.0,
                shape=str(rng.choice(["smooth", "minjerk", "early"])),
                snr_db=float(rng.choice([0.0, 10.0])))
    args.update(kw)
    return SimSpec(**args)


def _align(tk):
    return align_take(tk.motion, tk.audio, tk.sample_rate, reaction_s=tk.spec.reaction_s)


# ---------------------------------------------------------------------------- good sessions


def test_swaying_holds_and_resuming_idle_are_aligned_and_covered():
    """Holds with 0-0.3 deg of smooth sway on every joint, idle motion resuming right at the
    move, random clocks, frame rates, move shapes and babble: aligned within 15 ms at both cues
    in nearly every take, and the reported uncertainty covers the truth (2 sigma) in >= 95 %
    of the cues. (The old detector, on the same takes, put the misalignment at up to 20-76 ms
    with a 5 ms uncertainty.)"""
    mis, cov, ocov = [], [], []
    for k, sway in enumerate([0.0, 0.1, 0.2, 0.3] * 3):
        tk = simulate(_spec(300 + k, sway_deg=sway))
        _, _, rep = _align(tk)
        e = misalignment(tk, rep)
        mis += list(np.abs(e))
        cov += list(np.abs(e) <= 2 * np.asarray(rep.alignment_sigma_s))
        ocov.append(abs(rep.offset_s - tk.spec.offset_s) <= 2 * rep.offset_sigma_s)
    mis = np.asarray(mis)
    assert np.mean(cov) >= 0.95 and np.mean(ocov) >= 0.9
    assert np.mean(mis <= 0.015) >= 0.9 and np.median(mis) < 0.006


def test_unfitted_drift_is_in_the_offset_uncertainty():
    """Auto mode leaves a 150 ppm drift unfitted over 26 s; the offset (at motion time 0) is
    then off by drift x the events' centroid, and its sigma says so."""
    sig = [0.005, 0.005]
    m = np.array([5.0, 31.0])
    a = 0.3 + (1 + 150e-6) * m
    c = fit_clock(a, m, sig)
    assert not c.drift_fitted
    o_sig_c = 0.005 / np.sqrt(2)
    d_sig = np.sqrt(2) * 0.005 / 26.0
    share = np.hypot(c.drift_estimate_ppm * 1e-6, d_sig) * 18.0  # centroid at 18 s
    assert c.offset_sigma_s == pytest.approx(np.hypot(o_sig_c, share), rel=1e-6)
    assert abs(c.offset_s - 0.3) <= 2 * c.offset_sigma_s
    # at the events the uncertainty grows with the distance from the centroid
    assert c.alignment_sigma_s[0] == pytest.approx(np.hypot(o_sig_c, share * 13 / 18), rel=1e-6)


def test_a_drift_beyond_the_limit_is_held_at_the_limit():
    # 400 ppm asked, 300 allowed, 3 sigma of timing = 3.6 ms over 100 s: refused
    with pytest.raises(CaptureError, match="disagree"):
        fit_clock([0.0, 100.04], [0.0, 100.0], [0.0012, 0.0012], max_drift_ppm=300.0)
    # uncertain events: 400 ppm over 100 s is within 300 ppm + 3 sigma; held at 300 ppm
    c = fit_clock([0.0, 100.04], [0.0, 100.0], [0.01, 0.01], drift="fit", max_drift_ppm=300.0)
    assert c.drift_ppm == pytest.approx(300.0) and c.drift_fitted
    assert any("held at +300 ppm" in w for w in c.warnings)
    assert np.abs(c.residuals_s) == pytest.approx([0.005, 0.005], abs=1e-6)


def test_auto_leaves_an_implausible_drift_unfitted():
    """Events asking for more drift than a clock has (400 ppm, 300 allowed) but within their
    timing: in auto mode that is timing error, so the drift is not fitted (the old rule held it
    at 300 ppm and moved the ends by 15 ms); the offset is the events' mean, and the
    uncertainty at each event covers the half of the disagreement left there."""
    c = fit_clock([0.0, 100.04], [0.0, 100.0], [0.01, 0.01], max_drift_ppm=300.0)
    assert not c.drift_fitted and c.drift_ppm == 0.0
    assert c.offset_s == pytest.approx(0.02)
    assert any("more than any clock drifts" in n for n in c.notes)
    assert np.all(np.abs(c.residuals_s) <= 2 * np.asarray(c.alignment_sigma_s))
    # within the limit it is still fitted
    c = fit_clock([0.0, 100.02], [0.0, 100.0], [0.005, 0.005], max_drift_ppm=300.0)
    assert c.drift_fitted and c.drift_ppm == pytest.approx(200.0)


# ---------------------------------------------------------------------------- bad end moves


@pytest.mark.parametrize("late_s", [0.15, 0.8])
def test_a_late_end_move_is_refused_against_its_right_partner(late_s):
    """The old pairing took the start nod's return for the end move and aligned 0.8 s wrong
    with exit 0, or refused saying "-205 ms"; the end move is now paired with the start move
    (same joint and shape) and the message gives its real lateness."""
    tk = simulate(_spec(41, end="late", late_s=late_s, idle="procedural"))
    with pytest.raises(CaptureError) as ei:
        _align(tk)
    msg = str(ei.value)
    m = re.search(r"the end move ([\d.]+) s \(hold [\d.]+ s, Head \d+ deg\) comes ([+-]\d+) ms "
                  r"later after its cue than the start move ([\d.]+) s", msg)
    assert m, msg
    assert abs(int(m.group(2)) - 1000 * late_s) <= 30
    assert abs(float(m.group(1)) - tk.move_onsets_s[1]) < 0.05
    assert abs(float(m.group(3)) - tk.move_onsets_s[0]) < 0.05
    assert "--drift none" in msg and "--start-move S --end-move S" in msg


def test_a_missing_end_move_is_refused_and_named():
    tk = simulate(_spec(42, end="missing", late_s=1.0, idle="procedural"))
    with pytest.raises(CaptureError, match=r"The start move [\d.]+ s \(hold [\d.]+ s, Head \d+ "
                                           r"deg\) has no matching end move: it would be at "
                                           r"[\d.]+ \+- 2 s in the motion.*Record the take "
                                           r"again.*--start-move S --end-move S"):
        _align(tk)


def test_another_joints_move_is_not_the_end_move_but_can_be_marked_by_hand():
    tk = simulate(_spec(43, end="joint", wrong_joint="forearm.L"))
    with pytest.raises(CaptureError, match=r"has no matching end move.*found there: [\d.]+ s "
                                           r"\(hold [\d.]+ s, forearm.L \d+ deg\): it moved "
                                           r"forearm.L, the start move neck"):
        _align(tk)
    # the actor did move at both cues, only with another joint: marked by hand, it aligns
    on0, on1 = tk.move_onsets_s
    _, _, rep = align_take(tk.motion, tk.audio, tk.sample_rate, reaction_s=tk.spec.reaction_s,
                           start_move_s=on0 + 0.1, end_move_s=on1 - 0.1)
    assert np.max(np.abs(misalignment(tk, rep))) < 0.015
    assert any("marked by hand" in w for w in rep.warnings)
    assert [mv["joint"] for mv in rep.moves] == ["neck", "forearm.L"]
    with pytest.raises(CaptureError, match="both sync moves"):
        align_take(tk.motion, tk.audio, tk.sample_rate, start_move_s=on0)


def test_a_nods_return_is_no_event_and_short_holds_are_refused():
    # no idle motion: the nod's dwell (1.1 s) is as still as a hold, so its return is a
    # hold-then-move of the same joint (what the old pairing took for the end move)
    tk = simulate(_spec(44, idle="none", dwell_s=1.1, sway_deg=0.1))
    joint = tk.motion.skeleton.names[2]  # the procedural skeleton's head (no "neck")
    ev = [e for e in motion_event_candidates(tk.motion) if e.joint == joint]
    for on in tk.move_onsets_s:
        near = [e for e in ev if 0.5 < e.time_s - on < 3.0]
        assert near and all(e.is_return for e in near), [e.describe() for e in ev]
        assert [e for e in ev if abs(e.time_s - on) < 0.02 and not e.is_return]

    def e(t, hold, joint="neck", angle=20.0, direction=(1.0, 0.0, 0.0)):
        return MotionEvent(t, 0.005, hold, angle, joint, 100.0, 0.25, direction)

    cues = (2.0, 62.0)
    # same move twice: paired; another direction, size or joint: refused, and said why
    s, t, _ = pair_events(cues, [e(5.0, 3.0), e(65.0, 3.0)])
    assert (s.time_s, t.time_s) == (5.0, 65.0)
    for other, why in ((e(65.0, 3.0, direction=(0.0, 1.0, 0.0)), "in another direction"),
                       (e(65.0, 3.0, angle=45.0), "45 deg against 20 deg"),
                       (MotionEvent(65.0, 0.08, 3.0, 20.0, "neck", 100.0, 0.25, (1.0, 0, 0)),
                        r"cannot be timed to better than \+-80 ms"),
                       (e(65.0, 3.0, joint="forearm.L"), "it moved forearm.L"),
                       (e(65.0, 0.7), "its hold lasts only 0.7 s")):
        with pytest.raises(CaptureError, match=why):
            pair_events(cues, [e(5.0, 3.0), other], MotionEventConfig(), motion_duration_s=70)
