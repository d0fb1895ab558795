"""Nods: found in motion, cut into additive clips, timed by voice features, stored as arrays."""

from __future__ import annotations

import numpy as np
import pytest

from kinesics.errors import KinesicsError, NotFittedError
from kinesics.learn.gestures import (
    GESTURE_KINDS,
    GestureLibrary,
    GestureTriggers,
    NodTrigger,
    chance_f1,
    find_gestures,
    find_nods,
    held_out_f1,
    nod_onsets_f1,
    tree_predict,
)
from kinesics.motion import Motion, quat
from kinesics.motion.body import find_body_map, head_pitch, tophat
from kinesics.synth.figure import BehaviourSchedule, realise

FPS = 30.0


def _nodding(seconds: float, nods, seed: int = 0):
    T = int(seconds * FPS)
    sched = BehaviourSchedule(FPS, np.zeros(T, dtype=np.int8), np.asarray(nods, dtype=float),
                              np.zeros(T, dtype=bool))
    return realise(sched, seed=seed)


def test_find_nods_recovers_scripted_nods_and_nothing_else():
    truth = [2.0, 6.5, 9.0, 14.2]
    m = _nodding(18.0, truth)
    found = find_nods(m)
    assert found.shape == (4, 3)
    onsets = found[:, 0] / FPS
    np.testing.assert_allclose(onsets, truth, atol=0.15)
    assert np.all(found[:, 0] < found[:, 1]) and np.all(found[:, 1] < found[:, 2])
    assert np.all((found[:, 2] - found[:, 0]) / FPS < 1.2)
    # the same figure without nods: none found
    assert len(find_nods(_nodding(18.0, []))) == 0


def test_a_gesture_that_shakes_frame_to_frame_is_no_clip():
    """A nod cut from a stretch of frame-to-frame shaking (broken capture) is left in the
    motion and not made a clip; the smooth nods are cut as before, the same clips."""
    m = _nodding(15.0, [2.0, 6.5, 11.0], seed=2)
    nods = find_nods(m)
    bm = find_body_map(m.skeleton)
    joints = [*bm.neck, bm.head]
    a, _, b = nods[1]
    rng = np.random.default_rng(0)
    r = np.array(m.rotations)
    noise = quat.from_rotvec(rng.normal(0.0, np.radians(1.5), (b - a + 1, len(joints), 3)))
    r[a:b + 1][:, joints] = quat.normalize(quat.mul(r[a:b + 1][:, joints], noise))
    shaky = Motion(m.skeleton, m.translations, r, m.fps)
    lib, (clean,) = GestureLibrary.from_motions([shaky], [nods])
    ref, _ = GestureLibrary.from_motions([m], [nods])
    assert lib.n_gestures == 2
    np.testing.assert_array_equal(lib.clips[0], ref.clips[0])
    np.testing.assert_array_equal(lib.clips[1, :lib.lengths[1]], ref.clips[2, :ref.lengths[2]])
    np.testing.assert_array_equal(clean.rotations[a:b + 1], shaky.rotations[a:b + 1])


