"""``kinesics countdown`` and ``kinesics sync`` through the dispatcher."""

from __future__ import annotations

import json

import numpy as np
import pytest
import soundfile as sf

from kinesics.capture import detect_audio_cues, load_capture, save_audio
from kinesics.cli import main
from kinesics.motion.bvh import read_bvh, write_bvh
from tests.capture.synthetic import fake_speech, synthetic_take

SR = 16000


def test_countdown_command(tmp_path, capsys):
    speech = tmp_path / "speech.wav"
    save_audio(speech, fake_speech(5.0, SR, seed=1), SR)
    out, meta = tmp_path / "stim.wav", tmp_path / "stim.json"
    rc = main(["countdown", str(speech), "--out", str(out), "--meta", str(meta), "--json"])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    saved = json.loads(meta.read_text())
    assert printed["start_cue_s"] == saved["start_cue_s"]
    x, sr = sf.read(out, dtype="float64")
    assert sr == SR and x.size / sr == pytest.approx(saved["duration_s"], abs=1e-3)
    s, e = detect_audio_cues(x, sr)
    assert s == pytest.approx(saved["start_cue_s"], abs=1e-3)
    assert e == pytest.approx(saved["end_cue_s"], abs=1e-3)
    assert saved["speech_end_s"] - saved["speech_start_s"] == pytest.approx(5.0, abs=1e-3)
    rc = main(["countdown", str(speech), "--out", str(tmp_path / "b.wav")])
    assert rc == 0 and "start cue at" in capsys.readouterr().out


@pytest.fixture(scope="module")
def raw_take(tmp_path_factory):
    d = tmp_path_factory.mktemp("raw")
    tk = synthetic_take(fake_speech(10.0, SR, seed=4), SR, offset_s=0.7, drift=1 + 300e-6,
                        fps=30.0, seed=6)
    write_bvh(tk.motion, d / "t1.bvh")
    save_audio(d / "t1.wav", tk.audio, SR)
    return d, tk


def test_sync_command_writes_a_loadable_aligned_take(raw_take, tmp_path, capsys):
    d, tk = raw_take
    out = tmp_path / "capture"
    rc = main(["sync", str(d / "t1.bvh"), str(d / "t1.wav"), "--out", str(out), "--json"])
    assert rc == 0
    rep = json.loads(capsys.readouterr().out)
    assert abs(rep["offset_s"] - 0.7) < 1 / 30
    # 300 ppm over the 16 s between the cues is 5 ms: less than two standard deviations of a
    # two-event drift at 30 fps, so drift is not fitted, and the report says so
    span = rep["motion_events_s"][1] - rep["motion_events_s"][0]
    assert 300.0 < 2 * rep["drift_sigma_ppm"] and not rep["drift_fitted"]
    assert rep["drift_ppm"] == 0.0 and any("not distinguishable" in w for w in rep["notes"])
    # the alignment is then off at the ends by about half the drift over the span, no more
    assert max(map(abs, rep["residuals_s"])) < 300e-6 * span / 2 + 3 * max(rep["event_sigma_s"])
    m = read_bvh(out / "t1.bvh")
    x, sr = sf.read(out / "t1.wav", dtype="float64")
    assert m.n_frames == rep["n_frames"] and x.size == rep["n_samples"] and sr == SR
    np.testing.assert_allclose(m.rotations, tk.motion.rotations[rep["start_frame"]:
                                                                 rep["end_frame"]], atol=1e-5)
    # an aligned take is a valid capture: durations agree exactly
    cap = load_capture(out).with_features()
    assert cap.names == ("t1",) and cap["t1"].features.n_frames == m.n_frames
    # human-readable report
    rc = main(["sync", str(d / "t1.bvh"), str(d / "t1.wav"), "--out", str(out), "--name", "x",
               "--trim-start", "1.0"])
    text = capsys.readouterr().out
    assert rc == 0 and "offset +0.7" in text and "drift not fitted" in text
    assert "alignment error at the events" in text
    assert read_bvh(out / "x.bvh").n_frames == pytest.approx(m.n_frames - 30, abs=1)


def test_sync_command_error_names_stream_and_end(raw_take, tmp_path, capsys):
    d, tk = raw_take
    x = tk.audio.copy()
    i = int(round(tk.audio_cues_s[1] * SR))
    x[i - 100:] = 0.0  # recording stopped before the end cue
    save_audio(tmp_path / "cut.wav", x, SR)
    rc = main(["sync", str(d / "t1.bvh"), str(tmp_path / "cut.wav"), "--out",
               str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2
    assert "no sync cue found in the audio at the end of the take" in err
    assert not (tmp_path / "o" / "t1.bvh").exists()


def test_sync_command_refuses_a_late_end_move_and_takes_hand_marks(tmp_path, capsys):
    from tests.capture.sync_sim import SimSpec, simulate

    tk = simulate(SimSpec(seed=5, fps=30.0, speech_s=12.0, idle="procedural", end="late",
                          late_s=0.6, offset_s=0.4, drift_ppm=50.0))
    write_bvh(tk.motion, tmp_path / "late.bvh")
    save_audio(tmp_path / "late.wav", tk.audio, int(tk.sample_rate))
    args = ["sync", str(tmp_path / "late.bvh"), str(tmp_path / "late.wav"), "--out",
            str(tmp_path / "o"), "--reaction-s", "0.15"]
    rc = main(args)
    err = capsys.readouterr().err
    assert rc == 2 and "the end move" in err and "comes +6" in err and "--start-move" in err
    assert not (tmp_path / "o" / "late.bvh").exists()
    # one mark alone is refused before any work
    assert main(args + ["--start-move", "5.0"]) == 2
    assert "--start-move and --end-move go together" in capsys.readouterr().err
    # the two moves marked by hand (the actor was late at the end on purpose), offset only
    on0, on1 = tk.move_onsets_s
    rc = main(args + ["--start-move", f"{on0:.3f}", "--end-move", f"{on1:.3f}", "--drift",
                      "none", "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert rc == 0 and rep["motion_events_s"] == pytest.approx([on0, on1], abs=0.02)
    assert any("marked by hand" in w for w in rep["warnings"])
