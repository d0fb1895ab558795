"""Tests of the procedural figure, idle motion, behaviour schedules, realise and measurement."""

from __future__ import annotations

import numpy as np
import pytest

from kinesics.errors import KinesicsError
from kinesics.evaluation import measure as Q
from kinesics.motion import Motion, Skeleton, quat
from kinesics.motion import body as B
from kinesics.synth import figure as P
from tests.conftest import DATA_SKIP, reactidle_files

DEG = np.pi / 180.0


# ---------------------------------------------------------------------- helpers

def _schedule(seconds: float, fps: float, seed: int) -> P.BehaviourSchedule:
    """A random schedule: posture changes every ~6 s, nods 2.5-8 s apart, fidget spells."""
    r = np.random.default_rng(seed)
    T = int(round(seconds * fps))
    t = np.arange(T) / fps
    changes = np.sort(r.uniform(0, seconds, int(seconds / 6)))
    states = r.choice(np.array([-1, 0, 1], dtype=np.int8), len(changes) + 1)
    posture = states[np.searchsorted(changes, t)]
    nods = [1.0]
    while nods[-1] < seconds - 10.0:
        nods.append(nods[-1] + r.uniform(2.5, 8.0))
    fidget = np.sin(t / 7.0 + seed) > 0.6
    return P.BehaviourSchedule(fps, posture, np.array(nods), fidget)


def _turn(m: Motion, yaw_rad: float) -> Motion:
    """The same motion physically turned about the vertical: offsets, End Sites, root path and
    every joint rotation conjugated by the turn (so the rest pose faces elsewhere too)."""
    R = quat.axis_quat("Y", np.array(yaw_rad))
    sk = m.skeleton
    sk2 = Skeleton(sk.names, sk.parents, quat.rotate(R, sk.offsets), sk.channels,
                   sk.end_site_parents, quat.rotate(R, sk.end_site_offsets),
                   sk.position_absolute)
    rot = quat.mul(quat.mul(R, m.rotations), quat.conj(R))
    tr = quat.rotate(R, m.translations)
    return Motion(sk2, tr, rot, m.fps)


def _read_reactidle() -> Motion:
    files = reactidle_files()
    if not files:
        pytest.skip(DATA_SKIP)
    try:
        from kinesics.motion.bvh import read_bvh
    except ImportError:  # pragma: no cover - the BVH reader is another area's
        pytest.skip("kinesics.motion.bvh.read_bvh is not available yet")
    return read_bvh(files[0])


# ---------------------------------------------------------------------- skeleton

def test_standing_skeleton_is_a_plausible_figure():
    sk = P.standing_skeleton()
    pos = sk.rest_positions()
    ends = pos[sk.end_site_parents] + sk.end_site_offsets
    allpos = np.vstack((pos, ends))
    height = allpos[:, 1].max() - allpos[:, 1].min()
    assert 1.6 < height < 1.85
    assert abs(allpos[:, 1].min()) < 1e-9  # soles on the floor
    assert len(sk.channels[0]) == 6 and sk.channels[0][:3] == ("Xposition", "Yposition",
                                                               "Zposition")
    assert all(len(c) == 3 for c in sk.channels[1:])
    assert {sk.rotation_order(j) for j in range(sk.n_joints)} - {"XYZ"}  # some non-XYZ order
    assert len(sk.end_site_parents) == 5
    np.testing.assert_allclose(B.facing_direction(sk), [0, 0, 1], atol=1e-12)
    left = sk.index("left_hand")
    assert pos[left, 0] > 0.1 and pos[sk.index("right_hand"), 0] < -0.1  # left = +X






# ---------------------------------------------------------------------- idle motion

@pytest.mark.parametrize("fps", [24.0, 29.97, 30.0, 60.0])
def test_idle_exact_frame_count_at_any_fps(fps):
    m = P.idle_motion(7.3, fps=fps, seed=1)
    assert m.n_frames == round(7.3 * fps)
    assert m.fps == fps
    assert np.all(np.isfinite(m.rotations)) and np.all(np.isfinite(m.translations))
    np.testing.assert_allclose(np.linalg.norm(m.rotations, axis=-1), 1.0, atol=1e-9)


def test_idle_deterministic_per_seed_and_fps_independent():
    a = P.idle_motion(20, 30.0, seed=5)
    b = P.idle_motion(20, 30.0, seed=5)
    c = P.idle_motion(20, 30.0, seed=6)
    np.testing.assert_array_equal(a.rotations, b.rotations)
    np.testing.assert_array_equal(a.translations, b.translations)
    assert np.degrees(quat.angle_between(a.rotations, c.rotations)).max() > 2.0
    # The same seed at twice the frame rate gives (nearly) the same movement.
    d = P.idle_motion(20, 60.0, seed=5)
    diff = np.degrees(quat.angle_between(a.rotations, d.rotations[::2]))
    assert np.percentile(diff, 99) < 0.5