def test_library_clips_are_additive_and_the_cleaned_motion_has_no_nods():
    truth = [2.0, 6.5, 11.0]
    m = _nodding(15.0, truth, seed=2)
    nods = find_nods(m)
    lib, (clean,) = GestureLibrary.from_motions([m], [nods])
    bm = find_body_map(m.skeleton)
    assert list(lib.joints) == [*bm.neck, bm.head] and lib.n_gestures == 3
    for i in range(lib.n_gestures):
        c = lib.clips[i, :lib.lengths[i]]
        ends = quat.angle_between(c[[0, -1]], np.array([1.0, 0, 0, 0]))
        assert np.degrees(ends).max() < 1e-6  # identity at both ends
        assert np.degrees(quat.angle_between(c, np.array([1.0, 0, 0, 0]))).max() > 4.0
        np.testing.assert_array_equal(lib.clips[i, lib.lengths[i]:, :, 0], 1.0)  # padding
    assert len(find_nods(clean)) == 0
    others = [j for j in range(m.skeleton.n_joints) if j not in lib.joints]
    np.testing.assert_array_equal(clean.rotations[:, others], m.rotations[:, others])
    # re-applying the clips to the cleaned motion gives the nodding motion back
    r = np.array(clean.rotations)
    for (a, _, b), i in zip(nods, range(lib.n_gestures), strict=True):
        r[a:b + 1][:, lib.joints] = quat.mul(r[a:b + 1][:, lib.joints], lib.clips[i, :b - a + 1])
    assert np.degrees(quat.angle_between(r, m.rotations)).max() < 1e-6
    again = GestureLibrary.from_arrays(lib.to_arrays())
    np.testing.assert_array_equal(again.clips, lib.clips)
    with pytest.raises(KinesicsError, match="shape"):
        GestureLibrary(lib.joints, lib.clips[:, :, :1], lib.lengths)
    with pytest.raises(KinesicsError, match="missing"):
        GestureLibrary.from_arrays({"joints": lib.joints})


def test_tree_predict_equals_the_fitted_tree(rng):
    from sklearn.tree import DecisionTreeClassifier

    x = rng.normal(size=(600, 3))
    y = ((x[:, 0] > 0.3) & (x[:, 2] < 0.5)).astype(int)
    clf = DecisionTreeClassifier(max_depth=4, random_state=0).fit(x, y)
    t = clf.tree_
    counts = t.value[:, 0, :]
    tree = {"left": t.children_left, "right": t.children_right,
            "feature": np.maximum(t.feature, 0), "threshold": t.threshold,
            "value": counts[:, 1] / counts.sum(axis=1), "depth": np.array(clf.get_depth())}
    xt = rng.normal(size=(300, 3))
    np.testing.assert_allclose(tree_predict(tree, xt), clf.predict_proba(xt)[:, 1])
    # a live block of a few rows walks the tree row by row: the same leaves
    few = np.concatenate([tree_predict(tree, xt[i:i + 3]) for i in range(0, 300, 3)])
    np.testing.assert_array_equal(few, tree_predict(tree, xt))
    np.testing.assert_allclose(few, clf.predict_proba(xt)[:, 1])


def test_trigger_learns_a_planted_cue_and_round_trips(rng):
    """Column 0 is 'seconds since the voice stopped' (0 while speaking), column 1 'the pitch
    fell'; the listener nods 0.5 s into pauses that follow a fall. The trigger finds that on
    new takes, never fires twice within its refractory time, and survives to_arrays."""
    def take(seed):
        r = np.random.default_rng(seed)
        T = 1800
        since = np.zeros(T)
        fell = np.zeros(T)
        onsets = []
        t = 30
        while t < T - 200:
            speak = int(r.integers(45, 120))
            pause = int(r.integers(30, 60))
            f = r.random() < 0.6
            a = t + speak
            since[a:a + pause] = np.arange(pause) / FPS
            fell[t:a + pause] = float(f)
            if f:
                onsets.append(a + 15)
            t = a + pause
        x = np.stack([since, fell, r.normal(size=T)], axis=1)
        return x, np.array(onsets)

    train = [take(s) for s in range(4)]
    trig = NodTrigger().fit([x for x, _ in train], [o for _, o in train], FPS)
    assert trig.train_f1_ > 0.9
    x, truth = take(11)
    fired, _ = trig.fire(x)
    assert nod_onsets_f1(fired / FPS, truth / FPS) > 0.9
    assert np.all(np.diff(fired) >= trig.refractory_frames_)
    again = NodTrigger.from_arrays(trig.to_arrays())
    np.testing.assert_array_equal(again.fire(x)[0], fired)
    with pytest.raises(NotFittedError):
        NodTrigger().probability(x)
    bad = trig.to_arrays()
    bad["tree_left"] = bad["tree_left"] + 1000
    with pytest.raises(KinesicsError, match="missing nodes"):
        NodTrigger.from_arrays(bad)


