"""ListenerModel: fit, file round trip, damaged files, generate (lengths, streaming = batch),
refinement history, the train/generate/info/refine commands, and a known-answer check."""

from __future__ import annotations

import json
import re
import zipfile
from dataclasses import replace

import numpy as np
import pytest
import soundfile as sf

from kinesics.audio import Audio, feature_names, n_frames_for
from kinesics.cli import main
from kinesics.errors import KinesicsError, ModelFileError, NotFittedError
from kinesics.fileio import load_archive, save_archive
from kinesics.model import (
    MODEL_VERSION,
    Feedback,
    ListenerModel,
    TrainSettings,
    generate,
    generate_file,
)
from kinesics.motion.bvh import read_bvh
from kinesics.synth.speech import synthesize_script


@pytest.fixture(scope="module")
def speech():
    return synthesize_script([("varied", 6.0), ("monotonous", 6.0)], seed=11)


def test_summary_and_not_fitted(interest_model):
    model, _ = interest_model
    s = model.summary()
    assert s["frames"] == model.graph_.take_offsets[-1]
    assert s["nodes"] == len(model.graph_.node_frame)
    assert s["continuation_edges"] + s["transition_edges"] == s["edges"]
    assert s["feature_combinations"] == model.quantizer_.n_combinations_
    assert len(s["takes"]) == 3 and s["sweeps"] >= 1
    json.dumps(s)  # JSON-serialisable
    with pytest.raises(NotFittedError, match="not fitted: call fit"):
        ListenerModel().summary()
    with pytest.raises(KinesicsError, match="unknown training setting"):
        ListenerModel(no_such_thing=1)


def test_save_load_round_trip_gives_identical_output(interest_model, speech):
    model, path = interest_model
    loaded = ListenerModel.load(path)
    np.testing.assert_array_equal(loaded.value_.V_, model.value_.V_)
    np.testing.assert_array_equal(loaded.value_.V0_, model.value_.V0_)
    audio = speech.to_audio()
    for policy in ("value", "greedy", "random"):
        a = generate(model, audio, policy, seed=3)
        b = generate(loaded, audio, policy, seed=3)
        np.testing.assert_array_equal(a.motion.rotations, b.motion.rotations)
        np.testing.assert_array_equal(a.edges, b.edges)
    assert loaded.take_names_ == model.take_names_
    assert loaded.settings == model.settings
    assert loaded.prosody_ == model.prosody_