def test_idle_is_smooth_no_pops():
    def max_step(fps):
        m = P.idle_motion(60, fps, seed=2)
        q = m.rotations
        return np.degrees(quat.angle_between(q[:-1], q[1:])).max()
    s30, s60 = max_step(30.0), max_step(60.0)
    assert s30 < 6.0  # 180 deg/s: fidget gestures; real idle forearms reach 7-15 deg/frame
    # A pop is a jump that stays when frames come faster; smooth motion halves its step.
    assert s60 < 0.6 * s30


def test_breathing_has_its_peak_in_the_breathing_band():
    fps = 30.0
    f = np.fft.rfftfreq(int(120 * fps), 1 / fps)
    band = (f > 0.1) & (f < 1.5)

    def peak(**style):
        m = P.idle_motion(120, fps, seed=3, **style)
        x = quat.to_rotvec(m.rotations[:, m.skeleton.index("left_shoulder")])[:, 2]
        s = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(len(x)))) ** 2
        return f[band][np.argmax(s[band])]
    assert 0.2 <= peak() <= 0.3
    assert 0.37 <= peak(breath_hz=0.4) <= 0.43


def test_feet_stay_planted_while_the_weight_shifts():
    m = P.idle_motion(60, 30.0, seed=4)
    size = m.skeleton.size()
    sk = m.skeleton
    pos = m.global_positions()
    feet = pos[:, [sk.index("left_foot"), sk.index("right_foot")]]
    toes = m.end_site_positions()[:, -2:]
    for p in (feet, toes):
        assert np.linalg.norm(p - p[0], axis=-1).max() < 1e-3 * size
    # ... and the weight really shifts (the test is not satisfied by standing still).
    sway = m.root_pos[:, 0]
    assert sway.max() - sway.min() > 0.02
    knee = quat.angle(m.rotations[:, sk.index("left_leg")])
    assert np.ptp(knee) > 1.0 * DEG


def test_style_errors():
    with pytest.raises(KinesicsError, match="unknown style"):
        P.idle_motion(2, 30, breathe=2)
    with pytest.raises(KinesicsError, match=">= 0"):
        P.idle_motion(2, 30, sway=-1)
    with pytest.raises(KinesicsError, match="seconds"):
        P.idle_motion(0, 30)
    with pytest.raises(KinesicsError, match="fps"):
        P.idle_motion(2, 0)
    with pytest.raises(KinesicsError, match="seed"):
        P.idle_motion(2, 30, seed=-1)


# ---------------------------------------------------------------------- schedules

def test_schedule_validation():
    S = P.BehaviourSchedule
    ok = S(30.0, np.array([0, 1, -1, 0]), [0.1, 0.0], np.array([0, 1, 1, 0]))
    assert ok.n_frames == 4 and ok.posture.dtype == np.int8 and ok.fidget.dtype == bool
    np.testing.assert_array_equal(ok.nods, [0.0, 0.1])  # sorted
    assert not ok.posture.flags.writeable
    assert ok.duration_s == pytest.approx(4 / 30)
    z = np.zeros(4, dtype=np.int8)
    f = np.zeros(4, dtype=bool)
    cases = [
        (dict(fps=0.0, posture=z, nods=[], fidget=f), "fps"),
        (dict(fps=30.0, posture=np.array([0, 2, 0, 0]), nods=[], fidget=f), "frame 1"),
        (dict(fps=30.0, posture=np.zeros((2, 2)), nods=[], fidget=f), "1-D"),
        (dict(fps=30.0, posture=np.zeros(0), nods=[], fidget=np.zeros(0, bool)), "non-empty"),
        (dict(fps=30.0, posture=np.array([0.5, 0, 0, 0]), nods=[], fidget=f), "frame 0"),
        (dict(fps=30.0, posture=z, nods=[], fidget=np.zeros(5, bool)), r"shape \(4,\)"),
        (dict(fps=30.0, posture=z, nods=[], fidget=np.array([0, 2, 0, 0])), "booleans"),
        (dict(fps=30.0, posture=z, nods=[-0.1], fidget=f), "nod onset"),
        (dict(fps=30.0, posture=z, nods=[4 / 30], fidget=f), "nod onset"),
        (dict(fps=30.0, posture=z, nods=[np.nan], fidget=f), "nod onset"),
        (dict(fps=30.0, posture=z, nods=[[0.1]], fidget=f), "1-D"),
    ]
    for kw, msg in cases:
        with pytest.raises(KinesicsError, match=msg):
            S(**kw)