def test_trigger_learns_the_delay_from_a_stepped_cue_to_the_onsets():
    """Features in 8-frame steps (as a 0.25 s hop gives them): the cue steps up at frame s,
    and the gesture starts at s + 6. The first frame over the threshold is s, so the trigger
    learns a delay of 6 frames and fires on the onsets themselves; its arrays keep the
    delay, arrays from before it load with none, and a negative one is refused."""
    def take(seed):
        r = np.random.default_rng(seed)
        T = 1600
        cue = np.zeros(T)
        onsets = []
        for s in range(64, T - 100, 8 * int(r.integers(10, 16))):
            cue[s:s + 8] = 1.0
            onsets.append(s + 6)
        return np.column_stack([cue, r.normal(size=T)]), np.array(onsets)

    train = [take(s) for s in range(3)]
    trig = NodTrigger(max_depth=2).fit([x for x, _ in train], [o for _, o in train], FPS)
    assert trig.delay_frames_ == 6
    x, truth = take(7)
    fired, _ = trig.fire(x)
    np.testing.assert_array_equal(fired, truth)
    assert trig.train_f1_ == pytest.approx(1.0)
    arrays = trig.to_arrays()
    assert int(arrays["delay_frames"]) == 6
    np.testing.assert_array_equal(NodTrigger.from_arrays(arrays).fire(x)[0], truth)
    old = {k: v for k, v in arrays.items() if k != "delay_frames"}
    assert NodTrigger.from_arrays(old).delay_frames_ == 0
    np.testing.assert_array_equal(NodTrigger.from_arrays(old).fire(x)[0], truth - 6)
    with pytest.raises(KinesicsError, match="delay"):
        NodTrigger.from_arrays({**arrays, "delay_frames": np.array(-1)})


def test_a_lasting_cue_is_answered_once_at_its_start():
    """A cue that lasts (2 s of loud speech) answered by one gesture at its start: the trigger
    fires once per cue, where it begins, not again after every refractory time; a model file
    from before rising-edge firing (no "onsets" array) fires on every frame over the
    threshold, as it was fitted."""
    def take(seed):
        r = np.random.default_rng(seed)
        T = 2400
        cue = np.zeros(T)
        onsets = []
        for s in range(60, T - 300, int(r.integers(230, 260))):
            # a brief cue, then 40 frames later a lasting one (4 s): one gesture each
            cue[s:s + 15] = 1.0
            cue[s + 40:s + 160] = 1.0
            onsets += [s, s + 40]
        return np.column_stack([cue, r.normal(size=T)]), np.array(onsets)

    train = [take(s) for s in range(3)]
    trig = NodTrigger(max_depth=2).fit([x for x, _ in train], [o for _, o in train], FPS)
    assert trig.onsets_ and trig.refractory_frames_ < 120  # the lasting cue outlasts it
    x, truth = take(5)
    fired, _ = trig.fire(x)
    np.testing.assert_array_equal(fired, truth)
    arrays = trig.to_arrays()
    np.testing.assert_array_equal(NodTrigger.from_arrays(arrays).fire(x)[0], truth)
    old = NodTrigger.from_arrays({k: v for k, v in arrays.items() if k != "onsets"})
    assert not old.onsets_
    level = old.fire(x)[0]
    assert len(level) > len(truth) and set(truth.tolist()) <= set(level.tolist())