def test_damaged_and_foreign_files_are_refused(interest_model, tmp_path):
    _, path = interest_model
    data = path.read_bytes()
    cut = tmp_path / "cut.kin"
    cut.write_bytes(data[: len(data) // 2])
    junk = tmp_path / "junk.kin"
    junk.write_bytes(np.random.default_rng(0).bytes(5000))
    empty = tmp_path / "empty.kin"
    empty.write_bytes(b"")
    text = tmp_path / "motion.bvh"
    text.write_text("HIERARCHY\nROOT a\n")
    for bad in (cut, junk, empty, text, tmp_path / "missing.kin"):
        with pytest.raises(ModelFileError, match=re.escape(str(bad))) as err:
            ListenerModel.load(bad)
        assert "pickle" not in str(err.value)
    # a graph file is not a model file
    other = tmp_path / "graph.kin"
    meta, arrays, _ = load_archive(path, "model", (MODEL_VERSION,))
    save_archive(other, "graph", 1, {}, {"x": np.zeros(3)})
    with pytest.raises(ModelFileError, match="graph"):
        ListenerModel.load(other)
    # a format-1 file (one nod trigger, trig.*, no clip kinds) still loads, as nods
    if any(k.startswith("trig.nod.") for k in arrays) and \
            not any(k.startswith("trig.") and not k.startswith("trig.nod.") for k in arrays):
        old = {("trig." + k[len("trig.nod."):] if k.startswith("trig.nod.") else k): v
               for k, v in arrays.items() if k != "gest.kinds"
               and not k.startswith("refine.") and k != "value.forbid"}
        old.update({"feedback.edge": np.zeros(0, np.int64),  # format 1's edge labels
                    "feedback.combination": np.zeros(0, np.int64),
                    "feedback.label": np.zeros(0, np.int8),
                    "feedback.active": np.zeros(0, bool)})
        v1 = tmp_path / "v1.kin"
        save_archive(v1, "model", 1, meta, old)
        back = ListenerModel.load(v1)
        assert back.trigger_.kinds == ("nod",)
        assert set(back.gestures_.counts()) <= {"nod"}
    # unknown version
    future = tmp_path / "future.kin"
    save_archive(future, "model", 99, meta, arrays)
    with pytest.raises(ModelFileError, match="version 99"):
        ListenerModel.load(future)
    # missing array
    gone = tmp_path / "gone.kin"
    save_archive(gone, "model", MODEL_VERSION, meta,
                 {k: v for k, v in arrays.items() if k != "value.V"})
    with pytest.raises(ModelFileError, match="value.V"):
        ListenerModel.load(gone)
    # inconsistent value table
    wrong = tmp_path / "wrong.kin"
    arrays2 = dict(arrays)
    arrays2["value.V"] = arrays["value.V"][:-1]
    save_archive(wrong, "model", MODEL_VERSION, meta, arrays2)
    with pytest.raises(ModelFileError, match="damaged"):
        ListenerModel.load(wrong)
    # a zip with a corrupted member
    flipped = tmp_path / "flipped.kin"
    raw = bytearray(data)
    raw[len(raw) // 3: len(raw) // 3 + 64] = bytes(64)
    flipped.write_bytes(bytes(raw))
    with pytest.raises(ModelFileError, match=re.escape(str(flipped)) + ": .*damaged"):
        ListenerModel.load(flipped)
    assert zipfile.is_zipfile(path)  # the model file itself is untouched


@pytest.mark.parametrize("sr,seconds,channels", [(8000, 3.3337, 1), (22050, 2.71, 2),
                                                  (44100, 4.0001, 1), (16000, 5.55, 2)])
def test_generate_length_equals_audio_length(interest_model, tmp_path, sr, seconds, channels):
    model, _ = interest_model
    n = int(round(sr * seconds))
    t = np.arange(n) / sr
    x = 0.3 * np.sin(2 * np.pi * 150 * t) * (0.5 + 0.5 * np.sin(2 * np.pi * 0.7 * t))
    data = np.stack([x] * channels, axis=1) if channels > 1 else x
    wav = tmp_path / "in.wav"
    sf.write(wav, data, sr, subtype="PCM_16")
    out = tmp_path / "out.bvh"
    csv_out = tmp_path / "f.csv"
    info = generate_file(model, wav, out, seed=1, features_out=csv_out)
    expected = n_frames_for(n, sr, model.fps_)
    assert info["frames"] == expected
    assert read_bvh(out).n_frames == expected
    rows = csv_out.read_text().strip().splitlines()
    assert len(rows) == expected + 1
    g = generate(model, Audio.from_array(data, sr), seed=1)
    assert g.motion.n_frames == expected


def test_streamed_file_equals_in_memory_generate(interest_model, speech, tmp_path):
    model, _ = interest_model
    wav = tmp_path / "speech.wav"
    speech.write_wav(wav)
    audio = Audio.from_array(sf.read(wav)[0], speech.sample_rate)
    whole = generate(model, audio, "value", seed=5)
    out = tmp_path / "streamed.bvh"
    generate_file(model, wav, out, policy="value", seed=5, block_s=0.37,
                  features_out=tmp_path / "f.csv")
    streamed = read_bvh(out)
    assert streamed.n_frames == whole.motion.n_frames
    pos_a = streamed.global_positions()
    pos_b = whole.motion.global_positions()
    np.testing.assert_allclose(pos_a, pos_b, atol=1e-4 * model.graph_.skeleton.size())
    rows = (tmp_path / "f.csv").read_text().strip().splitlines()[1:]
    edges = np.array([int(r.split(",")[-3]) for r in rows])
    np.testing.assert_array_equal(edges, whole.edges)


def test_generate_file_errors_leave_no_output(interest_model, tmp_path):
    model, _ = interest_model
    short = tmp_path / "short.wav"
    sf.write(short, np.zeros(800), 16000)
    out = tmp_path / "o.bvh"
    with pytest.raises(KinesicsError, match="shorter than"):
        generate_file(model, short, out)
    bad = tmp_path / "bad.wav"
    bad.write_bytes(b"RIFF nonsense")
    with pytest.raises(KinesicsError, match="cannot read"):
        generate_file(model, bad, out)
    stereo = tmp_path / "st.wav"
    sf.write(stereo, np.zeros((32000, 2)), 16000)
    with pytest.raises(KinesicsError, match="channel 5"):
        generate_file(model, stereo, out, channel=5)
    nan = tmp_path / "nan.wav"
    sf.write(nan, np.full(48000, np.nan, dtype=np.float32), 16000, subtype="FLOAT")
    with pytest.raises(KinesicsError, match="nan.wav: .*non-finite"):
        generate_file(model, nan, out)
    assert not out.exists()
    assert list(tmp_path.glob(".*tmp")) == []


def test_refine_history_undo_and_file(interest_model, tmp_path):
    model, path = interest_model
    m = ListenerModel.load(path)
    m.settings = replace(m.settings, refine_rule="paper")  # one entry per label, as printed
    V_before = m.value_.V_.copy()
    V0_before = m.value_.V0_.copy()
    items = [Feedback(0, 0, "good"), Feedback(1, 1, "very_bad"), (2, 0, "bad")]
    sweeps = m.refine(items)
    assert sweeps >= 1
    assert m.value_.V0_[0, 0] == 1.0 and m.value_.V0_[1, 1] == -1.0
    assert m.value_.V0_[2, 0] == 0.0
    assert not np.allclose(m.value_.V_, V_before)
    saved = tmp_path / "refined.kin"
    m.save(saved)
    back = ListenerModel.load(saved)
    assert back.refine_rule == "paper"
    assert back.feedback_ == m.feedback_ and back.active_ == [True, True, True]
    np.testing.assert_allclose(back.value_.V_, m.value_.V_)
    back.undo(2)
    assert back.active_ == [True, False, False]
    assert back.value_.V0_[1, 1] == V0_before[1, 1]
    back.undo(1)
    np.testing.assert_allclose(back.value_.V0_, V0_before)
    # V* is solved to the solver's tolerance (1e-6 a sweep) from another starting point
    np.testing.assert_allclose(back.value_.V_, V_before, atol=1e-4)
    assert len(back.feedback_) == 3  # history is append-only
    with pytest.raises(KinesicsError, match="undo"):
        back.undo(1)
    with pytest.raises(KinesicsError, match="label"):
        m.refine([(0, 0, "great")])
    with pytest.raises(KinesicsError, match="edge"):
        m.refine([(10**7, 0, "good")])


def test_loose_refine_is_solved_fully_before_save(interest_model, tmp_path):
    _, path = interest_model
    full, loose = ListenerModel.load(path), ListenerModel.load(path)
    items = [(e, 0, "very_bad") for e in range(0, full.value_.V_.shape[0], 3)]
    n_full = full.refine(items)
    n_loose = loose.refine(items, tol=1e-2)
    assert n_loose < n_full  # fewer sweeps: that is what the live server wants
    gap = np.max(np.abs(loose.value_.V_ - full.value_.V_))
    assert 1e-6 < gap < 1.0
    loose.save(tmp_path / "loose.kin")  # polishes first
    back = ListenerModel.load(tmp_path / "loose.kin")
    np.testing.assert_allclose(back.value_.V_, full.value_.V_, atol=1e-4)
    # the saved values are solved again from V0: they depend on the labels only
    full.polish()
    np.testing.assert_array_equal(back.value_.V_, full.value_.V_)


def test_cli_train_info_generate_refine(interest_capture, tmp_path, capsys):
    model = tmp_path / "m.kin"
    assert main(["train", str(interest_capture), "--out", str(model), "--codes", "30",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["frames"] > 0 and summary["features"]
    assert main(["info", str(model)]) == 0
    text = capsys.readouterr().out
    assert "transition edges" in text
    # why each selected feature was chosen, one line each, with its rank among the columns
    why = [ln for ln in text.splitlines() if ln.strip().startswith("why")]
    assert len(why) == len(summary["features"])
    for ln, f in zip(why, summary["features"], strict=True):
        assert f"{f['name']}:" in ln and "rank" in ln
    # the gesture layer: one line per kind found
    kinds = summary["gestures"]["kinds"]
    for k, v in kinds.items():
        assert f"  {k:<10} {v['found']} found" in text
        if v["trigger_fires"] and v["trigger_held_out_f1"] is not None:  # how it was chosen
            assert (f"trigger depth {v['trigger_depth']}: F1 {v['trigger_held_out_f1']:.2f} "
                    "on takes left out") in text
            assert v["trigger_once_per_cue"] is True  # a new model fires where a cue begins
    assert any(v["trigger_held_out_f1"] is not None for v in kinds.values())
    assert "once per cue" in text
    wav = next(interest_capture.glob("*.wav"))
    out = tmp_path / "gen.bvh"
    feats = tmp_path / "f.csv"
    assert main(["generate", str(model), str(wav), "--out", str(out), "--policy", "greedy",
                 "--features-out", str(feats), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert read_bvh(out).n_frames == info["frames"]
    header = feats.read_text().splitlines()[0].split(",")
    assert {"edge", "combination", "time_s"} <= set(header)
    row = feats.read_text().splitlines()[10].split(",")
    fb = tmp_path / "fb.csv"
    fb.write_text(f"edge,combination,label\n{row[header.index('edge')]},"
                  f"{row[header.index('combination')]},very_bad\n")
    new = tmp_path / "m2.kin"
    assert main(["refine", str(model), str(fb), "--out", str(new), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["applied"] == 1 and res["feedback_active"] == 1
    assert main(["refine", str(new), "--undo", "r1", "--out", str(tmp_path / "m3.kin")]) == 0
    capsys.readouterr()
    assert ListenerModel.load(tmp_path / "m3.kin").active_ == [False]
    bad = tmp_path / "bad.csv"
    bad.write_text("edge,combination,label\n1,x,good\n")
    assert main(["refine", str(model), str(bad), "--out", str(tmp_path / "m4.kin")]) == 2
    err = capsys.readouterr().err
    assert "bad.csv:2" in err and err.count("\n") == 1
    assert main(["generate", str(tmp_path / "nope.kin"), str(wav), "--out",
                 str(tmp_path / "x.bvh")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_paper_settings():
    s = TrainSettings.paper()
    assert (s.choice_power, s.transition, s.expectation, s.chance_corrected, s.gamma) == \
        (1.0, "one_step", "paper", False, 0.2)
    assert TrainSettings.paper(gamma=0.5).gamma == 0.5


def test_known_answer_value_beats_random(interest_model, interest_capture):
    """A scripted listener whose posture follows the speaker's pitch variance, driven by new
    speech: the value policy spends clearly more time in the right posture than random."""
    from kinesics.capture import load_capture
    from kinesics.evaluation import measure as Q
    from kinesics.synth.scripted import load_answer, scenario_rule, scenario_script

    model, _ = interest_model
    cap = load_capture(interest_capture).with_features()
    sig = np.concatenate([Q.posture_signal(t.motion) for t in cap.takes])
    post = np.concatenate([load_answer(cap.path, t.name)[0].posture for t in cap.takes])
    th = Q.fit_posture_thresholds(sig, post, fps=model.fps_)
    rule = scenario_rule("interest").resolve([t.features for t in cap.takes])
    shares = {"value": [], "random": []}
    for k in range(2):
        script = scenario_script("interest", 40.0, np.random.default_rng(50 + k), start=k)
        audio = synthesize_script(script, seed=50 + k).to_audio()
        truth = rule.apply(audio, model.fps_, model.prosody_)[0]
        for policy in shares:
            g = generate(model, audio, policy, seed=k)
            state = Q.classify_posture(Q.posture_signal(g.motion), th)
            shares[policy].append(Q.posture_agreement(state, truth.posture, model.fps_))
    value, rand = np.mean(shares["value"]), np.mean(shares["random"])
    assert value >= rand + 0.2, shares
    assert value >= 0.7, shares


def test_written_files_get_ordinary_permissions(tmp_path):
    import os
    import stat

    from kinesics.fileio import atomic_write

    target = tmp_path / "x.txt"
    with atomic_write(target) as fh:
        fh.write("hello")
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask
    assert target.read_text() == "hello"


def _played(model, wav_features, seed=0):
    from kinesics.evaluation.watcher import _shown
    from kinesics.runtime import ListenerSession

    rt = model.compile()
    b = ListenerSession(rt, "value", seed=seed).push_features(wav_features)
    fa, wa, fb, wb = _shown(rt, b.edge, b.decision)
    return b, fa, wa


def test_very_bad_everywhere_takes_the_motion_off_the_screen(interest_model, interest_capture):
    from kinesics.capture import load_capture
    from kinesics.learn.value import FORBIDDEN

    model, path = interest_model
    cap = load_capture(interest_capture).with_features(model.prosody_)
    x = cap.takes[1].features.values
    m = ListenerModel.load(path)
    b, fa, wa = _played(m, x)
    # the clip the character played most: label it never to be played again
    e = int(np.bincount(b.edge[b.decision]).argmax())
    r = m.as_refinement((e, int(b.combination[0]), "very_bad", "everywhere"))
    seen = np.zeros(len(m.train_index_), dtype=bool)
    seen[list(r.frames)] = True
    before = float(np.mean(seen[fa]))
    assert before > 0.01
    m.refine([r])
    rep = m.reports_[m.feedback_[-1].id]
    assert rep["forbidden_edges"] >= 1 and rep["edges"] >= rep["forbidden_edges"]
    vf = m.value_
    assert vf.forbid_[e].all()  # every context
    V, V0 = vf.tables()
    eff = vf._eff  # the forbidden pairs in force (not at a dead end)
    assert eff.any() and np.all(V[eff] == FORBIDDEN) and np.all(V0[eff] == FORBIDDEN)
    assert np.all(V[~eff] > FORBIDDEN)
    _, fa2, _ = _played(m, x)
    assert float(np.mean(seen[fa2])) < 0.2 * before
    # in context only: the other contexts keep the motion
    c = ListenerModel.load(path)
    c.refine([replace(r, scope="context", id="")])
    others = np.arange(V.shape[1]) != r.combination
    assert c.value_.forbid_[e, r.combination] and not c.value_.forbid_[:, others].any()
    # good on the same motion lifts the ban (later labels win), undo by id too
    m.refine([replace(r, label="good", id="")])
    assert m.value_.forbid_ is None  # nothing is forbidden any more
    m.undo_id("r2")
    assert m.value_.forbid_[e].all()
    assert [x["id"] for x in m.refinements()] == ["r1"]
    assert [x["active"] for x in m.refinements(active_only=False)] == [True, False]
    with pytest.raises(KinesicsError, match="no active refinement 'r2'"):
        m.undo_id("r2")


def test_very_bad_forbids_an_edge_that_shows_enough_of_the_motion(interest_model, monkeypatch):
    """Very bad forbids an edge whose shown frames are at least half the labelled motion, or
    hold FORBID_SECONDS of it (the end of a long clip), and only lowers one with less."""
    import kinesics.model as km
    from kinesics.learn.value import FORBID_SECONDS, FORBID_SHARE
    from kinesics.model import Refinement

    monkeypatch.setattr(km, "ALIKE_FACTOR", 0.0)  # the frames given, no alike motion
    model, path = interest_model
    m = ListenerModel.load(path)
    m._pose_sig = np.zeros((len(m.train_index_), m.graph_.frames.rotations.shape[1]))
    t, fps = m.table_, m.fps_
    length = t.motion_stop - m._shown_start()
    need = int(np.ceil(FORBID_SECONDS * fps))
    cont = np.flatnonzero((t.kind == 0) & (length * FORBID_SHARE > need + 2))
    assert len(cont)
    e = int(cont[0])
    n_f = m.value_.V0_.shape[1]
    for n, forbidden in ((need + 1, True), (need - 2, False)):
        frames = tuple(range(int(t.motion_stop[e]) - n, int(t.motion_stop[e])))
        r = Refinement("very_bad", 0, "everywhere", frames, (1.0,) * n, -1)
        V0, forbid = m.value_.V0_.copy(), np.zeros((t.n_edges, n_f), dtype=bool)
        m._apply_one(V0, forbid, r)
        assert m._edge_shares(r)[e] < FORBID_SHARE
        assert bool(forbid[e].all()) is forbidden and V0[e, 0] < m.value_.V0_[e, 0]


def test_a_label_spreads_from_specific_motion_only(interest_model, monkeypatch):
    """A label reaches the frames alike to those seen, unless a seen frame is alike to more
    than MAX_ALIKE_SHARE of the capture (ordinary motion: it reaches only itself); frames that
    shake the same joints as a seen frame that shakes unusually are alike too."""
    import kinesics.model as km
    from kinesics.model import Refinement

    model, path = interest_model
    m = ListenerModel.load(path)
    m.prepare_refine()
    m._sig = np.zeros_like(m._unusual())  # nothing shakes
    m._pose_sig = np.zeros_like(m._sig)  # nor is turned far
    t = m.table_
    e = int(np.argmax(t.motion_stop - t.motion_start))
    frames = tuple(range(int(t.motion_start[e]), int(t.motion_stop[e])))
    r = Refinement("very_bad", 0, "everywhere", frames, (1.0,) * len(frames), -1)
    spread = np.flatnonzero(m._alike_weights(r) > 0)
    assert len(spread) > len(frames) and set(frames) <= set(spread.tolist())
    monkeypatch.setattr(km, "MAX_ALIKE_SHARE", (len(spread) - len(frames)) / 4 / len(
        m.train_index_))  # below what the seen frames are alike to
    narrower = np.flatnonzero(m._alike_weights(r) > 0)
    assert set(frames) <= set(narrower.tolist()) and len(narrower) < len(spread)
    monkeypatch.setattr(km, "MAX_ALIKE_SHARE", 0.0)  # every seen frame is ordinary
    assert np.flatnonzero(m._alike_weights(r) > 0).tolist() == list(frames)
    far = np.setdiff1d(np.arange(len(m.train_index_)), frames)[::7]
    m._sig[list(frames), 0] = 5.0  # the frames seen shake joint 0
    m._sig[far, 0] = 5.5  # and frames elsewhere about as much: those are alike
    assert set(np.flatnonzero(m._alike_weights(r) > 0)) == set(frames) | set(far.tolist())


def test_a_shaking_label_reaches_whole_runs_of_alike_shaking(interest_model, monkeypatch):
    """Shaking alike to a seen frame's reaches the whole run of frames around it that shakes
    those joints more than usual (the measure ramps over its window at a run's ends); a run
    that never shakes about as much is not reached, nor the frames just outside a run."""
    import kinesics.model as km
    from kinesics.model import Refinement

    monkeypatch.setattr(km, "ALIKE_FACTOR", 0.0)  # no frame-distance spreading
    model, path = interest_model
    m = ListenerModel.load(path)
    T, J = len(m.train_index_), m.graph_.frames.rotations.shape[1]
    m._sig = np.zeros((T, J))
    m._pose_sig = np.zeros((T, J))
    seen = np.arange(10, 20)
    m._sig[seen, 0] = 5.0
    ramp = np.arange(T // 2, T // 2 + 30)  # weak at its ends, as much as the seen in its middle
    m._sig[ramp, 0] = 1.0
    m._sig[ramp[10:20], 0] = 5.0
    weak = np.arange(T // 2 + 60, T // 2 + 90)  # shakes, but never about as much
    m._sig[weak, 0] = 1.0
    r = Refinement("very_bad", 0, "everywhere", tuple(int(x) for x in seen),
                   (1.0,) * len(seen), -1)
    w = m._alike_weights(r)
    assert np.all(w[ramp] == 1.0) and np.all(w[seen] == 1.0)
    assert not np.any(w[weak] > 0) and w[ramp[0] - 1] == 0 and w[ramp[-1] + 1] == 0
    assert np.count_nonzero(w) == len(seen) + len(ramp)


def test_a_label_on_a_joint_turned_away_reaches_that_turn_in_other_poses(interest_model,
                                                                        monkeypatch):
    """For "very bad", a seen frame with a joint turned far from its usual orientation (a head
    turned away) is alike to frames elsewhere whose same joint is turned alike, whatever the
    rest of the body does; frames with that joint as usual are not."""
    import kinesics.model as km
    from kinesics.model import Refinement
    from kinesics.motion import quat

    monkeypatch.setattr(km, "ALIKE_FACTOR", 0.0)  # no frame-distance spreading
    model, path = interest_model
    m = ListenerModel.load(path)
    m._sig = np.zeros((len(m.train_index_), m.graph_.frames.rotations.shape[1]))
    rot = np.array(m.graph_.frames.rotations)
    T, J = rot.shape[:2]
    j = J // 2
    turn = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.radians(70.0))
    elsewhere = np.arange(T // 2, T // 2 + 40)
    seen = np.arange(10, 30)
    for f in (seen, elsewhere):
        rot[f, j] = quat.normalize(quat.mul(rot[f, j], turn))
    m.graph_.frames = replace(m.graph_.frames, rotations=rot)  # a look-away planted twice
    r = Refinement("very_bad", 0, "everywhere", tuple(int(x) for x in seen),
                   (1.0,) * len(seen), -1)
    w = m._alike_weights(r)
    assert m._unusual_pose()[seen, j].min() > 30
    assert np.all(w[elsewhere] > 0) and np.all(w[seen] > 0)
    others = np.setdiff1d(np.arange(T), np.r_[seen, elsewhere])
    assert np.mean(w[others] > 0) < 0.02
    # good and bad are about the posture (the motion codes carry them there), not the turn
    assert not np.any(m._alike_weights(replace(r, label="bad"))[elsewhere] > 0)


def _plain_very_bad(path):
    """A model ready to refine, with nothing shaking or turned far, and a "very bad"
    everywhere on its longest edge's frames (ordinary motion): ``(model, frames, refinement)``."""
    from kinesics.model import Refinement

    m = ListenerModel.load(path)
    m.prepare_refine()
    T, J = len(m.train_index_), m.graph_.frames.rotations.shape[1]
    m._sig = np.zeros((T, J))
    m._pose_sig = np.zeros((T, J))
    t = m.table_
    e = int(np.argmax(t.motion_stop - t.motion_start))
    plain = tuple(range(int(t.motion_start[e]), int(t.motion_stop[e])))
    return m, plain, Refinement("very_bad", 0, "everywhere", plain, (1.0,) * len(plain), -1)


def test_a_very_bad_on_a_turned_joint_spreads_from_the_turned_frames_only(interest_model,
                                                                        monkeypatch):
    """A "very bad" whose seen frames include frames with a joint turned unusually far spreads
    by the frame distance from those frames only: the seen frames before the turn (the
    posture it came with) reach nothing alike. Without a turned frame, every seen frame
    spreads, as before."""
    import kinesics.model as km

    monkeypatch.setattr(km, "UNUSUAL_MATCH", 0.0)  # the same turn: no frame but the seen
    m, plain, r = _plain_very_bad(interest_model[1])
    alone = np.flatnonzero(m._alike_weights(r) > 0)
    assert len(alone) > len(plain)  # ordinary seen frames spread when nothing is turned
    turned = (10, 11, 12)  # a head turned far, elsewhere in the capture
    m._pose_sig[list(turned), 0] = 60.0
    both = replace(r, frames=turned + plain, weights=(1.0,) * (len(turned) + len(plain)))
    w = m._alike_weights(both)
    from_turned = m._alike_weights(replace(r, frames=turned, weights=(1.0,) * 3))
    # the plain frames keep their own label, and reach only what the turned frames reach
    assert set(np.flatnonzero(w > 0)) == set(plain) | set(np.flatnonzero(from_turned > 0))
    assert not set(alone) - set(plain) <= set(np.flatnonzero(w > 0))


def test_a_very_bad_on_shaking_spreads_by_the_shaking_only(interest_model, monkeypatch):
    """A "very bad" whose seen frames include frames that shake unusually (a broken stretch)
    spreads to alike shaking only, not by the frame distance: the seen frames that do not
    shake (around the stretch) reach nothing alike. "bad" is about the posture: every seen
    frame spreads."""
    import kinesics.model as km

    monkeypatch.setattr(km, "UNUSUAL_MATCH", 0.0)  # the same shaking: no frame but the seen
    m, plain, r = _plain_very_bad(interest_model[1])
    T = len(m.train_index_)
    alone = set(np.flatnonzero(m._alike_weights(r) > 0))
    assert len(alone) > len(plain)
    shaking = (10, 11, 12)
    m._sig[list(shaking), 0] = 6.0
    both = replace(r, frames=shaking + plain, weights=(1.0,) * (len(shaking) + len(plain)))
    got = set(np.flatnonzero(m._alike_weights(both) > 0))
    assert got == set(plain) | set(shaking)  # (UNUSUAL_MATCH 0: no other frame shakes alike)
    far = np.setdiff1d(np.arange(T), both.frames)[::9]
    m._sig[far, 0] = 6.0  # frames elsewhere that shake as much: those are alike
    assert set(np.flatnonzero(m._alike_weights(both) > 0)) == got | set(far.tolist())
    bad = set(np.flatnonzero(m._alike_weights(replace(both, label="bad")) > 0))
    assert len(bad - set(both.frames) - set(far.tolist())) > 0  # the plain frames spread


def test_no_session_starts_in_a_dead_end_of_forbidden_motion(interest_model):
    """A take's first node (entered by no edge) whose every out-edge is forbidden is a dead
    end (its motion still plays if the character is there): sessions no longer start there,
    and the choice there is the same (its values all move by DEAD_END)."""
    from kinesics.learn.value import DEAD_END

    model, path = interest_model
    m = ListenerModel.load(path)
    t = m.table_
    first = np.flatnonzero(np.bincount(t.next_node, minlength=t.n_nodes) == 0)
    first = [n for n in first if len(t.out_edges(n))]
    assert first and set(first) <= set(m.compile().start_nodes.tolist())
    n = int(first[0])
    out = t.out_edges(n)
    mask = np.zeros(m.value_.V_.shape, dtype=bool)
    mask[out] = True
    m.value_.set_forbidden(mask)
    assert m.value_._dead[n].all() and not m.value_._eff[out].any()
    V, V0 = m.value_.tables()
    np.testing.assert_allclose(V[out], m.value_.V_[out] + DEAD_END)
    assert np.array_equal(np.argmax(V[out], axis=0), np.argmax(m.value_.V_[out], axis=0))
    starts = m.compile().start_nodes.tolist()
    assert n not in starts and set(first) - {n} <= set(starts)


def test_the_same_labels_give_the_same_model_by_the_api_the_csv_and_the_log(
        interest_model, tmp_path, capsys):
    from kinesics.serve.feedback import FeedbackLog, Press, press_record

    _, path = interest_model
    labels = [(7, 1, "very_bad", "everywhere"), (30, 0, "bad", "context"),
              (12, 2, "good", "context")]
    api = ListenerModel.load(path)
    api.refine(labels)
    api.polish()
    csv = tmp_path / "f.csv"
    csv.write_text("edge,combination,label,scope\n"
                   + "".join(f"{e},{c},{lab},{s}\n" for e, c, lab, s in labels))
    assert main(["refine", str(path), str(csv), "--out", str(tmp_path / "csv.kin")]) == 0
    log = FeedbackLog(tmp_path / "f.jsonl", {"path": str(path), "edges": api.table_.n_edges,
                                            "combinations": api.quantizer_.n_combinations_})
    for e, c, lab, s in labels:
        r = api.as_refinement((e, c, lab, s))
        log.write(press_record(log.next_id(), Press(lab, 0, 0.0, 0.5, "s1", s), [r]))
    log.close()
    assert main(["refine", str(path), "--log", str(tmp_path / "f.jsonl"), "--out",
                 str(tmp_path / "log.kin")]) == 0
    capsys.readouterr()
    for other in (ListenerModel.load(tmp_path / "csv.kin"),
                  ListenerModel.load(tmp_path / "log.kin")):
        assert np.array_equal(other.value_.V0_, api.value_.V0_)
        assert np.array_equal(other.value_.V_, api.value_.V_)
        assert np.array_equal(other.value_.forbid_, api.value_.forbid_)
    # the history is listed by refine --list and info
    assert main(["refine", str(tmp_path / "csv.kin"), "--list", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["refinements"]
    assert [(x["label"], x["scope"], x["source"]) for x in rows] == [
        ("very_bad", "everywhere", "csv"), ("bad", "context", "csv"), ("good", "context", "csv")]
    assert main(["refine", str(tmp_path / "csv.kin"), "--undo", "r2", "--out",
                 str(tmp_path / "u.kin")]) == 0
    capsys.readouterr()
    assert main(["info", str(tmp_path / "u.kin")]) == 0
    text = capsys.readouterr().out
    assert "refinements  2 (motion rule)" in text and "very_bad" in text and " r2 " not in text


def test_a_version_1_model_file_still_loads_with_its_edge_labels(interest_model, tmp_path):
    _, path = interest_model
    meta, arrays, _ = load_archive(path, "model", (MODEL_VERSION,))
    old = {k: v for k, v in arrays.items() if not k.startswith("refine.")}
    old["feedback.edge"] = np.array([3], dtype=np.int64)
    old["feedback.combination"] = np.array([0], dtype=np.int64)
    old["feedback.label"] = np.array([2], dtype=np.int8)
    old["feedback.active"] = np.array([True])
    v0 = old["value.V0"].copy()
    v0[3, 0] = -1.0
    old["value.V0"] = v0
    save_archive(tmp_path / "v1.kin", "model", 1, meta, old)
    m = ListenerModel.load(tmp_path / "v1.kin")
    assert m.refine_rule == "paper"
    assert [(r.edge, r.combination, r.label) for r in m.feedback_] == [(3, 0, "very_bad")]
    m.undo(1)
    np.testing.assert_array_equal(m.value_.V0_, arrays["value.V0_base"])


def test_trigger_column_sets_keep_the_loudness_cues_apart():
    from kinesics.audio import ProsodyConfig, brief_feature_names
    from kinesics.model import _trigger_column_sets

    names = list(feature_names(ProsodyConfig()))
    brief = [names.index(n) for n in brief_feature_names(ProsodyConfig())]
    sets = _trigger_column_sets(names, brief)
    assert list(sets) == ["brief", "pitch", "loudness", "all"] and sets["all"] is None
    assert sets["brief"] == brief
    assert {names[i] for i in sets["loudness"]} == {
        "loudness_250ms", "loudness_500ms", "loud_rise_z050", "loud_rise_z100",
        "intensity_drop"}
    assert sorted(sets["pitch"] + sets["loudness"]) == sorted(brief)
    assert {"pitch_final_slope", "pause_now_s", "pitch_slope_500ms", "since_pause_s",
            "pitch_pause_slope"} <= {names[i] for i in sets["pitch"]}
    # one family only: no split (the brief set is that family)
    pitch_only = [i for i in brief if names[i].startswith("pitch")]
    assert list(_trigger_column_sets(names, pitch_only)) == ["brief", "all"]


def test_model_files_from_before_the_brief_loudness_keep_their_columns():
    from dataclasses import asdict

    from kinesics.audio import ProsodyConfig
    from kinesics.model import _prosody_of_file

    now = asdict(ProsodyConfig())
    before = {k: v for k, v in now.items() if k != "loud_windows_s"}  # a file written then
    old = ProsodyConfig(**_prosody_of_file(before))
    assert old.loud_windows_s == ()
    assert feature_names(old) == tuple(n for n in feature_names(ProsodyConfig())
                                       if not n.startswith("loudness_"))
    # a file from before the loudness rises (it has loud_windows_s) loads without them
    mid = {k: v for k, v in now.items() if k not in ("rise_z", "rise_hold_s")}
    old = ProsodyConfig(**_prosody_of_file(mid))
    assert old.rise_z == () and old.loud_windows_s == ProsodyConfig().loud_windows_s
    assert feature_names(old) == tuple(n for n in feature_names(ProsodyConfig())
                                       if not n.startswith("loud_rise_"))
    # ... and one from before the columns after a pause, without those
    late = {k: v for k, v in now.items() if k != "after_pause"}
    old = ProsodyConfig(**_prosody_of_file(late))
    assert not old.after_pause and old.rise_z == ProsodyConfig().rise_z
    assert feature_names(old) == tuple(n for n in feature_names(ProsodyConfig())
                                       if n not in ("since_pause_s", "pitch_pause_slope"))
    # a file that records the field keeps it
    assert ProsodyConfig(**_prosody_of_file(now)) == ProsodyConfig()
