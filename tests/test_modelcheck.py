"""Model files checked field by field (kinesics.modelcheck): every damage is one ModelFileError
naming the file and the field."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from kinesics.errors import ModelFileError
from kinesics.fileio import load_archive
from kinesics.model import MODEL_KIND, MODEL_VERSION, TrainSettings
from kinesics.modelcheck import check_model_archive


@pytest.fixture(scope="module")
def archive(interest_model):
    _, path = interest_model
    meta, arrays, _ = load_archive(path, MODEL_KIND, (MODEL_VERSION,))
    return path, meta, arrays


def _check(path, meta, arrays):
    check_model_archive(path, meta, arrays, TrainSettings)


def test_a_sound_model_passes(archive):
    path, meta, arrays = archive
    _check(path, meta, arrays)


def _with_feedback(arrays, edge=3, combo=1, label=2, active=True, apply=True):
    a = dict(arrays)
    a["refine.edge"] = np.array([edge], dtype=np.int64)
    a["refine.combination"] = np.array([combo], dtype=np.int64)
    a["refine.label"] = np.array([label], dtype=np.int8)
    a["refine.active"] = np.array([active])
    a["refine.id"] = np.array(["r1"])
    a["refine.source"] = np.array(["api"])
    a["refine.scope"] = np.array([0], dtype=np.int8)
    a["refine.time"] = np.array([0.0])
    a["refine.frame_ptr"] = np.array([0, 0], dtype=np.int64)
    if apply:
        v0 = a["value.V0"].copy()
        v0[edge, combo] = [1.0, 0.0, -1.0][label]
        a["value.V0"] = v0
    return a


def _set(a, key, fn):
    a = dict(a)
    a[key] = fn(np.array(a[key]))
    return a


def _nan(x):
    x = x.astype(float)
    x.flat[3] = np.nan
    return x


def _del(a, key):
    a = dict(a)
    del a[key]
    return a


ARRAY_CASES = {
    "NaN in V": (lambda a: _set(a, "value.V", _nan),
                 r"field value\.V: expected finite numbers, found 1 NaN"),
    "NaN in V0_base": (lambda a: _set(a, "value.V0_base", _nan),
                       r"field value\.V0_base: expected finite numbers"),
    "V of the wrong width": (lambda a: _set(a, "value.V", lambda x: x[:, :2]),
                             r"field value\.V: expected .* with shape \(\d+, 3\), found shape"),
    "V0 out of range": (lambda a: _set(a, "value.V0", lambda x: x + 5),
                        r"field value\.V0: expected the value table V0 .* <= 1"),
    "P rows": (lambda a: _set(a, "value.P", lambda x: x * 0.5),
               r"field value\.P: expected rows that sum to 1"),
    "sigma negative": (lambda a: _set(a, "value.sigma", lambda x: -x),
                       r"field value\.sigma: expected a positive sigma"),
    "train index": (lambda a: _set(a, "value.train_index", lambda x: x + 100),
                    r"field value\.train_index: expected feature combination"),
    "feedback edge out of range": (
        lambda a: _with_feedback(a, edge=10**6, apply=False),
        r"field refine\.edge: expected refinement edges <= \d+, found 1000000"),
    "feedback label unknown": (lambda a: _with_feedback(a, label=7, apply=False),
                               r"field refine\.label: expected refinement labels <= 2"),
    "feedback lengths": (lambda a: _set(_with_feedback(a), "refine.active",
                                        lambda x: np.array([True, False])),
                         r"field refine\.active: expected .* shape \(1,\)"),
    "V0 changed without feedback": (
        lambda a: _set(a, "value.V0", lambda x: np.where(np.arange(x.size).reshape(x.shape) == 4,
                                                         0.5 * x, x)),
        r"field value\.V0: expected V0_base \(no feedback is active\), found 1 entries"),
    "edge codes": (lambda a: {**a, "value.edge_codes": -np.ones((a["value.V"].shape[0], 4))},
                   r"field value\.edge_codes: expected motion-code shares of edges >= 0"),
    "dtype": (lambda a: _set(a, "graph.edge_src", lambda x: x.astype(float)),
              r"field graph\.edge_src: expected edge sources \(nodes\) of ints with shape "
              r"\(any,\), found dtype float64"),
    "node out of range": (lambda a: _set(a, "graph.node_frame", lambda x: x + 10**6),
                          r"field graph\.node_frame: expected node frames <= \d+"),
    "rotation not unit": (lambda a: _set(a, "graph.frames_rotations", lambda x: 2 * x),
                          r"field graph\.frames_rotations: expected unit quaternions"),
    "missing array": (lambda a: _del(a, "graph.edge_yaw"),
                      r"field graph\.edge_yaw: expected an array of floats, found nothing"),
    "codes skeleton": (lambda a: _set(a, "codes.joint_names", lambda x: x[::-1]),
                       r"field codes\.joint_names: expected the graph skeleton's joint names"),
    "codes labels": (lambda a: _set(a, "codes.labels", lambda x: x + 10**4),
                     r"field codes\.labels: expected codes of frames <= \d+"),
    "codes params not JSON": (lambda a: _set(a, "codes.params", lambda x: np.array("{oops")),
                              r"field codes\.params: expected a JSON object of parameters"),
    "codes params unknown": (
        lambda a: _set(a, "codes.params",
                       lambda x: np.array(json.dumps({**json.loads(str(x)), "colour": 1}))),
        r"field codes\.params\.colour: expected a parameter of MotionCodes"),
    "codes params type": (
        lambda a: _set(a, "codes.params",
                       lambda x: np.array(json.dumps({**json.loads(str(x)), "n_codes": "40"}))),
        r"field codes\.params\.n_codes: expected an integer, found '40'"),
    "quantizer selection": (lambda a: _set(a, "quant.selected", lambda x: x + 1000),
                            r"field quant\.selected: expected selected dimensions <= \d+"),
    "thresholds unordered": (lambda a: _set(a, "quant.thresholds_flat", lambda x: x[::-1]),
                             r"field quant\.thresholds_flat: expected increasing thresholds"),
    "gestures without trigger": (lambda a: {k: v for k, v in a.items()
                                            if not k.startswith("trig.")},
                                 r"field trig\.\*: expected the nod trigger and the nod clips"),
    "tree with a cycle": (lambda a: _set(a, "trig.nod.tree_left",
                                         lambda x: np.where(np.arange(x.size) == 1, 0, x)),
                          r"field trig\.nod\.tree_left: expected a decision tree"),
    "clip kind without a trigger": (
        lambda a: _set(a, "gest.kinds", lambda x: np.full_like(x, 3)),
        r"field gest\.kinds: expected a trigger for every kind of clip, found clips of tilt"),
    "trigger of an unknown kind": (
        lambda a: {**a, "trig.wave.threshold": np.array(0.5)},
        r"field trig\.wave\.threshold: expected KIND\.NAME with a kind in nod, lift"),
    "gesture joint": (lambda a: _set(a, "gest.joints", lambda x: x + 1000),
                      r"field gest\.joints: expected gesture joints <= \d+"),
}


@pytest.mark.parametrize("name", list(ARRAY_CASES))
def test_damaged_arrays_are_named(archive, name):
    path, meta, arrays = archive
    make, pattern = ARRAY_CASES[name]
    with pytest.raises(ModelFileError, match=f"^{path}: damaged file: {pattern}"):
        _check(path, meta, make(dict(arrays)))


def test_feedback_that_matches_v0_passes(archive):
    path, meta, arrays = archive
    _check(path, meta, _with_feedback(arrays))
    _check(path, meta, _with_feedback(arrays, active=False, apply=False))  # undone: no effect
    with pytest.raises(ModelFileError, match=r"field value\.V0: expected V0_base \(no feedback"):
        _check(path, meta, _with_feedback(arrays, active=False))  # undone, yet applied


def _meta(meta, path_keys, value):
    m = copy.deepcopy(meta)
    d = m
    for k in path_keys[:-1]:
        d = d[k]
    if value is KeyError:
        del d[path_keys[-1]]
    else:
        d[path_keys[-1]] = value
    return m


META_CASES = {
    "fps zero": (["fps"], 0, r"damaged file: field fps: expected a finite number from 0\.001 to "
                            r"100000, found 0"),
    "fps negative": (["fps"], -24, r"field fps: expected a finite number from .*found -24"),
    "fps a word": (["fps"], "fast", r"field fps: expected a finite number, found 'fast'"),
    "fps not the graph's": (["fps"], 24.0, r"field fps: expected the graph's frame rate"),
    "takes missing": (["takes"], KeyError, r"field takes: expected a JSON list, found nothing"),
    "takes a string": (["takes"], "a", r"field takes: expected a JSON list, found 'a'"),
    "takes not the graph's": (["takes"], ["x", "y", "z"], r"field takes: expected the graph's "
                                                          r"takes"),
    "feature names": (["feature_names"], [1, 2], r"field feature_names: expected a list of "
                                                 r"distinct, non-empty names"),
    "unknown prosody key": (["prosody", "vibrato"], 3,
                            r"field prosody: unknown setting\(s\) 'vibrato'"),
    "prosody type": (["prosody", "semitones"], "false",
                     r"field prosody\.semitones: expected true or false, found 'false'"),
    "settings type": (["settings", "n_codes"], "many",
                      r"field settings\.n_codes: expected an integer, found 'many'"),
    "graph blend frames": (["graph", "blend_frames"], -3,
                           r"field graph\.blend_frames: expected a whole number from 2 to "
                           r"100000, found -3"),
    "graph fps": (["graph", "fps"], 0.0, r"field graph\.fps: expected a finite number from"),
    "graph config": (["graph", "config", "blend_s"], "fast",
                     r"field graph\.config\.blend_s: expected a finite number, found 'fast'"),
    "timings": (["timings", "graph_s"], "slow", r"field timings\.graph_s: expected a number"),
}


@pytest.mark.parametrize("name", list(META_CASES))
def test_damaged_metadata_is_named(archive, name):
    path, meta, arrays = archive
    keys, value, pattern = META_CASES[name]
    with pytest.raises(ModelFileError, match=f"^{path}: (damaged file: )?{pattern}"):
        _check(path, _meta(meta, keys, value), arrays)


def test_settings_from_a_newer_kinesics_say_so(archive):
    path, meta, arrays = archive
    m = _meta(_meta(meta, ["settings", "warp_drive"], True), ["software_version"], "7.2.0")
    with pytest.raises(ModelFileError, match=r"field settings: unknown setting\(s\) "
                                             r"'warp_drive', made by a newer kinesics "
                                             r"\(version 7\.2\.0; this is"):
        _check(path, m, arrays)
    m = _meta(_meta(meta, ["graph", "config", "warp"], 1), ["software_version"], "7.2.0")
    with pytest.raises(ModelFileError, match=r"field graph\.config: unknown setting\(s\) 'warp', "
                                             r"made by a newer kinesics \(version 7\.2\.0"):
        _check(path, m, arrays)