def test_a_cue_that_shows_after_the_onset_is_learned_within_late_s():
    """The cue steps up 5 frames after each gesture began (features that describe the voice
    late): with positives only within tolerance_s of the onsets no frame of the cue is one
    and the cue's rise is not what fires; with late_s = 0.2 s the trigger fires on the cue,
    5 frames late, well within the +-0.5 s of the F1."""
    def take(seed):
        r = np.random.default_rng(seed)
        T = 1600
        cue = np.zeros(T)
        onsets = []
        o = 60
        while o < T - 100:
            cue[o + 5:o + 13] = 1.0
            onsets.append(o)
            o += int(r.integers(90, 140))
        return np.column_stack([cue, r.normal(size=T)]), np.array(onsets)

    train = [take(s) for s in range(3)]
    xs, ons = [x for x, _ in train], [o for _, o in train]
    x, truth = take(9)
    blind = NodTrigger(max_depth=2, late_s=0.0).fit(xs, ons, FPS)
    lag = blind.fire(x)[0][:, None] - truth[None, :]
    on_rise = np.any((lag >= 0) & (lag <= 6), axis=1)
    assert on_rise.mean() < 0.5
    trig = NodTrigger(max_depth=2).fit(xs, ons, FPS)
    fired, _ = trig.fire(x)
    assert nod_onsets_f1(fired / FPS, truth / FPS) > 0.95
    assert np.all((fired - truth >= 0) & (fired - truth <= 6))


def test_a_trigger_fires_only_from_min_fire_probability(monkeypatch):
    """The firing threshold is the best training F1 among the tree's probabilities of at least
    MIN_FIRE_PROBABILITY: a leaf under it (frames that hold onsets less often than the takes
    on average, the tree being class-balanced) is never fired, even where entering it would
    win the training F1; a tree with no leaf that sure fires at its surest."""
    import kinesics.learn.gestures as G

    T = 3000
    p = np.zeros(T)
    sure = np.arange(100, 1500, 140)  # 10 onsets with a sure leaf just before them
    weak = np.arange(1600, 2900, 130)  # 10 onsets at the start of a weak leaf's stretches
    for a in sure:
        p[a - 3:a + 1] = 0.9
    for a in weak:
        p[a:a + 60] = 0.3
    onsets = np.sort(np.r_[sure, weak])
    trig = NodTrigger()
    trig.refractory_frames_, trig.onsets_, trig.delay_frames_ = 24, True, 0
    f1, thr = trig._choose_threshold([p], [onsets], FPS)
    assert thr == pytest.approx(0.9) and f1 == pytest.approx(2 * 10 / (10 + 20))
    monkeypatch.setattr(G, "MIN_FIRE_PROBABILITY", 0.0)  # the training F1 alone
    f1_all, thr_all = trig._choose_threshold([p], [onsets], FPS)
    assert thr_all == pytest.approx(0.3) and f1_all > f1  # would take the weak leaf in
    monkeypatch.setattr(G, "MIN_FIRE_PROBABILITY", 0.95)  # no leaf that sure: the surest
    assert trig._choose_threshold([p], [onsets], FPS)[1] == pytest.approx(0.9)
    assert trig._choose_threshold([np.zeros(T)], [onsets], FPS)[1] is None


def test_a_trigger_without_nods_never_fires():
    x = np.zeros((300, 2))
    trig = NodTrigger().fit([x], [np.zeros(0, dtype=int)], FPS)
    assert len(trig.fire(x)[0]) == 0


def test_onset_f1_by_hand():
    assert nod_onsets_f1([1.0, 3.0], [1.2, 3.6]) == pytest.approx(0.5)  # 3.6 is 0.6 away
    assert nod_onsets_f1([], []) == 1.0 and nod_onsets_f1([1.0], []) == 0.0
    assert nod_onsets_f1([1.0, 1.1], [1.05]) == pytest.approx(2 / 3)  # one-to-one


def _gesturing(seconds: float, onsets, gesture: str, seed: int = 0):
    T = int(seconds * FPS)
    sched = BehaviourSchedule(FPS, np.zeros(T, dtype=np.int8), np.asarray(onsets, dtype=float),
                              np.zeros(T, dtype=bool))
    return realise(sched, seed=seed, gesture=gesture)


@pytest.mark.parametrize("gesture", ["nod", "lift", "shake", "tilt"])
def test_find_gestures_names_each_kind_without_assuming_a_direction(gesture):
    """A listener making only one kind of gesture: every one is found, as that kind (named by
    the rig's forward kinematics), and no gesture of another kind."""
    truth = [2.0, 5.5, 9.0, 12.4, 16.0]
    found = find_gestures(_gesturing(19.0, truth, gesture, seed=3))
    assert set(found) == set(GESTURE_KINDS)
    np.testing.assert_allclose(found[gesture][:, 0] / FPS, truth, atol=0.3)
    assert sum(len(v) for k, v in found.items() if k != gesture) == 0


