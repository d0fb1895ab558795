"""ListenerSession: audio in any block size gives the offline frames, bit for bit; state,
snapshots, value swaps, bounded logs; a shared, frozen RuntimeModel; the pinned output."""

from __future__ import annotations

import hashlib
import threading

import numpy as np
import pytest
import soundfile as sf

from kinesics.audio import extract_features
from kinesics.errors import KinesicsError
from kinesics.graph.graph import TRANSITION
from kinesics.learn.gestures import GESTURE_KINDS, rising
from kinesics.model import generate, generate_file, load_runtime
from kinesics.motion import Motion
from kinesics.motion.bvh import read_bvh
from kinesics.runtime import (
    ArgmaxRule,
    ListenerSession,
    Policy,
    RandomRule,
    RuntimeModel,
)
from kinesics.runtime.session import MAX_DECISION_LOG
from kinesics.synth.speech import synthesize_script


@pytest.fixture(scope="module")
def runtime(interest_model) -> RuntimeModel:
    return interest_model[0].compile()


@pytest.fixture(scope="module")
def speech():
    return synthesize_script([("varied", 6.0), ("monotonous", 6.0)], seed=11)


@pytest.fixture(scope="module")
def wav(speech, tmp_path_factory):
    path = tmp_path_factory.mktemp("speech") / "speech.wav"
    speech.write_wav(path)
    return path


def _blocks(x: np.ndarray, rng: np.random.Generator, hi: int):
    i = 0
    while i < len(x):
        n = int(rng.integers(0, hi))  # 0-sample blocks too
        yield x[i:i + n]
        i += n


def _wav_samples(path):
    x, sr = sf.read(path, dtype="float64")
    return x, float(sr)


# ------------------------------------------------------------------ offline == live


def test_audio_in_random_blocks_gives_exactly_the_offline_frames(runtime, wav, tmp_path, rng):
    """generate_file (5 s blocks into a BVH) and a session fed the same samples in random
    block sizes give the same frames; the frame count is frames_for(samples)."""
    x, sr = _wav_samples(wav)
    for policy in ("value", "random"):
        out = tmp_path / f"{policy}.bvh"
        generate_file(runtime, wav, out, policy=policy, seed=3)
        offline = read_bvh(out)
        s = ListenerSession(runtime, policy, seed=3, sample_rate=sr)
        frames = []
        for block in _blocks(x, rng, 3000):
            frames += s.push_audio(block)
        assert len(frames) == s.frames_for(len(x)) == offline.n_frames
        assert [f.index for f in frames] == list(range(len(frames)))
        live = Motion(runtime.skeleton, np.stack([f.translations for f in frames]),
                      np.stack([f.rotations for f in frames]), runtime.fps)
        tmp = tmp_path / f"{policy}.live.bvh"
        from kinesics.motion.bvh import write_bvh

        write_bvh(live, tmp)
        assert tmp.read_bytes() == out.read_bytes()


def test_push_features_equals_push_audio_and_batch_generate(runtime, speech):
    audio = speech.to_audio()
    g = generate(runtime, audio, "value", seed=5)
    s = ListenerSession(runtime, "value", seed=5, sample_rate=audio.sample_rate)
    block = s.push_audio_block(audio.samples)
    np.testing.assert_array_equal(block.rotations, g.motion.rotations)
    np.testing.assert_array_equal(block.translations, g.motion.translations)
    np.testing.assert_array_equal(block.edge, g.edges)
    feats = extract_features(audio, runtime.fps, runtime.prosody)
    np.testing.assert_array_equal(block.features, feats.values)
    np.testing.assert_array_equal(block.combination, runtime.combinations(feats.values))


def test_chunks_equal_one_push_and_seeds_decide(runtime, rng):
    combos = rng.integers(0, runtime.n_combinations, 700)
    whole = ListenerSession(runtime, seed=9).push_combinations(combos)
    s = ListenerSession(runtime, seed=9)
    parts = [s.push_combinations(combos[a:b]) for a, b in ((0, 1), (1, 1), (1, 250), (250, 700))]
    for name in ("translations", "rotations", "edge", "node", "kind", "decision"):
        np.testing.assert_array_equal(getattr(whole, name),
                                      np.concatenate([getattr(p, name) for p in parts]))
    assert [p.start for p in parts] == [0, 1, 1, 250]
    other = ListenerSession(runtime, seed=10).push_combinations(combos)
    assert not np.array_equal(whole.rotations, other.rotations)