# ---------------------------------------------------------------------- realise

def test_realise_length_and_determinism():
    s = _schedule(12.0, 29.97, 1)
    a = P.realise(s, seed=2)
    assert a.n_frames == s.n_frames and a.fps == s.fps
    np.testing.assert_array_equal(a.rotations, P.realise(s, seed=2).rotations)
    with pytest.raises(KinesicsError, match="BehaviourSchedule"):
        P.realise("not a schedule")  # type: ignore[arg-type]


def test_realise_neutral_schedule_alone_decides():
    """On the procedural figure, realise has no random postures or nods of its own."""
    fps = 30.0
    s = P.BehaviourSchedule.neutral(int(60 * fps), fps)
    m = P.realise(s, seed=3)
    assert len(Q.detect_nods(m)) == 0
    sig = Q.posture_signal(m)
    assert np.ptp(sig) < 6 * DEG  # idle sway only; a lean is ~10 deg each way
    idle = P.idle_motion(60, fps, seed=3, posture_interval_s=6.0, nod_interval_s=4.0)
    assert np.ptp(Q.posture_signal(idle)) > 10 * DEG
    assert len(Q.detect_nods(idle)) >= 5


def test_lean_sign_follows_the_facing_direction():
    """Lean in puts the head ahead of the hips and slump behind, measured directly from joint
    positions, on the built-in figure and on the same motion turned to face +X and -Z."""
    fps = 30.0
    n = int(4 * fps)
    base = P.idle_motion(4, fps, seed=7, posture_interval_s=0, nod_interval_s=0)
    for yaw, fwd in ((0.0, [0, 0, 1]), (np.pi / 2, [1, 0, 0]), (np.pi, [0, 0, -1])):
        b = _turn(base, yaw)
        np.testing.assert_allclose(B.facing_direction(b.skeleton), fwd, atol=1e-9)
        ahead = {}
        for state in (-1, 0, 1):
            s = P.BehaviourSchedule(fps, np.full(n, state, np.int8), [], np.zeros(n, bool))
            pos = P.realise(s, b, seed=0).global_positions()
            head = b.skeleton.index("head")
            ahead[state] = np.mean((pos[-30:, head] - pos[-30:, 0]) @ np.array(fwd, float))
        assert ahead[1] - ahead[0] > 0.05   # about 10 degrees at 0.6 m
        assert ahead[-1] - ahead[0] < -0.04
        sig = {}
        for state in (-1, 0, 1):
            s = P.BehaviourSchedule(fps, np.full(n, state, np.int8), [], np.zeros(n, bool))
            sig[state] = np.mean(Q.posture_signal(P.realise(s, b, seed=0))[-30:])
        assert sig[1] > sig[0] + 5 * DEG and sig[-1] < sig[0] - 5 * DEG


def test_realise_loops_a_short_base_without_a_seam_pop():
    base = P.idle_motion(5.0, 24.0, seed=8)
    s = P.BehaviourSchedule.neutral(int(20 * 30.0), 30.0)
    m = P.realise(s, base, seed=0)
    assert m.n_frames == s.n_frames and m.fps == 30.0
    step = np.degrees(quat.angle_between(m.rotations[:-1], m.rotations[1:])).max()
    ref = P.realise(P.BehaviourSchedule.neutral(int(5 * 30.0), 30.0), base, seed=0)
    ref_step = np.degrees(quat.angle_between(ref.rotations[:-1], ref.rotations[1:])).max()
    assert step < max(2.0 * ref_step, 3.0)
    jump = np.linalg.norm(np.diff(m.root_pos, axis=0), axis=1).max()
    assert jump < 0.005  # metres per frame: no root teleport at the seam
    # The unmodified base would jump at the seam (so the cross-fade is what prevents it).
    raw = np.degrees(quat.angle_between(base.rotations[-1], base.rotations[0])).max()
    assert raw > 2.0 * ref_step


def _recover(m: Motion, s: P.BehaviourSchedule, thresholds) -> tuple[float, dict, np.ndarray]:
    states = Q.classify_posture(Q.posture_signal(m), thresholds)
    agree = Q.posture_agreement(states, s.posture, s.fps, settle_s=1.0)
    det = Q.detect_nods(m)
    score = Q.score_nods(det, s.nods, margin_s=0.3)
    err = np.array([np.min(np.abs(det - x)) for x in s.nods]) if len(det) else np.array([np.inf])
    return agree, score, err


