"""``kinesics features`` through the CLI dispatcher."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import soundfile as sf

from kinesics.audio import ProsodyConfig, extract_features, read_audio
from kinesics.cli import main
from tests.audio.signals import harmonic


@pytest.fixture
def wav(tmp_path):
    sr = 16000
    x = np.concatenate([harmonic(200.0, 1.5, sr), np.zeros(sr // 2), harmonic(260.0, 1.0, sr)])
    p = tmp_path / "voice.wav"
    sf.write(str(p), np.stack([x, 0.5 * x], axis=1), sr, subtype="PCM_16")
    return p


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.reader(fh))


def test_features_csv_and_plot(tmp_path, wav, capsys):
    out, png = tmp_path / "f.csv", tmp_path / "f.png"
    assert main(["features", str(wav), "--out", str(out), "--plot", str(png)]) == 0
    rows = _rows(out)
    expected = extract_features(read_audio(wav), 30.0)
    assert rows[0] == ["time_s", "pitch_hz", "intensity_db", *expected.names]
    assert rows[0][3:8] == ["pitch_mean", "pitch_var", "intensity_mean", "intensity_var",
                            "voiced_share"]
    body = rows[1:]
    assert len(body) == expected.n_frames
    got = np.array([[float(v) for v in r[3:]] for r in body])
    np.testing.assert_allclose(got, expected.values, rtol=1e-5, atol=1e-4)
    times = np.array([float(r[0]) for r in body])
    np.testing.assert_allclose(times, np.arange(len(body)) / 30.0, atol=1e-6)
    # raw pitch: 200 Hz in the first tone, empty in the silence, 260 Hz in the second
    pitch = [r[1] for r in body]
    in_silence = [pitch[i] for i in range(len(body)) if 1.6 < times[i] < 1.9]
    assert in_silence and all(p == "" for p in in_silence)
    first = [float(pitch[i]) for i in range(len(body)) if 0.2 < times[i] < 1.3]
    assert first and np.all(np.abs(np.array(first) - 200) < 2)
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    assert "frames at 30 fps" in capsys.readouterr().out
    assert not list(tmp_path.glob(".*.tmp"))  # atomic writes leave no temp files


def test_features_options_and_json(tmp_path, wav, capsys):
    out = tmp_path / "g.csv"
    code = main(["features", str(wav), "--out", str(out), "--fps", "24", "--channel", "1",
                 "--window", "0.5", "--semitones", "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] == len(_rows(out)) - 1 == int(3.0 * 24 + 1e-9)
    assert summary["semitones"] is True and summary["window_s"] == 0.5
    assert 190 < summary["median_pitch_hz"] < 270
    lo, hi = summary["latency_s"]
    assert 0 < lo < hi
    cfg = ProsodyConfig(window_s=0.5, semitones=True)
    expected = extract_features(read_audio(wav, channel=1), 24.0, cfg)
    got = np.array([[float(v) for v in r[3:]] for r in _rows(out)[1:]])
    np.testing.assert_allclose(got, expected.values, rtol=1e-5, atol=1e-4)


def test_features_errors_exit_2(tmp_path, wav, capsys):
    out = tmp_path / "x.csv"
    assert main(["features", str(tmp_path / "missing.wav"), "--out", str(out)]) == 2
    assert "missing.wav: no such file" in capsys.readouterr().err
    assert main(["features", str(wav), "--out", str(out), "--channel", "5"]) == 2
    assert "channel 5 does not exist" in capsys.readouterr().err
    assert main(["features", str(wav), "--out", str(out), "--fps", "0"]) == 2
    assert main(["features", str(wav), "--out", str(out), "--window", "9"]) == 2
    assert "shorter than the 9 s feature window" in capsys.readouterr().err
    assert main(["features", str(wav), "--out", str(tmp_path / "no" / "x.csv")]) == 2
    assert not out.exists()


def _old_csv_rows(times, track, pitch_hz, intensity_db) -> str:
    """The CSV lines as written before issue 19 (a call per value), kept as the reference."""
    def fmt(v: float) -> str:
        return "" if not np.isfinite(v) else f"{v:.6g}"

    return "".join(
        ",".join([f"{times[i]:.6f}", fmt(pitch_hz[i]), fmt(intensity_db[i]),
                  *(fmt(v) for v in track.values[i])]) + "\r\n"
        for i in range(track.n_frames))


def test_csv_lines_are_the_same_text_as_before(speech_dir):
    from kinesics.audio import features_and_frames
    from kinesics.cli.audio import _csv_rows

    audio = read_audio(sorted((speech_dir / "beat").glob("*.wav"))[0])
    track, pitch, inten = features_and_frames(audio, 30.0, ProsodyConfig())
    track = track[:600]
    pitch, inten = pitch[:600].copy(), inten[:600]
    assert np.isnan(pitch).any() and np.isfinite(pitch).any()
    pitch[3] = np.inf  # not finite: empty, as before
    new = _csv_rows(track.times_s(), track, pitch, inten)
    assert new == _old_csv_rows(track.times_s(), track, pitch, inten)
    assert new.count("\r\n") == 600 and ",," in new
