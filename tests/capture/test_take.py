"""Capture folders: pairing, durations, capture.toml, offsets/drift, skeletons, features."""

from __future__ import annotations

import os

import numpy as np
import pytest
import soundfile as sf

from kinesics.audio import Audio, ProsodyConfig, extract_features
from kinesics.capture import (
    load_capture,
    read_capture_toml,
    save_audio,
    save_take,
    write_capture_toml,
)
from kinesics.errors import CaptureError, KinesicsError, SkeletonMismatchError
from kinesics.motion import Motion
from kinesics.motion.bvh import write_bvh
from tests.capture.synthetic import NAMES, fake_speech, listener_motion, skeleton


def loaded(*args, **kwargs):
    """A capture loaded and given its voice features (the two stages a trainer runs)."""
    return load_capture(*args, **kwargs).with_features()


SR = 16000


@pytest.fixture(scope="module")
def motion() -> Motion:
    return listener_motion(6.0, [2.0], fps=30.0, seed=1)


@pytest.fixture(scope="module")
def speech() -> np.ndarray:
    return fake_speech(6.0, SR, seed=2)


@pytest.fixture
def folder(tmp_path, motion, speech):
    save_take(tmp_path, "a", motion, speech, SR)
    save_take(tmp_path, "b", motion, fake_speech(6.0, SR, seed=3), SR)
    return tmp_path


def test_load_two_takes_on_the_motion_axis(folder, motion, speech):
    cap = loaded(folder)
    assert cap.names == ("a", "b")
    assert len(cap) == 2 and cap["b"] is cap.takes[1]
    for t in cap:
        assert t.features.n_frames == t.motion.n_frames == motion.n_frames
        assert t.features.fps == t.motion.fps == 30.0
        assert t.offset_s == 0.0 and t.drift_ppm == 0.0
        assert t.bvh_path == folder / f"{t.name}.bvh" and t.audio_path == folder / f"{t.name}.wav"
    # the features are those of the file's audio itself (same length, no shift)
    wav, _ = sf.read(folder / "a.wav", dtype="float64")
    direct = extract_features(Audio(wav, SR), 30.0)
    np.testing.assert_array_equal(cap["a"].features.values, direct.values)
    assert cap["a"].features.names == direct.names
    np.testing.assert_allclose(cap["a"].motion.rotations, motion.rotations, atol=1e-5)
    assert not [p for p in os.listdir(folder) if p.startswith(".")]  # no temp files left


def test_take_selection_and_unknown_names(folder):
    cap = loaded(folder, takes=["b"])
    assert cap.names == ("b",)
    assert loaded(folder, takes=["b", "a"]).names == ("b", "a")
    with pytest.raises(CaptureError, match=r"no take 'zz'; takes are: a, b"):
        loaded(folder, takes=["zz"])
    with pytest.raises(CaptureError, match="no take 'q'"):
        loaded(folder)["q"]


def test_short_audio_within_tolerance_is_padded(tmp_path, motion, speech):
    save_take(tmp_path, "s", motion, speech[: int(5.7 * SR)], SR)
    cap = loaded(tmp_path)
    t = cap["s"]
    assert t.features.n_frames == motion.n_frames
    assert cap.meta["takes"]["s"]["padded_s"] == pytest.approx(0.3)
    assert np.all(np.isfinite(t.features.values))
    # the audio on the motion clock: the recording, then digital silence to the motion's end
    n = int(5.7 * SR)
    assert t.audio.samples.size == 6 * SR
    np.testing.assert_allclose(t.audio.samples[:n], speech[:n], atol=1 / 32768)
    assert np.all(t.audio.samples[n:] == 0)


def test_durations_that_disagree_name_both_numbers(tmp_path, motion, speech):
    save_take(tmp_path, "late", motion, speech[: 4 * SR], SR)
    with pytest.raises(CaptureError, match="take 'late': motion lasts") as ei:
        loaded(tmp_path)
    msg = str(ei.value)
    assert "'late'" in msg and "6.000 s" in msg and "4.000 s" in msg and "180 frames" in msg
    write_capture_toml(tmp_path, capture={"duration_tolerance_s": 2.5})
    assert loaded(tmp_path)["late"].features.n_frames == motion.n_frames


