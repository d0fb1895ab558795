"""Reading audio: formats, channels, and clear errors."""

from __future__ import annotations

import numpy as np
import pytest
import soundfile as sf

from kinesics.audio import Audio, read_audio
from kinesics.errors import AudioError, KinesicsError
from tests.conftest import speech_files

SR = 16000


def _write(path, data, sr=SR, subtype=None, fmt=None):
    sf.write(str(path), data, sr, subtype=subtype, format=fmt)
    return path


@pytest.mark.parametrize("subtype,tol", [("PCM_U8", 1 / 64), ("PCM_16", 1e-4), ("PCM_24", 1e-6),
                                         ("PCM_32", 1e-8), ("FLOAT", 1e-7), ("DOUBLE", 0.0)])
def test_reads_every_sample_format(tmp_path, rng, subtype, tol):
    x = 0.8 * np.sin(np.linspace(0, 60, 4000)) + 0.01 * rng.standard_normal(4000)
    p = _write(tmp_path / f"a_{subtype}.wav", x, subtype=subtype)
    a = read_audio(p)
    assert a.samples.dtype == np.float64 and a.samples.shape == (4000,)
    assert a.sample_rate == SR and a.path == str(p)
    np.testing.assert_allclose(a.samples, x, atol=tol)
    assert a.duration_s == pytest.approx(4000 / SR)
    assert not a.samples.flags.writeable


@pytest.mark.parametrize("sr", [8000, 11025, 22050, 44100, 48000, 96000])
def test_any_sample_rate(tmp_path, sr):
    a = read_audio(_write(tmp_path / "r.wav", np.zeros(sr // 10), sr=sr))
    assert a.sample_rate == float(sr) and a.n_samples == sr // 10


def test_stereo_mixdown_and_channel_pick(tmp_path):
    left = np.linspace(-0.5, 0.5, 1000)
    right = np.full(1000, 0.25)
    p = _write(tmp_path / "st.wav", np.stack([left, right], axis=1), subtype="FLOAT")
    np.testing.assert_allclose(read_audio(p).samples, (left + right) / 2, atol=1e-7)
    np.testing.assert_allclose(read_audio(p, channel=0).samples, left, atol=1e-7)
    np.testing.assert_allclose(read_audio(p, channel=1).samples, right, atol=1e-7)
    with pytest.raises(AudioError, match=r"channel 2 does not exist.*2 channel\(s\)"):
        read_audio(p, channel=2)
    with pytest.raises(AudioError, match="channel -1 does not exist"):
        read_audio(p, channel=-1)


@pytest.mark.parametrize("fmt,ext", [("FLAC", "flac"), ("OGG", "ogg")])
def test_flac_and_ogg(tmp_path, fmt, ext):
    if fmt not in sf.available_formats():
        pytest.skip(f"libsndfile here cannot write {fmt}")
    x = 0.5 * np.sin(2 * np.pi * 220 * np.arange(8000) / SR)
    subtype = "VORBIS" if fmt == "OGG" else "PCM_16"
    p = _write(tmp_path / f"a.{ext}", x, subtype=subtype, fmt=fmt)
    a = read_audio(p)
    assert a.n_samples == 8000
    tol = 0.05 if fmt == "OGG" else 1e-4  # Vorbis is lossy
    assert np.max(np.abs(a.samples - x)) < tol


def test_missing_file(tmp_path):
    with pytest.raises(AudioError, match=r"nope\.wav: no such file"):
        read_audio(tmp_path / "nope.wav")


def test_folder_is_not_a_file(tmp_path):
    with pytest.raises(AudioError, match="not a file"):
        read_audio(tmp_path)


def test_unreadable_format(tmp_path):
    p = tmp_path / "text.wav"
    p.write_text("this is not audio\n" * 20)
    with pytest.raises(AudioError, match=r"text\.wav: cannot read it as audio"):
        read_audio(p)


def test_truncated_header(tmp_path):
    p = _write(tmp_path / "t.wav", np.zeros(1000))
    p.write_bytes(p.read_bytes()[:20])
    with pytest.raises(AudioError, match=r"t\.wav"):
        read_audio(p)


def test_empty_file(tmp_path):
    p = _write(tmp_path / "empty.wav", np.zeros(0))
    with pytest.raises(AudioError, match=r"empty\.wav: the file holds no audio samples"):
        read_audio(p)


def test_too_short_for_min_duration(tmp_path):
    p = _write(tmp_path / "short.wav", np.zeros(SR // 2))
    with pytest.raises(AudioError, match=r"lasts 0\.500 s, shorter than the 1 s required"):
        read_audio(p, min_duration_s=1.0)
    assert read_audio(p, min_duration_s=0.5).duration_s == 0.5


def test_non_finite_samples(tmp_path):
    x = np.zeros(2000)
    x[1600] = np.nan
    x[1700] = np.inf
    p = _write(tmp_path / "nan.wav", x, subtype="FLOAT")
    with pytest.raises(AudioError,
                       match=r"nan\.wav: 2 non-finite sample.*0\.100 s \(sample 1600\)"):
        read_audio(p)


def test_digital_silence_is_valid(tmp_path):
    a = read_audio(_write(tmp_path / "z.wav", np.zeros(SR)))
    assert np.all(a.samples == 0)


def test_from_array():
    a = Audio.from_array(np.array([[0.2, 0.4], [0.0, -1.0]]), 8000)
    np.testing.assert_allclose(a.samples, [0.3, -0.5])
    assert Audio.from_array(np.array([[0.2, 0.4]]), 8000, channel=1).samples[0] == 0.4
    with pytest.raises(AudioError, match="empty"):
        Audio.from_array(np.zeros(0), 8000)
    with pytest.raises(AudioError, match=r"shape \(N,\) or \(N, channels\)"):
        Audio.from_array(np.zeros((2, 2, 2)), 8000)
    with pytest.raises(AudioError, match="sample rate must be positive"):
        Audio.from_array(np.zeros(10), 0)
    with pytest.raises(AudioError, match="non-finite"):
        Audio.from_array(np.array([0.0, np.nan]), 8000)
    assert issubclass(AudioError, KinesicsError)


def test_shared_real_files_read():
    beat = [p for p in speech_files("beat") if p.name == "2_scott_0_1_1.wav"]
    rav = speech_files("ravdess")
    if not beat or not rav:
        pytest.skip("shared speech data not found")
    assert sf.info(str(beat[0])).subtype == "FLOAT"
    a = read_audio(beat[0])
    assert a.sample_rate == 16000 and a.duration_s > 50
    assert np.max(np.abs(a.samples)) <= 1.0 + 1e-6
    b = read_audio(rav[0])
    assert b.sample_rate == 48000 and sf.info(str(rav[0])).channels == 2
    c0, c1 = read_audio(rav[0], channel=0), read_audio(rav[0], channel=1)
    np.testing.assert_allclose(b.samples, (c0.samples + c1.samples) / 2)