def test_find_nods_finds_a_nod_every_second_and_nothing_in_a_still_listener():
    """The idle level is measured between gestures: a listener nodding every second (most
    frames inside a nod) still has its nods found; a still listener has none."""
    truth = np.arange(1.0, 19.0, 1.0)
    T = int(20.0 * FPS)
    m = realise(BehaviourSchedule(FPS, np.zeros(T, dtype=np.int8), truth,
                                  np.zeros(T, dtype=bool)), seed=1, double_nod_share=0.0)
    sig = tophat(head_pitch(m), FPS)
    assert 4.0 * np.percentile(sig, 75) > sig.max()  # a take-wide idle level hides them all
    found = find_nods(m)
    assert len(found) >= 0.9 * len(truth)
    np.testing.assert_allclose(found[:, 0] / FPS, truth[:len(found)], atol=0.2)
    still = _nodding(20.0, [])
    still = Motion(still.skeleton, still.translations,
                   np.broadcast_to(still.rotations[:1], still.rotations.shape), still.fps)
    assert len(find_nods(still)) == 0
    assert sum(len(v) for v in find_gestures(still).values()) == 0


def test_gesture_triggers_one_per_kind_and_legacy_arrays(rng):
    """A trigger per kind present, each on its own cue; the arrays round-trip, and arrays of a
    format-1 model (one nod trigger, no kind prefix) read as the nod trigger."""
    T = 3000
    x = rng.normal(size=(T, 2))
    nod_on = np.flatnonzero(x[:, 0] > 2.2)
    lift_on = np.flatnonzero(x[:, 1] > 2.2)
    g = {"nod": np.stack([nod_on, nod_on + 2, nod_on + 5], 1),
         "lift": np.stack([lift_on, lift_on + 2, lift_on + 5], 1)}
    trig = GestureTriggers.fit([x], [g], FPS)
    assert trig.kinds == ("nod", "lift") and trig.fires_
    f0 = trig.triggers["nod"].tree_["feature"][0]
    f1 = trig.triggers["lift"].tree_["feature"][0]
    assert (f0, f1) == (0, 1)  # each kind's tree splits first on its own cue
    again = GestureTriggers.from_arrays(trig.to_arrays())
    assert again.kinds == trig.kinds
    np.testing.assert_array_equal(again.triggers["lift"].fire(x)[0],
                                  trig.triggers["lift"].fire(x)[0])
    legacy = GestureTriggers.from_arrays(trig.triggers["nod"].to_arrays())
    assert legacy.kinds == ("nod",)
    with pytest.raises(KinesicsError, match="kind"):
        GestureTriggers.from_arrays({"wave.threshold": np.array(0.5)})


def _cued_take(seed: int, noise: int = 3):
    """A take whose gestures start 0.3 s into every step of column 0 (one split times them
    all), with ``noise`` columns of noise a deeper tree may fit."""
    r = np.random.default_rng(seed)
    T = 1500
    cue = np.zeros(T)
    onsets = []
    for a in range(60, T - 90, int(r.integers(90, 150))):
        cue[a:a + 20] = 1.0
        onsets.append(a + 9)
    x = np.column_stack([cue + 0.05 * r.normal(size=T), r.normal(size=(T, noise))])
    return x, np.array(onsets, dtype=np.int64)