def test_offset_in_toml_undoes_a_late_motion_start(tmp_path, folder, motion, speech):
    # the audio recorder started 0.5 s before the mocap: audio = 0.5 s of noise + the speech
    rng = np.random.default_rng(0)
    pre = 0.05 * rng.standard_normal(SR // 2)
    save_take(tmp_path, "a", motion, np.concatenate([pre, speech]), SR)
    write_capture_toml(tmp_path, {"a": {"offset_s": 0.5, "notes": "recorder early"}})
    t = loaded(tmp_path)["a"]
    ref = loaded(folder)["a"]
    assert t.offset_s == 0.5 and t.notes == "recorder early"
    np.testing.assert_allclose(t.audio.samples, ref.audio.samples, atol=1e-12)
    np.testing.assert_allclose(t.features.values, ref.features.values, atol=1e-9)


def test_drift_in_toml(tmp_path, motion, speech):
    save_take(tmp_path, "a", motion, speech, SR)
    write_capture_toml(tmp_path, {"a": {"drift_ppm": 400.0}})
    t = loaded(tmp_path)["a"]
    assert t.drift_ppm == pytest.approx(400.0)
    assert t.features.n_frames == motion.n_frames
    wav, _ = sf.read(tmp_path / "a.wav", dtype="float64")
    n = t.audio.samples.size
    # output sample k is the input at time drift * k / sr (checked away from the edges)
    k = np.arange(1000, n - 4000, 997)
    pos = 1.0004 * k
    approx = np.interp(pos, np.arange(wav.size), wav)
    assert np.corrcoef(t.audio.samples[k], approx)[0, 1] > 0.95
    assert not np.allclose(t.audio.samples[k], wav[k], atol=1e-3)


def test_stereo_channel_from_toml(tmp_path, motion, speech):
    other = fake_speech(6.0, SR, seed=9)
    save_audio(tmp_path / "st.wav", np.stack([other, speech], axis=1), SR)
    from kinesics.motion.bvh import write_bvh

    write_bvh(motion, tmp_path / "st.bvh")
    save_take(tmp_path, "mono", motion, speech, SR)
    write_capture_toml(tmp_path, {"st": {"channel": 1}})
    cap = loaded(tmp_path)
    assert cap["st"].channel == 1
    np.testing.assert_array_equal(cap["st"].features.values, cap["mono"].features.values)


def test_prosody_table_is_used(tmp_path, motion, speech):
    save_take(tmp_path, "a", motion, speech, SR)
    base = loaded(tmp_path)["a"].features.values
    write_capture_toml(tmp_path, prosody={"window_s": 0.5})
    v = loaded(tmp_path)["a"].features.values
    assert v.shape == base.shape and not np.allclose(v, base)
    explicit = load_capture(tmp_path).with_features(ProsodyConfig())["a"].features.values
    np.testing.assert_array_equal(explicit, base)  # an explicit config wins
    (tmp_path / "capture.toml").write_text("[prosody]\nwindow = 0.5\n")
    with pytest.raises(CaptureError, match="unknown key 'window' in \\[prosody\\]"):
        loaded(tmp_path)


# ---------------------------------------------------------------------------- folder errors


def test_empty_and_missing_folder(tmp_path):
    with pytest.raises(CaptureError, match="holds no takes"):
        loaded(tmp_path)
    with pytest.raises(CaptureError, match="does not exist"):
        loaded(tmp_path / "nope")
    (tmp_path / "readme.txt").write_text("x")
    with pytest.raises(CaptureError, match="holds no takes"):
        loaded(tmp_path)


def test_unpaired_files_are_named(tmp_path, motion, speech):
    from kinesics.motion.bvh import write_bvh

    write_bvh(motion, tmp_path / "lonely.bvh")
    with pytest.raises(CaptureError, match=r"lonely\.bvh: motion of take 'lonely' has no audio.*"
                                           r"lonely\.wav"):
        loaded(tmp_path)
    (tmp_path / "lonely.bvh").unlink()
    save_audio(tmp_path / "voice.wav", speech, SR)
    with pytest.raises(CaptureError, match=r"voice\.wav: audio of take 'voice' has no motion.*"
                                           r"voice\.bvh"):
        loaded(tmp_path)


def test_skeleton_mismatch_names_the_takes(tmp_path, motion, speech):
    save_take(tmp_path, "a", motion, speech, SR)
    other = skeleton(NAMES[:-1] + ("RWrist",))
    save_take(tmp_path, "z", Motion(other, motion.translations, motion.rotations, motion.fps),
              speech, SR)
    with pytest.raises(SkeletonMismatchError, match=r"take 'z'.*take 'a'.*'RElbow' vs 'RWrist'"):
        loaded(tmp_path)
    assert loaded(tmp_path, takes=["z"]).names == ("z",)


# ---------------------------------------------------------------------------- capture.toml


def _toml(tmp_path, text: str):
    (tmp_path / "capture.toml").write_text(text)
    return tmp_path / "capture.toml"


def test_toml_syntax_error_has_file_and_line(folder):
    _toml(folder, "[capture]\nnotes = \"ok\"\n\n[takes.a]\noffset_s = \n")
    with pytest.raises(CaptureError, match=r"capture\.toml:5: not valid TOML"):
        loaded(folder)


@pytest.mark.parametrize(("text", "pattern"), [
    ("[takes.a]\nofset_s = 1.0\n", r"capture\.toml:2: unknown key 'ofset_s' in \[takes\.a\]"),
    ("[takes.a]\noffset_s = \"1\"\n", r"capture\.toml:2: \[takes\.a\] offset_s must be a finite"),
    ("[takes.a]\ndrift = 1.0\ndrift_ppm = 3.0\n", r"both drift and drift_ppm"),
    ("[takes.a]\ndrift = -1.0\n", r"capture\.toml:2: \[takes\.a\] drift must be from 0\.9 to "
                                  r"1\.1, got -1\.0"),
    ("[takes.a]\ndrift_ppm = 1e9\n", r"capture\.toml:2: \[takes\.a\] drift_ppm must be from"),
    ("[takes.a]\nchannel = 1.5\n", r"channel must be an integer"),
    ("[takes.a]\nchannel = -1\n", r"capture\.toml:2: \[takes\.a\] channel must be from 0 to "
                                   r"1023, got -1"),
    ("[capture]\ncolour = 1\n", r"capture\.toml:2: unknown key 'colour' in \[capture\]"),
    ("[capture]\nduration_tolerance_s = -1\n", r"capture\.toml:2: \[capture\] "
                                              r"duration_tolerance_s must be from 0 to 3600"),
    ("[prosody]\nsemitones = \"false\"\n", r"capture\.toml:2: \[prosody\] semitones must be "
                                          r"true or false, got 'false'"),
    ("[prosody]\nwindow_s = 1.0\nlong_window_s = 1e9\n",
     r"capture\.toml:3: bad \[prosody\] settings: ProsodyConfig\.long_window_s must be from "
     r"0\.01 to 600"),
    ("[prosody]\nwindows_s = [2.0, \"4\"]\n", r"capture\.toml:2: \[prosody\] windows_s must be "
                                            r"a list of finite numbers"),
    ("[prosody]\npitch_floor = 50\n", r"capture\.toml:2: unknown key 'pitch_floor' in "
                                    r"\[prosody\]"),
    ("[other]\nx = 1\n", r"capture\.toml:1: unknown table or key 'other'"),
    ("takes = 3\n", r"capture\.toml:1: 'takes' must be a table"),
    ("x = 3\n", r"capture\.toml:1: unknown table or key 'x'"),
    ("[takes.ghost]\noffset_s = 0.1\n", r"capture\.toml:1: \[takes\.ghost\] describes a take "
                                        r"that is not in the folder"),
])
def test_bad_toml_values(folder, text, pattern):
    _toml(folder, text)
    with pytest.raises(CaptureError, match=pattern):
        loaded(folder)


def test_write_capture_toml_round_trip(tmp_path):
    takes = {"plain": {"offset_s": 0.25, "drift": 1.0001, "channel": 0, "notes": 'say "hi"\n'},
             "with space.dot": {"drift_ppm": -50.0, "notes": None}}
    path = write_capture_toml(tmp_path, takes, capture={"notes": "actor A", "channel": 1},
                              prosody={"window_s": 0.8, "semitones": True},
                              meta={"actor": "A", "rate": [1, 2.5]})
    got = read_capture_toml(path)
    assert got["takes"]["plain"]["offset_s"] == 0.25
    assert got["takes"]["plain"]["drift_ppm"] == pytest.approx(100.0)
    assert got["takes"]["plain"]["notes"] == 'say "hi"\n'
    assert got["takes"]["with space.dot"]["drift_ppm"] == -50.0
    assert got["takes"]["with space.dot"]["channel"] == 1  # the capture-level channel
    assert got["capture"]["notes"] == "actor A"
    assert got["prosody"] == {"window_s": 0.8, "semitones": True}
    assert got["meta"] == {"actor": "A", "rate": [1, 2.5]}
    with pytest.raises(CaptureError, match="nested tables are not supported"):
        write_capture_toml(tmp_path, {"a": {"notes": {"x": 1}}})
    with pytest.raises(CaptureError, match="does not exist"):
        write_capture_toml(tmp_path / "missing", {})


def test_save_take_refuses_bad_input(tmp_path, motion, speech):
    with pytest.raises(CaptureError, match="invalid take name"):
        save_take(tmp_path, "../x", motion, speech, SR)
    with pytest.raises(CaptureError, match="invalid take name"):
        save_take(tmp_path, ".hidden", motion, speech, SR)
    with pytest.raises(CaptureError, match=r"reach 2\.000"):
        save_take(tmp_path, "loud", motion, 2 * speech / np.max(np.abs(speech)), SR)
    with pytest.raises(CaptureError, match="whole number"):
        save_take(tmp_path, "odd", motion, speech, 16000.5)
    with pytest.raises(CaptureError, match="does not exist"):
        save_take(tmp_path / "nope", "a", motion, speech, SR)
    assert os.listdir(tmp_path) == []  # nothing half-written
    save_take(tmp_path, "f", motion, 1.5 * speech, SR, subtype="FLOAT")
    x, _ = sf.read(tmp_path / "f.wav", dtype="float64")
    np.testing.assert_allclose(x, 1.5 * speech, atol=1e-6)
    assert issubclass(CaptureError, KinesicsError)


def test_loading_reads_takes_and_features_are_a_stage_of_their_own(folder, monkeypatch):
    """load_capture computes no Praat features; with_features computes them once per config
    (cached, also for subsets) and records the config used."""
    import kinesics.capture.take as take_mod

    calls = []
    real = take_mod.extract_features

    def counting(audio, fps, config=None):
        calls.append(config)
        return real(audio, fps, config)

    monkeypatch.setattr(take_mod, "extract_features", counting)
    cap = load_capture(folder)
    assert calls == [] and not cap.has_features
    assert all(t.features is None and t.audio.n_samples > 0 for t in cap)
    a = cap.with_features()
    assert len(calls) == 2 and a.has_features and a.prosody == cap.prosody
    assert cap.with_features() is not a and len(calls) == 2  # cached per take and config
    assert a.with_features() is a
    sub = cap.subset(["b"]).with_features()
    assert len(calls) == 2 and sub.names == ("b",)
    np.testing.assert_array_equal(sub["b"].features.values, a["b"].features.values)
    half = cap.with_features(ProsodyConfig(window_s=0.5))
    assert len(calls) == 4 and half.prosody.window_s == 0.5
    with pytest.raises(CaptureError, match="no take 'zz'"):
        cap.subset(["zz"])
    with pytest.raises(KinesicsError, match="ProsodyConfig"):
        cap.with_features({"window_s": 0.5})


def test_a_capture_toml_that_is_not_a_file_is_refused(folder):
    (folder / "capture.toml").mkdir()
    with pytest.raises(CaptureError, match=r"capture\.toml: is a folder, not a file; expected a "
                                           r"capture\.toml settings file"):
        load_capture(folder)


def test_a_take_without_frames_is_named_as_such(folder, motion):
    write_bvh(motion[:0], folder / "a.bvh")
    with pytest.raises(CaptureError, match=r"a\.bvh: take 'a' has no motion frames \(its Frames: "
                                           r"is 0\)"):
        load_capture(folder)


def test_prosody_settings_keep_their_types(folder):
    (folder / "capture.toml").write_text("[prosody]\nsemitones = true\nlong_window_s = 3\n")
    cap = load_capture(folder)
    assert cap.prosody.semitones is True and cap.prosody.long_window_s == 3.0
