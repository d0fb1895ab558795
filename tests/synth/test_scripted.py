"""Captures with a known answer: files, round trips, learnability, scenarios, real speech."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kinesics.audio import Audio, read_audio
from kinesics.capture import load_capture
from kinesics.errors import CaptureError, KinesicsError
from kinesics.motion.bvh import read_bvh
from kinesics.synth.figure import realise
from kinesics.synth.rules import NodRule, PostureRule, ResponseRule, voice_frames
from kinesics.synth.scripted import (
    SCENARIOS,
    answer_path,
    build_capture,
    builtin_scenario,
    load_answer,
)
from kinesics.synth.speech import synthesize_script
from tests.conftest import speech_files

RULE = ResponseRule("test", posture=PostureRule(feature="pitch_var", log=True, smooth_s=1.0),
                    nods=NodRule(), fidget=None)


@pytest.fixture(scope="module")
def two_takes():
    return [("a", synthesize_script([("varied", 7.0), ("monotonous", 7.0)], seed=1)),
            ("b", synthesize_script([("monotonous", 7.0), ("varied", 7.0)], seed=2))]


@pytest.fixture(scope="module")
def built(tmp_path_factory, two_takes):
    out = tmp_path_factory.mktemp("cap") / "capture"
    build_capture(out, two_takes, rule=RULE, fps=30.0, seed=3)
    return out


def test_build_capture_writes_every_file(built):
    names = sorted(p.name for p in built.iterdir())
    assert names == ["a.answer.json", "a.bvh", "a.wav", "b.answer.json", "b.bvh", "b.wav",
                     "capture.toml"]
    assert not any(p.name.startswith(".") for p in built.parent.iterdir())  # no temp left


def test_answer_roundtrip_and_lengths(built):
    cap = load_capture(built).with_features()
    assert cap.names == ("a", "b")
    for take in cap.takes:
        sched, meta = load_answer(built, take.name)
        assert sched.n_frames == take.motion.n_frames == take.features.n_frames == 420
        assert sched.fps == take.motion.fps == 30.0
        assert meta["take"] == take.name and meta["rule"]["name"] == "test"
        assert [s["style"] for s in meta["speech"]["segments"]] in (
            ["varied", "monotonous"], ["monotonous", "varied"])
        # rule parameters are resolved and identical for both takes
        assert meta["rule"]["posture"]["low"] is not None
    a_rule = load_answer(built / "a.answer.json")[1]["rule"]
    assert a_rule == load_answer(built, "b")[1]["rule"]
    assert ResponseRule.from_dict(a_rule).resolved


def test_answer_is_what_the_rule_gives_on_the_loaded_capture(built):
    """Learnable: the answer is recomputed exactly from the features load_capture gives."""
    cap = load_capture(built).with_features()
    for take in cap.takes:
        sched, meta = load_answer(built, take.name)
        rule = ResponseRule.from_dict(meta["rule"])
        feats, pitch, inten = voice_frames(read_audio(take.audio_path), take.fps)
        np.testing.assert_allclose(feats.values, take.features.values)
        again = rule.schedule(take.features, pitch, inten)
        np.testing.assert_array_equal(again.posture, sched.posture)
        np.testing.assert_array_equal(again.fidget, sched.fidget)
        np.testing.assert_allclose(again.nods, sched.nods)


def test_motion_is_the_realised_answer(built):
    sched, meta = load_answer(built, "a")
    m = read_bvh(built / "a.bvh")
    want = realise(sched, None, seed=meta["realise_seed"])
    assert m.n_frames == want.n_frames
    np.testing.assert_allclose(m.root_pos, want.root_pos, atol=1e-5)
    assert np.max(np.abs(np.abs(np.sum(m.rotations * want.rotations, -1)) - 1)) < 1e-6


def test_posture_follows_style_in_synthetic_capture(built):
    for name in ("a", "b"):
        sched, meta = load_answer(built, name)
        t = sched.times_s()
        for seg in meta["speech"]["segments"]:
            settled = (t >= seg["start_s"] + 3.5) & (t < seg["end_s"])
            want = 1 if seg["style"] == "varied" else -1
            assert np.mean(sched.posture[settled] == want) > 0.8


def test_deterministic_per_seed(tmp_path, two_takes):
    a = build_capture(tmp_path / "x", two_takes[:1], rule=RULE, seed=5)
    b = build_capture(tmp_path / "y", two_takes[:1], rule=RULE, seed=5)
    c = build_capture(tmp_path / "z", two_takes[:1], rule=RULE, seed=6)
    for f in ("a.bvh", "a.wav", "a.answer.json"):
        assert (a / f).read_bytes() == (b / f).read_bytes()
    assert (a / "a.bvh").read_bytes() != (c / "a.bvh").read_bytes()


def test_overwrite_rules(tmp_path, two_takes):
    out = tmp_path / "cap"
    build_capture(out, two_takes[:1], rule=RULE)
    with pytest.raises(CaptureError, match="not empty"):
        build_capture(out, two_takes[1:], rule=RULE)
    build_capture(out, two_takes[1:], rule=RULE, overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == ["b.answer.json", "b.bvh", "b.wav",
                                                      "capture.toml"]
    assert [p.name for p in tmp_path.iterdir()] == ["cap"]
    with pytest.raises(KinesicsError, match="distinct"):
        build_capture(tmp_path / "d", [("a", two_takes[0][1]), ("a", two_takes[1][1])])
    with pytest.raises(CaptureError, match="invalid take name"):
        build_capture(tmp_path / "e", [("../a", two_takes[0][1])])
    with pytest.raises(KinesicsError, match="unknown scenario"):
        build_capture(tmp_path / "f", two_takes[:1], rule="boredom")
    assert not (tmp_path / "d").exists() and not (tmp_path / "e").exists()


def test_load_answer_refuses_bad_files(tmp_path, built):
    with pytest.raises(CaptureError, match="no known-answer"):
        load_answer(tmp_path, "nope")
    with pytest.raises(CaptureError, match="name the take"):
        load_answer(built)
    bad = tmp_path / "x.answer.json"
    bad.write_text("{not json")
    with pytest.raises(CaptureError, match="damaged"):
        load_answer(bad)
    d = json.loads(answer_path(built, "a").read_text())
    d["version"] = 99
    bad.write_text(json.dumps(d))
    with pytest.raises(CaptureError, match="version"):
        load_answer(bad)
    d["version"] = 1
    d["posture"] = d["posture"][:-1]
    bad.write_text(json.dumps(d))
    with pytest.raises(CaptureError, match="n_frames"):
        load_answer(bad)


def test_builtin_scenarios_load_and_follow_their_styles(tmp_path):
    for name, sc in SCENARIOS.items():
        out = builtin_scenario(name, tmp_path / name, seed=1, n_takes=2, seconds=16.0,
                               segment_s=(7.0, 9.0))
        cap = load_capture(out).with_features()
        assert cap.names == (f"{name}_00", f"{name}_01")
        assert cap.meta["meta"]["scenario"] == name
        match, n = 0.0, 0
        for take in cap.takes:
            sched, meta = load_answer(out, take.name)
            assert sched.n_frames == take.motion.n_frames
            t = sched.times_s()
            styles = [s["style"] for s in meta["speech"]["segments"]]
            assert set(styles) == set(sc.styles)
            for seg in meta["speech"]["segments"]:
                settled = (t >= seg["start_s"] + 3.5) & (t < seg["end_s"])
                match += np.sum(sched.posture[settled] == sc.expected[seg["style"]])
                n += settled.sum()
            if name == "interest":
                assert len(sched.nods) >= 1
        assert match / n > 0.8, name
    with pytest.raises(KinesicsError, match="unknown scenario"):
        builtin_scenario("boredom", tmp_path / "x")


def test_real_speech_builds_a_capture(tmp_path, speech_dir):
    beat = speech_files("beat")
    emo = speech_files("emodb")
    rav = speech_files("ravdess")
    if not (beat and emo and rav):
        pytest.skip("beat, emodb and ravdess speech folders are needed")
    a = read_audio(beat[0])
    excerpt = Audio(a.samples[: int(20 * a.sample_rate)], a.sample_rate, str(beat[0]))
    speech = [("beat", excerpt), ("emo", emo[0]), ("rav", read_audio(rav[0]))]
    out = build_capture(tmp_path / "real", speech, rule="interest", fps=25.0, seed=0)
    cap = load_capture(out).with_features()
    assert cap.names == ("beat", "emo", "rav")
    for take in cap.takes:
        sched, meta = load_answer(out, take.name)
        assert sched.n_frames == take.motion.n_frames == take.features.n_frames
        assert sched.fps == 25.0
    sched, meta = load_answer(out, "beat")
    assert {-1, 1} <= set(np.unique(sched.posture).tolist())
    assert meta["speech"]["source"] == str(beat[0])
    assert abs(read_audio(out / "rav.wav").sample_rate - 48000) < 1e-9  # kept at its own rate


def test_layered_on_real_idle_motion(tmp_path, reactidle, two_takes):
    base = read_bvh(reactidle[0])
    out = build_capture(tmp_path / "layered", two_takes, rule=RULE, base_motion=[base],
                        fps=24.0, seed=0)
    cap = load_capture(out).with_features()
    for take in cap.takes:
        sched, meta = load_answer(out, take.name)
        assert take.motion.skeleton.names == base.skeleton.names
        assert take.motion.n_frames == sched.n_frames
        assert meta["base_motion"]["index"] == 0
    starts = {load_answer(out, n)[1]["base_motion"]["start_frame"] for n in ("a", "b")}
    assert len(starts) == 2  # each take cut from its own place in the base