def test_held_out_f1_holds_out_folds_of_takes_beyond_max_held_out_folds(monkeypatch):
    """Beyond MAX_HELD_OUT_FOLDS takes, take i is held out with the others of fold i mod K:
    K fits, and the pooled F1 of each fold's trigger fired on its own held-out takes."""
    import kinesics.learn.gestures as G

    monkeypatch.setattr(G, "MAX_HELD_OUT_FOLDS", 2)
    takes = [_cued_take(s, noise=2) for s in range(4)]
    xs, ons = [x for x, _ in takes], [o for _, o in takes]
    fits = []
    real_fit = G.NodTrigger.fit

    def counted(self, features, onsets, fps, columns=None):
        fits.append(len(features))
        return real_fit(self, features, onsets, fps, columns=columns)

    monkeypatch.setattr(G.NodTrigger, "fit", counted)
    f1, _ = held_out_f1(xs, ons, FPS, max_depth=2)
    assert fits == [2, 2]
    tp = n = 0.0
    for k in (0, 1):
        trig = real_fit(G.NodTrigger(max_depth=2), [xs[j] for j in (1 - k, 3 - k)],
                        [ons[j] for j in (1 - k, 3 - k)], FPS)
        for i in (k, k + 2):
            d, g = trig.fire(xs[i])[0] / FPS, ons[i] / FPS
            tp += G.nod_onsets_f1(d, g) * (len(d) + len(g)) / 2
            n += len(d) + len(g)
    assert f1 == pytest.approx(2 * tp / n)


def test_held_out_f1_by_hand():
    """Fitted on one take and fired on its twin, a trigger on a clean cue times every
    gesture: F1 1; a gesture in one take only leaves nothing to hold out: NaN."""
    x, on = _cued_take(0, noise=0)
    f1, chance = held_out_f1([x, x.copy()], [on, on.copy()], FPS)
    rate = len(on) / (len(x) / FPS)  # fired as often as the gestures come
    assert f1 == pytest.approx(1.0) and chance == pytest.approx(chance_f1(rate))
    assert np.isnan(held_out_f1([x, x], [on, np.zeros(0, dtype=np.int64)], FPS)).all()
    assert np.isnan(held_out_f1([x], [on], FPS)).all()
    with pytest.raises(KinesicsError, match="onset lists"):
        held_out_f1([x, x], [on], FPS)


def test_each_kind_takes_the_depth_that_times_it_best_on_takes_left_out():
    """The chosen depth is the one with the best held-out F1 (measured here depth by depth),
    the trigger says that F1 and keeps it through its arrays; with nothing to hold out, the
    deepest is used; bad depths are refused."""
    takes = [_cued_take(s) for s in range(4)]
    xs, ons = [x for x, _ in takes], [o for _, o in takes]
    gestures = [{"shake": np.stack([o, o + 3, o + 9], 1)} for o in ons]
    scores = {d: held_out_f1(xs, ons, FPS, max_depth=d)[0] for d in (1, 2, 6)}
    best = max(scores.values())
    trig = GestureTriggers.fit(xs, gestures, FPS, depths=(6, 1, 2)).triggers["shake"]
    chosen = trig.max_depth
    assert chosen in (1, 2, 6) and scores[chosen] == pytest.approx(best)
    assert all(scores[d] < best for d in scores if d < chosen)  # the shallowest of the best
    assert trig.held_out_f1_ == pytest.approx(best)
    again = NodTrigger.from_arrays(trig.to_arrays())
    assert again.held_out_f1_ == pytest.approx(best)
    old = {k: v for k, v in trig.to_arrays().items() if k != "held_out_f1"}
    assert np.isnan(NodTrigger.from_arrays(old).held_out_f1_)  # a file from before
    one = GestureTriggers.fit(xs[:1], gestures[:1], FPS, depths=(1, 6)).triggers["shake"]
    assert np.isnan(one.held_out_f1_) and one.max_depth == 6
    with pytest.raises(KinesicsError, match="depths"):
        GestureTriggers.fit(xs, gestures, FPS, depths=(0, 2))