def test_frames_carry_decisions_and_the_root_stays_continuous(runtime):
    s = ListenerSession(runtime, "random", seed=1, keep_decisions=1000)
    b = s.push_combinations(np.zeros(901, dtype=np.int64))
    assert len(b) == 901 and b.translations.shape == (901, runtime.skeleton.n_joints, 3)
    dec = np.flatnonzero(b.decision)
    assert dec[0] == 0 and len(dec) == s.n_decisions == len(s.decisions)
    assert [d.frame for d in s.decisions] == dec.tolist()
    assert [d.edge for d in s.decisions] == b.edge[dec].tolist()
    # the edge of every frame between two decisions is the edge of the first
    assert np.all(np.diff(b.edge)[~b.decision[1:]] == 0)
    assert np.all(b.kind == runtime.table.kind[b.edge])
    assert np.all(runtime.table.src[b.edge] == b.node)
    step = np.linalg.norm(np.diff(b.translations[:, 0, [0, 2]], axis=0), axis=1)
    src = runtime.graph.frames.root_pos
    assert step.max() <= np.linalg.norm(np.diff(src[:, [0, 2]], axis=0), axis=1).max() + 1e-9
    frames = b.frames()
    assert frames[5].time_s == pytest.approx(5 / runtime.fps)
    np.testing.assert_array_equal(frames[5].root_position, b.translations[5, 0])
    assert frames[0].decision and frames[0].edge == s.decisions[0].edge


def test_current_state(runtime, speech):
    s = ListenerSession(runtime, seed=0, sample_rate=speech.sample_rate)
    c = s.current
    assert c.edge == -1 and c.frame == 0 and c.features is None and c.policy == "value"
    frames = s.push_audio(speech.samples[: int(2.0 * speech.sample_rate)])
    c = s.current
    assert c.frame == len(frames) == s.frames_for(int(2.0 * speech.sample_rate))
    assert c.time_s == pytest.approx(len(frames) / runtime.fps)
    assert c.edge == frames[-1].edge and c.combination == frames[-1].combination
    np.testing.assert_array_equal(c.features, frames[-1].features)
    assert c.node == runtime.table.next_node[c.edge]


# ------------------------------------------------------------------ state


def test_snapshot_restore_and_reset_replay_exactly(runtime, speech, rng):
    x, sr = speech.samples, speech.sample_rate
    s = ListenerSession(runtime, seed=4, sample_rate=sr, keep_decisions=50)
    s.push_audio(x[:30_000])
    snap = s.snapshot()
    a = s.push_audio_block(x[30_000:])
    s.restore(snap)
    b = s.push_audio_block(x[30_000:])
    np.testing.assert_array_equal(a.rotations, b.rotations)
    assert a.start == b.start
    s.reset()
    whole = s.push_audio_block(x)
    fresh = ListenerSession(runtime, seed=4, sample_rate=sr).push_audio_block(x)
    np.testing.assert_array_equal(whole.rotations, fresh.rotations)
    other = ListenerSession(runtime, seed=4, sample_rate=sr)
    with pytest.raises(KinesicsError, match="snapshot"):
        other.restore({"runtime": 0, "state": {}})


def test_swap_values_takes_effect_at_the_next_decision_only(runtime, rng):
    combos = np.zeros(400, dtype=np.int64)
    base = ListenerSession(runtime, seed=2, start_node=0)
    first = base.push_combinations(combos[:1])
    V = runtime.values["value"]
    flipped = -V  # the opposite preferences
    s = ListenerSession(runtime, seed=2, start_node=0)
    s.push_combinations(combos[:1])
    s.swap_values(flipped)
    rest_new = s.push_combinations(combos[1:])
    rest_old = base.push_combinations(combos[1:])
    clip_end = int(np.flatnonzero(rest_old.decision)[0])  # first frame of the second clip
    assert np.flatnonzero(rest_new.decision)[0] == clip_end
    np.testing.assert_array_equal(rest_new.rotations[:clip_end], rest_old.rotations[:clip_end])
    assert first.edge[0] == rest_new.edge[0]  # mid-clip: still the first clip
    assert not np.array_equal(rest_new.edge, rest_old.edge)
    with pytest.raises(KinesicsError, match="shape"):
        s.swap_values(V[:, :1])
    bad = V.copy()
    bad[0, 0] = np.nan
    with pytest.raises(KinesicsError, match="finite"):
        s.swap_values(bad)


