"""Sync events, clock fit and alignment on synthetic takes with a known offset and drift."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from kinesics.capture.sync import (
    MotionEventConfig,
    align_take,
    cue_scores,
    detect_audio_cues,
    detect_motion_events,
    find_audio_cues,
    find_motion_events,
    fit_sync,
    motion_speed,
    resample_clock,
)
from kinesics.errors import CaptureError
from tests.capture.synthetic import fake_speech, listener_motion, synthetic_take
from tests.conftest import speech_files

SR = 16000.0


@pytest.fixture(scope="module")
def speech() -> np.ndarray:
    return fake_speech(16.0, SR, seed=7)


def _real_speech(seconds: float) -> tuple[np.ndarray, float]:
    files = speech_files("beat")
    if not files:
        pytest.skip("shared speech data (speech/beat) not found")
    import soundfile as sf

    x, sr = sf.read(str(files[0]), dtype="float64", always_2d=True)
    x = x.mean(axis=1)[: int(seconds * sr)]
    return 0.7 * x / np.max(np.abs(x)), float(sr)


# ---------------------------------------------------------------------------- fit


def test_fit_sync_two_events_is_exact():
    offset, drift = 0.37, 1 + 250e-6
    m = np.array([3.1, 95.4])
    fit = fit_sync(offset + drift * m, m)
    assert fit.offset_s == pytest.approx(offset, abs=1e-12)
    assert fit.drift_ppm == pytest.approx((drift - 1) * 1e6, abs=1e-6)
    assert fit.residual_s == 0.0


def test_fit_sync_least_squares_with_more_events(rng):
    m = np.array([2.0, 30.0, 61.0, 90.0])
    noise = np.array([0.004, -0.003, 0.002, -0.003])
    a = -0.5 + 0.9999 * m + noise
    fit = fit_sync(a, m)
    A = np.stack([np.ones(4), m], 1)
    coef = np.linalg.solve(A.T @ A, A.T @ a)  # normal equations by hand
    assert (fit.offset_s, 1 + fit.drift_ppm * 1e-6) == pytest.approx(tuple(coef), abs=1e-9)
    res = a - A @ coef
    assert fit.residual_s == pytest.approx(np.sqrt(np.mean(res ** 2)), rel=1e-9)
    assert fit.residual_s > 0


def test_fit_sync_refuses_bad_input():
    with pytest.raises(CaptureError, match="same number"):
        fit_sync([1.0, 2.0], [1.0])
    with pytest.raises(CaptureError, match="same time"):
        fit_sync([1.0, 2.0], [1.0, 1.0])
    with pytest.raises(CaptureError, match="do not match"):
        fit_sync([1.0, 50.0], [1.0, 40.0])  # a 25 % clock ratio is no drift


# ---------------------------------------------------------------------------- resampling


def test_resample_clock_integer_shift_is_an_exact_copy(rng):
    x = rng.standard_normal(1000)
    y = resample_clock(x, 1000.0, 0.1, 0.0, 1000)
    np.testing.assert_array_equal(y[:900], x[100:])
    assert np.all(y[900:] == 0)
    y = resample_clock(x, 1000.0, -0.05, 0.0, 200)
    assert np.all(y[:50] == 0)
    np.testing.assert_array_equal(y[50:], x[:150])


@pytest.mark.parametrize("offset_s, drift_ppm, start_s", [(0.01234, 0.0, 0.0), (-0.0307, 0.0, 0.01),
                                                      (0.0123, 120.0, 0.0), (-0.02, -150.0, 0.05)])
def test_resample_clock_is_the_lanczos_interpolation(rng, offset_s, drift_ppm, start_s):
    # output n is sum_k x[floor(p) + k] sinc(d) sinc(d / taps), normalised, d = p - floor(p) - k,
    # p = (offset + drift (start + n / sr)) sr; outside the input: zeros (both ends covered)
    sr, taps = 1000.0, 8
    x = rng.standard_normal(400)
    n_out = 450
    y = resample_clock(x, sr, offset_s, drift_ppm, n_out, start_s=start_s, taps=taps)
    p = (offset_s + (1 + drift_ppm * 1e-6) * (start_s + np.arange(n_out) / sr)) * sr
    k = np.arange(-taps + 1, taps + 1)
    idx = np.floor(p).astype(int)[:, None] + k
    d = p[:, None] - idx
    w = np.sinc(d) * np.sinc(d / taps)
    w /= w.sum(axis=1, keepdims=True)
    vals = np.where((idx >= 0) & (idx < x.size), x[np.clip(idx, 0, x.size - 1)], 0.0)
    np.testing.assert_allclose(y, np.sum(w * vals, axis=1), atol=1e-10)


def test_resample_clock_undoes_drift_on_a_tone():
    sr, f = 16000.0, 440.0
    offset, drift = 0.25, 1 + 500e-6
    a = np.arange(int(5 * sr)) / sr
    x = np.sin(2 * np.pi * f * a)
    n = int(4 * sr)
    y = resample_clock(x, sr, offset, (drift - 1) * 1e6, n)
    t = np.arange(n) / sr
    expected = np.sin(2 * np.pi * f * (offset + drift * t))
    assert np.max(np.abs(y - expected)) < 1e-3


# ---------------------------------------------------------------------------- events


def test_motion_events_found_between_frames():
    ev = [4.123, 27.871]
    m = listener_motion(32.0, ev, fps=30.0, seed=2)
    s, e = detect_motion_events(m)
    assert s == pytest.approx(ev[0], abs=1 / 30)
    assert e == pytest.approx(ev[1], abs=1 / 30)
    assert find_motion_events(m).size == 2  # the idle sway in between is no event


def test_motion_speed_is_unit_free():
    m = listener_motion(8.0, [4.0], fps=30.0, seed=1)
    from kinesics.motion import Motion, Skeleton

    sk = m.skeleton
    big = Skeleton(sk.names, sk.parents, sk.offsets * 100, sk.channels, sk.end_site_parents,
                   sk.end_site_offsets * 100, sk.position_absolute)
    m100 = Motion(big, m.translations * 100, m.rotations, m.fps)
    np.testing.assert_allclose(motion_speed(m100)[1], motion_speed(m)[1], rtol=1e-9)


@pytest.mark.parametrize("missing", ["start", "end"])
def test_missing_motion_event_names_end_and_stream(missing):
    ev = [20.0] if missing == "start" else [4.0]
    m = listener_motion(26.0, ev, fps=30.0, seed=3)
    with pytest.raises(CaptureError, match=f"in the motion at the {missing} of the take"):
        detect_motion_events(m)


def test_still_motion_has_no_event():
    m = listener_motion(20.0, [], fps=30.0, seed=0, sway_deg=0.0, noise_deg=0.0)
    with pytest.raises(CaptureError, match="motion at the start"):
        detect_motion_events(m)


@pytest.mark.parametrize("missing", ["start", "end"])
def test_missing_audio_cue_names_end_and_stream(speech, missing):
    tk = synthetic_take(speech, SR, seed=4)
    x = tk.audio.copy()
    c = tk.audio_cues_s[0 if missing == "start" else 1]
    i = int(round(c * SR))
    x[i - 100:i + 2000] = 0.0  # the cue was not recorded
    with pytest.raises(CaptureError, match=f"in the audio at the {missing} of the take"):
        detect_audio_cues(x, SR)
    with pytest.raises(CaptureError, match=f"audio at the {missing}"):
        align_take(tk.motion, x, SR)


def test_cue_detection_survives_noise_and_speech(speech, rng):
    tk = synthetic_take(speech, SR, seed=5, noise=0.0)
    # loud noise: white noise 3 dB above the cue's RMS (0.8 / sqrt 2) over the whole take
    x = tk.audio + 0.8 * rng.standard_normal(tk.audio.size)
    s, e = detect_audio_cues(x, SR)
    assert s == pytest.approx(tk.audio_cues_s[0], abs=2 / SR)
    assert e == pytest.approx(tk.audio_cues_s[1], abs=2 / SR)
    # speech and noise alone score far below the threshold
    assert cue_scores(speech + 0.05 * rng.standard_normal(speech.size), SR)[0].max() < 0.4
    assert find_audio_cues(speech, SR)[0].size == 0


def test_real_speech_does_not_look_like_the_cue():
    x, sr = _real_speech(30.0)
    assert cue_scores(x, sr)[0].max() < 0.45


# ---------------------------------------------------------------------------- alignment


CASES = [
    (0.8, 1 + 150e-6, 30.0),
    (-0.6, 1 - 300e-6, 30.0),
    (2.3, 1.0, 24.0),
    (0.05, 1 + 800e-6, 120.0),
]


@pytest.mark.parametrize(("offset", "drift", "fps"), CASES)
def test_align_recovers_offset_and_drift_within_a_frame(speech, offset, drift, fps):
    tk = synthetic_take(speech, SR, offset_s=offset, drift=drift, fps=fps, seed=int(fps))
    # 800 ppm is beyond the default --max-drift-ppm (300): allowed here explicitly
    m, y, rep = align_take(tk.motion, tk.audio, SR, max_drift_ppm=1000.0)
    frame = 1 / fps
    span = tk.motion_events_s[1] - tk.motion_events_s[0]
    assert abs(rep.offset_s - offset) < frame
    assert abs(1 + rep.drift_ppm * 1e-6 - drift) * span < frame
    assert abs(1 + rep.drift_ppm * 1e-6 - drift) * tk.motion.duration_s < frame
    assert rep.motion_events_s == pytest.approx(tk.motion_events_s, abs=frame)
    assert rep.audio_events_s == pytest.approx(tk.audio_cues_s, abs=1 / SR)
    # the output: motion frames between the cues, audio on the motion clock, same length
    assert m.n_frames == rep.n_frames == rep.end_frame - rep.start_frame
    # the kept frames run from the frame holding the start cue to the one holding the end cue
    # (the cues put on the motion clock by the fit; the events lie within the alignment's
    # uncertainty of them)
    ratio = 1 + rep.drift_ppm * 1e-6
    c0, c1 = ((np.array(rep.audio_events_s) - rep.offset_s) / ratio)
    assert 0 <= c0 * fps - rep.start_frame < 1
    assert 0 <= c1 * fps - (rep.end_frame - 1) < 1
    assert np.all(np.abs(np.array(rep.motion_events_s) - (c0, c1))
                  <= 3 * np.array(rep.alignment_sigma_s))
    assert y.size == rep.n_samples
    assert int(np.floor(y.size * fps / SR + 1e-9)) == m.n_frames
    np.testing.assert_array_equal(m.rotations, tk.motion.rotations[rep.start_frame:rep.end_frame])
    # in the aligned audio the cues sit where the actor moved in the aligned motion
    cues, _ = find_audio_cues(y, SR)
    t0 = rep.start_frame / fps
    assert cues[0] == pytest.approx(tk.motion_events_s[0] - t0, abs=frame)
    # the end cue is cut off (kept span ends at the end cue's frame): look with extra samples
    y2 = resample_clock(tk.audio, SR, rep.offset_s, rep.drift_ppm, y.size + int(SR), start_s=t0)
    cues2, _ = find_audio_cues(y2, SR)
    assert cues2[-1] == pytest.approx(tk.motion_events_s[1] - t0, abs=frame)


def test_align_with_real_speech_and_trims(rng):
    x, sr = _real_speech(12.0)
    tk = synthetic_take(x, sr, offset_s=1.234, drift=1 - 200e-6, fps=30.0, seed=9, noise=0.02)
    m, y, rep = align_take(tk.motion, tk.audio, sr, trim_start_s=2.0, trim_end_s=1.0)
    assert abs(rep.offset_s - 1.234) < 1 / 30
    assert abs(rep.drift_ppm + 200.0) * 1e-6 * tk.motion.duration_s < 1 / 30
    span = tk.motion_events_s[1] - tk.motion_events_s[0] - 3.0
    assert m.n_frames == pytest.approx(span * 30 + 1, abs=1.01)  # both end frames kept
    # the trimmed take starts at the speech onset (settle_s = 2 s after the start cue)
    assert rep.audio_start_s == pytest.approx(tk.audio_cues_s[0] + 2.0, abs=1 / 30)
    n = int(3 * sr)
    xc = signal.correlate(y[:n], x[:n], mode="full", method="fft")
    lag = int(np.argmax(xc)) - (n - 1)
    # the speech begins (true cue time + 2 s) - (time of kept frame 0) into the aligned audio
    expected = (tk.motion_events_s[0] + 2.0 - rep.start_frame / 30) * sr
    assert abs(lag - expected) < sr / 30
    # it is the speech (normalised correlation near 1), not noise or a countdown
    assert xc.max() / (np.linalg.norm(y[:n]) * np.linalg.norm(x[:n])) > 0.7


def test_reaction_time_moves_the_offset(speech):
    tk = synthetic_take(speech, SR, offset_s=0.5, drift=1.0, seed=11)
    _, _, r0 = align_take(tk.motion, tk.audio, SR)
    _, _, r1 = align_take(tk.motion, tk.audio, SR, reaction_s=0.25)
    assert r1.offset_s - r0.offset_s == pytest.approx(0.25, abs=1e-3)
    assert r1.drift_ppm == pytest.approx(r0.drift_ppm, abs=1e-3)


def test_motion_config_thresholds_matter():
    m = listener_motion(30.0, [4.0, 26.0], fps=30.0, seed=5)
    with pytest.raises(CaptureError, match="motion at the start"):
        detect_motion_events(m, MotionEventConfig(hold_s=10.0))


# ---------------------------------------------------------------------------- real idle motion


def test_events_on_real_idle_motion(reactidle):
    """Real idle fidgets are not taken for the sync moves inserted around them."""
    from kinesics.motion.bvh import read_bvh
    from tests.capture.synthetic import insert_sync_moves

    m = read_bvh(reactidle[0])
    m = m[: int(60 * m.fps)]
    ev = [6.013, 53.377]
    mm = insert_sync_moves(m, ev, ["upper_arm.L", "upper_arm.R"], seed=1)
    s, e = detect_motion_events(mm)
    assert s == pytest.approx(ev[0], abs=1 / m.fps)
    assert e == pytest.approx(ev[1], abs=1 / m.fps)


def test_events_on_procedural_idle_motion():
    procedural = pytest.importorskip("kinesics.synth.figure")
    from tests.capture.synthetic import insert_sync_moves

    m = procedural.idle_motion(40.0, fps=60.0, seed=3)
    ev = [5.51, 34.07]
    mm = insert_sync_moves(m, ev, ["left_arm", "right_arm"], seed=2)
    s, e = detect_motion_events(mm)
    assert s == pytest.approx(ev[0], abs=1 / 60)
    assert e == pytest.approx(ev[1], abs=1 / 60)