def test_each_kind_takes_the_column_set_that_times_it_on_takes_left_out():
    """Given candidate column sets, a kind whose cue lies outside one set takes the other
    (the candidate order breaks ties only); its trees split on that set alone."""
    takes = [_cued_take(s) for s in range(4)]
    xs = [x for x, _ in takes]
    gestures = [{"lift": np.stack([o, o + 3, o + 9], 1)} for _, o in takes]
    trig = GestureTriggers.fit(xs, gestures, FPS, columns={"noise": [1, 2, 3], "cue": [0, 1]},
                               depths=(2, 3)).triggers["lift"]
    assert trig.columns_name_ == "cue" and trig.held_out_f1_ > 0.8
    used = trig.tree_["feature"][trig.tree_["left"] >= 0]
    assert set(used.tolist()) <= {0, 1} and 0 in used
    with pytest.raises(KinesicsError, match="column sets"):
        GestureTriggers.fit(xs, gestures, FPS, columns={})


def test_the_simplest_candidate_within_one_standard_error_is_taken():
    """Candidates (set, depth); F1 0.60 at depth 5 beats 0.55 at depth 2 by less than one
    standard error over 30 gestures (sqrt(0.6 * 0.4 / 30) = 0.089): depth 2 is taken; over
    3000 gestures (0.009) the better one is; among equals of one depth the first set."""
    from kinesics.learn.gestures import _simplest_good

    cands = [("brief", 2), ("brief", 5), ("all", 2), ("all", 5)]
    names = ["brief", "all"]
    scores = [0.55, 0.60, 0.40, float("nan")]
    ok = [0, 1, 2]
    assert _simplest_good(ok, scores, cands, names, 30, 3) == 0
    assert _simplest_good(ok, scores, cands, names, 3000, 3) == 1
    assert _simplest_good(ok, [0.55, 0.6, 0.55, 0.0], cands, names, 30, 3) == 0
    assert _simplest_good(ok, [0.40, 0.6, 0.55, 0.0], cands, names, 30, 3) == 2  # other set
    assert _simplest_good([], scores, cands, names, 30, 3) == 3  # nothing measured


def test_chance_f1_by_hand():
    assert chance_f1(0.0) == 0.0
    assert chance_f1(1.0) == pytest.approx(1 - np.exp(-1.0))  # +-0.5 s around one a second
    assert chance_f1(0.1, margin_s=1.0) == pytest.approx(1 - np.exp(-0.2))
    p, r = 1 - np.exp(-0.1), 1 - np.exp(-1.0)  # firing more often buys recall, not precision
    assert chance_f1(0.1, 1.0) == pytest.approx(2 * p * r / (p + r))
    with pytest.raises(KinesicsError, match="rate"):
        chance_f1(float("nan"))


def test_a_kind_the_voice_does_not_time_gets_no_trigger():
    """Tilts at random times (nothing in the features says when) are timed no better than
    at random on takes left out: no trigger, recorded in untimed_; the cued kind keeps its
    trigger. With nothing timed at all, one nod trigger that never fires."""
    takes = [_cued_take(s) for s in range(4)]
    xs = [x for x, _ in takes]
    rng = np.random.default_rng(5)
    gestures = []
    for x, o in takes:
        tilt = np.sort(rng.choice(np.arange(30, len(x) - 30), size=len(o), replace=False))
        gestures.append({"nod": np.stack([o, o + 3, o + 9], 1),
                         "tilt": np.stack([tilt, tilt + 3, tilt + 9], 1)})
    trig = GestureTriggers.fit(xs, gestures, FPS, depths=(2, 3))
    assert trig.kinds == ("nod",) and trig.fires_
    assert set(trig.untimed_) == {"tilt"}
    tilts = [g["tilt"][:, 0] for g in gestures]
    f1, chance = held_out_f1(xs, tilts, FPS, max_depth=2)
    n = sum(len(t) for t in tilts)  # what decided it, at the depth it would have taken
    assert f1 <= chance + 2 * np.sqrt(chance * (1 - chance) / n)
    assert trig.triggers["nod"].held_out_f1_ > 0.8  # far beyond chance: kept
    only = GestureTriggers.fit(xs, [{"tilt": g["tilt"]} for g in gestures], FPS, depths=(2,))
    assert only.kinds == ("nod",) and not only.fires_ and "tilt" in only.untimed_