def test_swap_values_shares_a_read_only_table_and_copies_a_writeable_one(runtime):
    V = runtime.values["value"]
    shared = -V
    shared.flags.writeable = False
    a, b = ListenerSession(runtime, seed=0), ListenerSession(runtime, seed=1)
    a.swap_values(shared)
    b.swap_values(shared)
    assert a._pending is shared and b._pending is shared  # one table for every session
    mine = -V
    a.swap_values(mine)
    mine[:] = 0.0  # the caller changes its array afterwards: the session kept a copy
    assert a._pending is not mine and not a._pending.flags.writeable
    np.testing.assert_array_equal(a._pending, -V)


def test_memory_stays_bounded_and_the_log_is_capped(runtime, rng):
    s = ListenerSession(runtime, seed=0, sample_rate=16000.0, keep_decisions=5)
    noise = 0.05 * rng.standard_normal(16000)
    for _ in range(20):  # 20 s
        s.push_audio(noise)
    assert len(s.decisions) == 5 and s.n_decisions > 5
    assert s.current.frame == s.frames_for(20 * 16000)
    quiet = ListenerSession(runtime, seed=0)
    quiet.push_combinations(np.zeros(3000, dtype=np.int64))
    assert quiet.decisions == []
    with pytest.raises(KinesicsError, match="keep_decisions"):
        ListenerSession(runtime, keep_decisions=MAX_DECISION_LOG + 1)


# ------------------------------------------------------------------ policies


def test_policies_by_name_object_and_rule(runtime, rng):
    combos = rng.integers(0, runtime.n_combinations, 500)
    a = ListenerSession(runtime, "greedy", seed=3).push_combinations(combos)
    b = ListenerSession(runtime, Policy("greedy", None, "greedy"), seed=3).push_combinations(
        combos)
    np.testing.assert_array_equal(a.edge, b.edge)
    r1 = ListenerSession(runtime, "random", seed=3).push_combinations(combos)
    zeros = runtime.with_values({"value": np.zeros_like(runtime.values["value"])})
    r2 = ListenerSession(zeros, RandomRule(), seed=3).push_combinations(combos % 1)
    np.testing.assert_array_equal(r1.edge, r2.edge)  # the random walk ignores the values
    am = ListenerSession(runtime, ArgmaxRule(), seed=3, keep_decisions=10_000)
    am.push_combinations(combos)
    t = runtime.table
    for d in am.decisions:  # always a best-scoring edge
        out = t.out_order[t.out_ptr[d.node]:t.out_ptr[d.node + 1]]
        sc = runtime.p_t[out] * runtime.values["value"][out, d.combination]
        assert runtime.p_t[d.edge] * runtime.values["value"][d.edge, d.combination] == sc.max()
    with pytest.raises(KinesicsError, match="unknown policy"):
        ListenerSession(runtime, "clever")
    with pytest.raises(KinesicsError, match="value table"):
        ListenerSession(runtime, Policy("oracle"))


def test_errors_name_the_problem(runtime):
    with pytest.raises(KinesicsError, match="RuntimeModel"):
        ListenerSession(object())
    with pytest.raises(KinesicsError, match="start node"):
        ListenerSession(runtime, start_node=10**6)
    with pytest.raises(KinesicsError, match="seed"):
        ListenerSession(runtime, seed=-1)
    s = ListenerSession(runtime)
    with pytest.raises(KinesicsError, match="combinations must be in"):
        s.push_combinations(np.array([0, 99]))
    with pytest.raises(KinesicsError, match="integer"):
        s.push_combinations(np.array([0.5]))
    with pytest.raises(KinesicsError, match="features must have shape"):
        s.push_features(np.zeros((3, 2)))