def test_realise_then_measure_recovers_the_schedule_procedural():
    fps = 30.0
    calib_s = _schedule(60.0, fps, 1)
    calib = P.realise(calib_s, seed=3)
    th = Q.fit_posture_thresholds(Q.posture_signal(calib), calib_s.posture, fps)
    s = _schedule(90.0, fps, 2)
    agree, score, err = _recover(P.realise(s, seed=4), s, th)
    assert agree > 0.9
    assert score["recall"] >= 0.95 and score["precision"] >= 0.95
    assert np.sort(err)[int(0.9 * len(err)) - 1] <= 0.3
    # Thresholds from neutral idle alone (no known answer needed) work as well.
    neutral = P.realise(P.BehaviourSchedule.neutral(s.n_frames, fps), seed=5)
    th0 = Q.fit_posture_thresholds(Q.posture_signal(neutral))
    assert _recover(P.realise(s, seed=4), s, th0)[0] > 0.9


def test_realise_then_measure_recovers_the_schedule_on_real_idle():
    base = _read_reactidle()
    fps = 30.0
    calib_s = _schedule(60.0, fps, 1)
    calib = P.realise(calib_s, base, seed=3)
    th = Q.fit_posture_thresholds(Q.posture_signal(calib), calib_s.posture, fps)
    s = _schedule(90.0, fps, 2)
    m = P.realise(s, base, seed=4, start_s=20.0)
    assert m.n_frames == s.n_frames and m.fps == fps
    agree, score, err = _recover(m, s, th)
    assert agree > 0.9
    assert score["recall"] >= 0.8 and score["precision"] >= 0.8
    assert score["mean_abs_error_s"] <= 0.3
    # The behaviours really are added to the real motion: the arms and legs are untouched
    # except for fidgets, the legs exactly.
    resampled = base.resample(fps)[int(round(20.0 * fps)):][: s.n_frames]
    legs = [base.skeleton.index(n) for n in ("thigh.L", "shin.L", "foot.R")]
    np.testing.assert_allclose(m.rotations[:, legs], resampled.rotations[:, legs], atol=1e-12)


# ---------------------------------------------------------------------- measurement toys





def test_idle_motion_survives_a_bvh_round_trip():
    """The figure's mixed rotation orders, End Sites and float fps write and read back."""
    try:
        from kinesics.motion.bvh import format_bvh, parse_bvh
    except ImportError:  # pragma: no cover - the BVH writer is another area's
        pytest.skip("kinesics.motion.bvh.format_bvh is not available yet")
    m = P.idle_motion(3.0, 29.97, seed=9)
    back = parse_bvh(format_bvh(m))
    assert back.skeleton.topology_difference(m.skeleton) is None
    assert back.skeleton.channels == m.skeleton.channels
    np.testing.assert_allclose(back.skeleton.offsets, m.skeleton.offsets, atol=1e-6)
    np.testing.assert_allclose(back.skeleton.end_site_offsets, m.skeleton.end_site_offsets,
                               atol=1e-6)
    assert back.n_frames == m.n_frames and back.fps == pytest.approx(29.97, rel=1e-6)
    assert np.degrees(quat.angle_between(back.rotations, m.rotations)).max() < 1e-4
    np.testing.assert_allclose(back.translations, m.translations, atol=2e-6)
    np.testing.assert_allclose(back.end_site_positions(), m.end_site_positions(), atol=1e-5)


def test_nod_riding_on_a_posture_transition_is_found():
    """A nod that starts as the figure leaves a lean is found: head pitch is measured on the
    upper torso (a whole-body lean is not a nod) and high-passed by a top-hat (a running
    median would halve the nod); the transitions alone are not nods."""
    fps = 30.0
    n = int(20 * fps)
    t = np.arange(n) / fps
    posture = np.where(t < 10.0, 1, 0).astype(np.int8)
    posture[t >= 15.0] = -1
    with_nod = P.BehaviourSchedule(fps, posture, [10.05], np.zeros(n, bool))
    m = P.realise(with_nod, seed=0, double_nod_share=0.0)
    det = Q.detect_nods(m)
    assert len(det) == 1 and abs(det[0] - 10.05) < 0.2
    sig = Q.nod_signal(m)
    assert sig[int(10 * fps):int(11 * fps)].max() > 7 * DEG  # most of the 12-degree nod
    without = P.realise(P.BehaviourSchedule(fps, posture, [], np.zeros(n, bool)), seed=0)
    assert len(Q.detect_nods(without)) == 0
    assert Q.nod_signal(without).max() < 3 * DEG