# ------------------------------------------------------------------ the shared runtime


def test_runtime_is_frozen_and_compiling_leaves_the_model_alone(interest_model, runtime):
    model = interest_model[0]
    before = {k: v.copy() for k, v in model.graph_.to_arrays()[1].items()}
    rt = model.compile()
    for a in (rt.p_t, rt.values["value"], rt.values["greedy"], rt.continuation_position):
        assert not a.flags.writeable
    with pytest.raises(ValueError):
        rt.values["value"][0, 0] = 5.0
    for k, v in model.graph_.to_arrays()[1].items():
        np.testing.assert_array_equal(v, before[k])
    tr = np.flatnonzero(rt.table.kind == TRANSITION)
    assert len(rt.blends) == 0  # blends are made when first played
    t, r = rt.edge_clip(int(tr[0]))
    assert len(rt.blends) == 1 and rt.edge_clip(int(tr[0]))[0] is t  # once, then shared
    assert not t.flags.writeable and not r.flags.writeable
    t2, r2 = model.graph_.edge_clip(int(tr[0]))
    np.testing.assert_array_equal(t, t2)
    # the same arrays as making many blends at once
    some = tr[:: max(1, len(tr) // 20)]
    bt, br = model.graph_.transition_blends(some)
    for i, e in enumerate(some):
        te, re_ = rt.edge_clip(int(e))
        np.testing.assert_array_equal(te, bt[i])
        np.testing.assert_array_equal(re_, br[i])
    np.testing.assert_array_equal(r, r2)
    # refining the model afterwards does not reach into a compiled runtime
    v = rt.values["value"].copy()
    model2 = type(model).load(interest_model[1])
    model2.refine([(int(tr[0]), 0, "very_bad")])
    np.testing.assert_array_equal(rt.values["value"], v)
    d = rt.describe()
    assert d["fps"] == rt.fps and d["feature_combinations"] == rt.n_combinations


def test_fifty_sessions_on_one_runtime_in_threads_match_sequential(runtime, speech):
    """50 sessions share one RuntimeModel; played from 5 threads at once they give what
    each gives alone (no shared mutable state)."""
    x, sr = speech.samples[: int(4 * speech.sample_rate)], speech.sample_rate
    expect = {}
    for k in range(50):
        s = ListenerSession(runtime, "value", seed=k, sample_rate=sr)
        expect[k] = s.push_audio_block(x).rotations
    sessions = {k: ListenerSession(runtime, "value", seed=k, sample_rate=sr) for k in range(50)}
    got: dict[int, list] = {k: [] for k in range(50)}
    errors = []

    def work(keys):
        try:
            for i in range(0, len(x), 1600):
                for k in keys:
                    got[k].append(sessions[k].push_audio_block(x[i:i + 1600]).rotations)
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(list(range(j, 50, 5)),)) for j in range(5)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    for k in range(50):
        np.testing.assert_array_equal(np.concatenate(got[k]), expect[k])


def test_load_runtime_straight_from_a_model_file(interest_model, runtime, rng):
    rt = load_runtime(interest_model[1])
    combos = rng.integers(0, rt.n_combinations, 300)
    a = ListenerSession(rt, seed=1).push_combinations(combos)
    b = ListenerSession(runtime, seed=1).push_combinations(combos)
    np.testing.assert_array_equal(a.rotations, b.rotations)


# ------------------------------------------------------------------ the pin

#: SHA-256 of ``kinesics generate`` output (BVH, features CSV) for a model of the conftest
#: capture (built-in 'interest' scenario, seed 3; 40 codes, 20 shifts, no gesture layer) and the
#: test speech, seed 3. First recorded with the Controller before the runtime seam existed (the
#: seam reproduced it bit for bit); re-recorded once when the default method changed (rich
#: features, response codes, time-discounted look-ahead, 0.67 s blends, two-posture scenarios),
#: and again when the transition threshold across takes got its perceptual floor (issue 19:
#: 5 degrees per joint; the procedural figure's quantile lies below it, so its graph has more
#: transitions; the real 60k graph is unchanged).
#: A change of these hashes is a change of the method's output: say why in the commit. Numbers
#: are written with 6 decimals, so tiny platform differences in floating point could change
#: them: the test is pinned to the numpy version it was recorded with.
PIN = {
    "numpy": "2.4",
    "value": ("57d6f8fef5d406a02c6dc9c0f9f4705f9c1af0d24794f6c9e7ae5647eb2924c3",
              "a748271d7099b3738098e3336471dc6a185c841eec4d2bbb8a8499402cb3381c"),
    "random": ("2360915fd2ef07b98d8a0b3c8bda2f77c065d722c7649f6d88df1cf44d7aa374",
               "4776ab1766027104da4a5bac337e5fc48c7e94fc1ceeb1336b538d1b8e293e5b"),
}


@pytest.fixture(scope="module")
def pinned_model(interest_capture):
    from kinesics.capture import load_capture
    from kinesics.model import ListenerModel

    return ListenerModel(n_codes=40, n_shifts=20, gestures=False).fit(
        load_capture(interest_capture))


def test_generate_output_is_pinned(pinned_model, wav, tmp_path):
    if not np.__version__.startswith(PIN["numpy"]):
        pytest.skip(f"pinned hashes were recorded with numpy {PIN['numpy']}x")
    model = pinned_model
    for policy in ("value", "random"):
        out, csv = tmp_path / f"{policy}.bvh", tmp_path / f"{policy}.csv"
        generate_file(model, wav, out, policy=policy, seed=3, features_out=csv)
        got = (hashlib.sha256(out.read_bytes()).hexdigest(),
               hashlib.sha256(csv.read_bytes()).hexdigest())
        assert got == PIN[policy], policy


# ------------------------------------------------------------------ the gesture layer


def test_nods_are_layered_on_the_neck_and_head_only(runtime, speech):
    """The same session without its gesture layer plays the same posture frames; with it, the
    frames a gesture covers differ on the gesture joints alone, smoothly, and the layer starts
    gestures only where the trigger fires."""
    import dataclasses

    from kinesics.motion import rotation_steps

    assert runtime.gestures is not None and runtime.gestures.n_gestures > 0
    bare = dataclasses.replace(runtime, gestures=None, trigger=None)
    x, sr = speech.samples, speech.sample_rate
    a = ListenerSession(runtime, seed=6, sample_rate=sr).push_audio_block(x)
    b = ListenerSession(bare, seed=6, sample_rate=sr).push_audio_block(x)
    np.testing.assert_array_equal(a.translations, b.translations)
    np.testing.assert_array_equal(a.edge, b.edge)  # nods never change the posture choices
    on = a.gesture >= 0
    assert on.any() and b.gesture is None
    joints = runtime.gestures.joints
    others = np.setdiff1d(np.arange(runtime.skeleton.n_joints), joints)
    np.testing.assert_array_equal(a.rotations[:, others], b.rotations[:, others])
    np.testing.assert_array_equal(a.rotations[~on], b.rotations[~on])
    assert not np.allclose(a.rotations[on][:, joints], b.rotations[on][:, joints])
    starts = np.flatnonzero(on & np.r_[True, a.gesture[1:] != a.gesture[:-1]])
    # each gesture starts where the trigger of its own kind fires, after that kind's
    # refractory time
    kinds = runtime.gestures.kinds[a.gesture[starts]]
    for code in np.unique(kinds):
        trig = runtime.trigger.triggers[GESTURE_KINDS[code]]
        mine = starts[kinds == code]
        fires = trig.probability(a.features) >= trig.threshold_
        assert trig.onsets_  # where the probability rises to the threshold, once per cue
        fires = rising(fires)
        d = trig.delay_frames_  # a gesture starts its trigger's delay after the cue
        fires = np.r_[np.zeros(d, dtype=bool), fires[:len(fires) - d]]
        assert np.all(fires[mine])
        assert np.all(np.diff(mine) >= trig.refractory_frames_)
    # smooth: a layered nod turns the head no faster than the recorded motion ever does
    src = max(np.degrees(rotation_steps(runtime.graph.frames)[:, joints]).max(), 1e-9)
    assert np.degrees(rotation_steps(Motion(runtime.skeleton, a.translations, a.rotations,
                                            runtime.fps))[:, joints]).max() <= 1.5 * src
    # streaming in small blocks gives the same layered frames
    s = ListenerSession(runtime, seed=6, sample_rate=sr)
    parts = [s.push_audio_block(x[i:i + 700]) for i in range(0, len(x), 700)]
    np.testing.assert_array_equal(np.concatenate([p.rotations for p in parts]), a.rotations)
    np.testing.assert_array_equal(np.concatenate([p.gesture for p in parts]), a.gesture)


def test_a_trigger_delay_starts_the_same_gestures_that_many_frames_later(runtime, speech):
    """With every kind's delay set to 7 frames the layer starts the same clips exactly 7
    frames later (those that still fit in the take), the posture frames stay the same, and
    a stream in small blocks (the delayed mask carried from block to block) plays the same."""
    import copy
    import dataclasses

    x, sr = speech.samples, speech.sample_rate
    out = {}
    for d in (0, 7):
        trig = copy.deepcopy(runtime.trigger)
        for t in trig.triggers.values():
            t.delay_frames_ = d
        rt = dataclasses.replace(runtime, trigger=trig)
        out[d] = ListenerSession(rt, seed=6, sample_rate=sr).push_audio_block(x)
        if d:
            s = ListenerSession(rt, seed=6, sample_rate=sr)
            parts = [s.push_audio_block(x[i:i + 700]) for i in range(0, len(x), 700)]
            np.testing.assert_array_equal(np.concatenate([p.gesture for p in parts]),
                                          out[d].gesture)
            np.testing.assert_array_equal(np.concatenate([p.rotations for p in parts]),
                                          out[d].rotations)
    a, b = out[0], out[7]
    np.testing.assert_array_equal(a.edge, b.edge)

    def starts(g):
        on = g >= 0
        return np.flatnonzero(on & np.r_[True, g[1:] != g[:-1]])

    s0, s7 = starts(a.gesture), starts(b.gesture)
    assert len(s0) >= 1
    keep = s0 + 7 < len(a.gesture)
    np.testing.assert_array_equal(s7, s0[keep] + 7)
    np.testing.assert_array_equal(b.gesture[s7], a.gesture[s0[keep]])


def test_a_session_without_raw_features_plays_the_same_frames(runtime, speech, rng):
    """``raw_features=False`` computes only the columns the model reads (the quantizer's and
    the gesture triggers'); the poses, decisions and gestures are those of a session that
    computes every column, and the other columns are NaN."""
    cols = runtime.feature_columns
    assert set(runtime.quantizer.selected_.tolist()) <= set(cols)
    if runtime.trigger is not None:
        assert set(runtime.trigger.columns_read().tolist()) <= set(cols)
    audio = speech.to_audio()
    a = ListenerSession(runtime, "value", seed=2, sample_rate=audio.sample_rate)
    b = ListenerSession(runtime, "value", seed=2, sample_rate=audio.sample_rate,
                        raw_features=False)
    fa, fb, ga = [], [], 0
    for blk in _blocks(audio.samples, rng, 4000):
        pa, pb = a.push_audio_block(blk), b.push_audio_block(blk)
        np.testing.assert_array_equal(pa.rotations, pb.rotations)
        np.testing.assert_array_equal(pa.edge, pb.edge)
        np.testing.assert_array_equal(pa.decision, pb.decision)
        if pa.gesture is not None:
            np.testing.assert_array_equal(pa.gesture, pb.gesture)
            ga += int(np.sum(pa.gesture >= 0))
        fa.append(pa.features)
        fb.append(pb.features)
    fa, fb = np.concatenate(fa), np.concatenate(fb)
    np.testing.assert_array_equal(fb[:, list(cols)], fa[:, list(cols)])
    assert np.isnan(fb).any(axis=0).sum() > fb.shape[1] // 3 and not np.isnan(fa).any()
    if runtime.trigger is not None and runtime.trigger.fires_:
        assert ga > 0  # gestures played: their trigger's columns were exercised
