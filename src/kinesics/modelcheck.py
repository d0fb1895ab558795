"""Checks of a saved listener model, field by field, before anything is built from it.

A model file (:mod:`kinesics.fileio` archive of kind ``"model"``) holds the JSON metadata and
the arrays of the motion graph (``graph.*``), the motion codes (``codes.*``), the voice
quantizer (``quant.*``), the value function (``value.*``), the refinement history
(``feedback.*``) and, when trained with gestures, the nod clips (``gest.*``) and their trigger
(``trig.*``). :func:`check_model_archive` checks all of it on the raw archive, as
:func:`kinesics.fileio.load_archive` returns it: every field's presence, dtype, shape, range and
finiteness, and the cross-references between the parts (the value table has one row per graph
edge and one column per quantizer combination, the feedback names existing edges and
combinations and reproduces ``V0`` from ``V0_base``, the codes and the graph share a skeleton,
the gesture joints exist, the trigger's tree is a tree over the model's features). Any problem
is one :class:`~kinesics.errors.ModelFileError` naming the file and the field::

    me.kin: damaged file: field value.V: expected finite numbers, found 3 NaN or infinite value(s)

Settings written by a newer kinesics are reported as such ("made by a newer kinesics (version
X)"), not as a type error.
"""

from __future__ import annotations

import inspect
import json
import os
import typing
from typing import Any

import numpy as np

from kinesics.audio import ProsodyConfig
from kinesics.errors import ModelFileError
from kinesics.fileio import ArchiveFields, settings_from_dict, type_problem
from kinesics.graph.graph import check_graph_arrays
from kinesics.learn.codes import MotionCodes
from kinesics.learn.gestures import GESTURE_KINDS
from kinesics.learn.quantize import MIQuantizer
from kinesics.learn.value import LABELS

__all__ = ["check_model_archive"]

#: Frame rates a model may hold (as graph files).
_FPS_RANGE = (1e-3, 1e5)
#: Largest magnitude of a value-table entry: V* is a discounted sum of shares and labels in
#: [-1, 1], so anything near this is damage.
_MAX_VALUE = 1e6
_SELECTIONS = ("single", "pitch+intensity", "greedy", "pair")


def check_model_archive(path: str | os.PathLike, meta: Any, arrays: dict[str, np.ndarray],
                        settings_type: type | None = None) -> dict[str, Any]:
    """Check a model archive completely; return the checked graph fields
    (:func:`~kinesics.graph.graph.check_graph_arrays`) when it is sound.

    Parameters
    ----------
    path : path
        The file, named in every message.
    meta : dict
        The archive's JSON metadata.
    arrays : dict of str to ndarray
        The archive's arrays, with their prefixes (``graph.``, ``codes.``...).
    settings_type : dataclass type, optional
        The training settings class (``kinesics.model.TrainSettings``); ``meta["settings"]``
        is then checked against its fields and types.

    Raises
    ------
    ModelFileError
        ``PATH: damaged file: field FIELD: expected ..., found ...`` for the first problem, or
        "made by a newer kinesics (version X)" for settings this kinesics does not know.
    """
    path = os.fspath(path)
    fm = ArchiveFields(path, {}, "")
    if not isinstance(meta, dict):
        raise fm.fail("(metadata)", "a JSON object", type(meta).__name__)
    version = fm.meta_value(meta, "software_version", str, optional=True)
    if settings_type is not None:
        settings_from_dict(settings_type, fm.meta_value(meta, "settings", dict),
                           f"{path}: field settings", ModelFileError, version)
    prosody = fm.meta_value(meta, "prosody", dict)
    settings_from_dict(ProsodyConfig, prosody, f"{path}: field prosody", ModelFileError, version)
    takes = fm.meta_value(meta, "takes", list)
    feature_names = fm.meta_value(meta, "feature_names", list)
    for key, values in (("takes", takes), ("feature_names", feature_names)):
        if not values or not all(isinstance(x, str) and x for x in values) \
                or len(set(values)) != len(values):
            raise fm.fail(key, "a list of distinct, non-empty names", repr(values)[:60])
    fps = fm.meta_value(meta, "fps", float, lo=_FPS_RANGE[0], hi=_FPS_RANGE[1])
    timings = fm.meta_value(meta, "timings", dict, optional=True, default={})
    for k, v in timings.items():
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise fm.fail(f"timings.{k}", "a number of seconds", repr(v)[:60])

    # ---- graph
    gmeta = fm.meta_value(meta, "graph", dict)
    if version is not None:  # the model's writer wrote its graph too
        gmeta = dict(gmeta, software_version=version)
    graph = check_graph_arrays(gmeta, _part(arrays, "graph."), path, "graph.")
    if abs(graph["fps"] - fps) > 1e-9 * fps:
        raise fm.fail("fps", f"the graph's frame rate ({graph['fps']:g})", repr(fps))
    if tuple(takes) != graph["take_names"]:
        raise fm.fail("takes", f"the graph's takes {list(graph['take_names'])}",
                      repr(takes)[:80])
    found = meta.get("gestures_found")
    if found is not None:
        if not isinstance(found, dict) or set(found) != set(takes) or not all(
                isinstance(v, int) and not isinstance(v, bool) and v >= 0
                for v in found.values()):
            raise fm.fail("gestures_found", "a count of gestures (a whole number >= 0) for "
                          "each take", repr(found)[:60])
    F = int(graph["take_offsets"][-1])
    E = int(graph["edge_src"].shape[0])
    J = len(graph["names"])

    # ---- motion codes
    f = ArchiveFields(path, _part(arrays, "codes."), "codes.")
    _params(f, MotionCodes, {})
    names = f.array("joint_names", "str", (None,), what="joint names")
    if tuple(str(n) for n in names) != graph["names"]:
        raise f.fail("joint_names", "the graph skeleton's joint names", repr(names[:4].tolist()))
    D = 6 * J
    f.array("feature_mean", "float", (D,))
    f.array("feature_scale", "float", (D,), lo=1e-300, what="positive scales")
    f.array("pca_mean", "float", (D,))
    comp = f.array("components", "float", (None, D), what="principal components")
    C = comp.shape[0]
    if C == 0:
        raise f.fail("components", "at least one component", "none")
    if f.has("explained_variance_ratio"):
        f.array("explained_variance_ratio", "float", (C,), lo=0.0, hi=1.0 + 1e-9)
    centers = f.array("cluster_centers", "float", (None, C), what="code centres")
    if centers.shape[0] == 0:
        raise f.fail("cluster_centers", "at least one code", "none")
    if f.has("labels"):
        f.array("labels", "int", (F,), lo=0, hi=centers.shape[0] - 1, what="codes of frames")
    if f.has("velocity_time_s"):
        f.array("velocity_time_s", "float", (), lo=0.0, finite=False)

    # ---- quantizer
    f = ArchiveFields(path, _part(arrays, "quant."), "quant.")
    _params(f, MIQuantizer, {"min_shift": int})
    qnames = f.array("names", "str", (None,), what="feature names")
    Dq = qnames.shape[0]
    if [str(n) for n in qnames] != list(feature_names):
        raise fm.fail("feature_names", "the quantizer's feature names", repr(feature_names)[:80])
    counts = f.array("thresholds_count", "int", (Dq,), lo=0, hi=64, what="thresholds per "
                     "dimension")
    flat = f.array("thresholds_flat", "float", (int(counts.sum()),), what="thresholds")
    for d, th in enumerate(np.split(flat, np.cumsum(counts)[:-1])):
        if np.any(np.diff(th) <= 0):
            raise f.fail("thresholds_flat", f"increasing thresholds of dimension {d} "
                         f"({qnames[d]})", repr(th.tolist()))
    selected = f.array("selected", "int", (None,), lo=0, hi=Dq - 1, what="selected dimensions")
    if selected.size == 0 or len(set(selected.tolist())) != selected.size:
        raise f.fail("selected", "distinct dimensions, at least one", repr(selected.tolist()))
    f.array("mi", "float", (Dq,), lo=0.0, what="mutual information (bits)")
    for name in ("constant",):
        if f.has(name):
            f.array(name, "bool", (Dq,))
    for name in ("chance_mean", "chance_p95"):
        if f.has(name):
            _finite_or_nan(f, name, (Dq,))
    for name, shape in (("code_entropy", ()), ("joint", (3,)), ("pair_mi", ()),
                        ("pair_chance_mean", ())):
        if f.has(name):
            _finite_or_nan(f, name, shape)
    if f.has("pair"):
        f.array("pair", "int", (2,), lo=-1, hi=Dq - 1, what="the pitch + intensity pair")
    if f.has("selection"):
        sel = f.array("selection", "str", ())
        if str(sel) not in _SELECTIONS:
            raise f.fail("selection", f"one of {', '.join(_SELECTIONS)}", repr(str(sel)))
    n_f = int(np.prod(counts[selected] + 1))

    # ---- value function
    f = ArchiveFields(path, _part(arrays, "value."), "value.")
    V0_base = f.array("V0_base", "float", (E, n_f), lo=-1.0, hi=1.0, what="the value table "
                      f"V0 before feedback ({E} edges x {n_f} feature combinations)")
    V0 = f.array("V0", "float", (E, n_f), lo=-1.0, hi=1.0,
                 what=f"the value table V0 ({E} edges x {n_f} feature combinations)")
    f.array("V", "float", (E, n_f), lo=-_MAX_VALUE, hi=_MAX_VALUE,
            what=f"the solved values V* ({E} edges x {n_f} feature combinations)")
    P = f.array("P", "float", (n_f, n_f), lo=0.0, hi=1.0 + 1e-9,
                what="feature transition probabilities")
    rows = P.sum(axis=1)
    if not np.all(np.abs(rows - 1.0) <= 1e-6):
        r = int(np.argmax(np.abs(rows - 1.0)))
        raise f.fail("P", "rows that sum to 1 (probabilities)", f"row {r} sums to {rows[r]:.6g}")
    f.array("sigma", "float", (), lo=1e-300, what="a positive sigma")
    f.array("sweeps", "int", (), lo=0, what="a sweep count")
    f.array("train_index", "int", (F,), lo=0, hi=n_f - 1,
            what="feature combination of every training frame")

    # ---- refinement history: labelled motion (version 2) or edge labels (version 1)
    if any(k.startswith("refine.") for k in arrays):
        f = ArchiveFields(path, _part(arrays, "refine."), "refine.")
        label = f.array("label", "int", (None,), lo=0, hi=len(LABELS) - 1,
                        what="refinement labels")
        H = label.shape[0]
        f.array("id", "str", (H,))
        f.array("source", "str", (H,))
        f.array("scope", "int", (H,), lo=0, hi=1, what="refinement scopes")
        f.array("combination", "int", (H,), lo=0, hi=n_f - 1,
                what="refinement feature combinations")
        f.array("edge", "int", (H,), lo=-1, hi=E - 1, what="refinement edges")
        f.array("time", "float", (H,))
        active = f.array("active", "bool", (H,))
        ptr = f.array("frame_ptr", "int", (H + 1,), lo=0, what="frame offsets")
        if ptr[0] != 0 or np.any(np.diff(ptr) < 0):
            raise f.fail("frame_ptr", "increasing offsets from 0", "a decreasing one")
        n = int(ptr[-1])
        f.array("frames", "int", (n,), lo=0, hi=F - 1, what="refinement frames")
        f.array("weights", "float", (n,), lo=0.0, hi=1.0, what="refinement frame weights")
    else:
        f = ArchiveFields(path, _part(arrays, "feedback."), "feedback.")
        edge = f.array("edge", "int", (None,), lo=0, hi=E - 1, what="feedback edges")
        H = edge.shape[0]
        f.array("combination", "int", (H,), lo=0, hi=n_f - 1,
                what="feedback feature combinations")
        f.array("label", "int", (H,), lo=0, hi=len(LABELS) - 1, what="feedback labels")
        active = f.array("active", "bool", (H,))
    fvf = ArchiveFields(path, _part(arrays, "value."), "value.")
    if fvf.has("forbid"):
        fvf.array("forbid", "bool", (E, n_f))
    if not active.any() and not np.array_equal(V0, V0_base):
        # without active feedback the refined table is the trained one (how active feedback
        # changes it depends on the refinement rule, ValueFunction.apply)
        fv = ArchiveFields(path, {}, "value.")
        raise fv.fail("V0", "V0_base (no feedback is active)",
                      f"{int(np.sum(V0 != V0_base))} entries that differ")
    fv = ArchiveFields(path, _part(arrays, "value."), "value.")
    if fv.has("edge_codes"):
        fv.array("edge_codes", "float", (E, None), lo=0.0, what="motion-code shares of edges")

    # ---- gestures (optional, all or nothing)
    has_gest = any(k.startswith("gest.") for k in arrays)
    has_trig = any(k.startswith("trig.") for k in arrays)
    if has_gest != has_trig:
        missing = "trig" if has_gest else "gest"
        raise fm.fail(f"{missing}.*", "the nod trigger and the nod clips together",
                      "only one of them")
    if has_gest:
        f = ArchiveFields(path, _part(arrays, "gest."), "gest.")
        joints = f.array("joints", "int", (None,), lo=0, hi=J - 1, what="gesture joints")
        G = joints.shape[0]
        if G == 0 or len(set(joints.tolist())) != G:
            raise f.fail("joints", "distinct joints, at least one", repr(joints.tolist()))
        clips = f.array("clips", "float", (None, None, G, 4), what="gesture clips")
        n, L = clips.shape[:2]
        f.array("lengths", "int", (n,), lo=1, hi=max(L, 1), what="clip lengths")
        if clips.size:
            norm = np.einsum("...k,...k->...", clips, clips)
            if not np.all(np.abs(norm - 1.0) <= 1e-6):
                raise f.fail("clips", "unit quaternions", "other values")
        kind_codes = None
        if f.has("kinds"):
            kind_codes = f.array("kinds", "int", (n,), lo=0, hi=len(GESTURE_KINDS) - 1,
                                 what="gesture kinds")
        trig = _part(arrays, "trig.")
        if any("." in k for k in trig):  # format 2: one trigger per kind, trig.KIND.NAME
            by_kind: dict[str, dict[str, np.ndarray]] = {}
            for key, v in trig.items():
                kind, _, rest = key.partition(".")
                if kind not in GESTURE_KINDS or not rest:
                    raise ArchiveFields(path, trig, "trig.").fail(
                        key, f"KIND.NAME with a kind in {', '.join(GESTURE_KINDS)}", "other")
                by_kind.setdefault(kind, {})[rest] = v
        else:  # format 1: the nod trigger alone
            by_kind = {"nod": trig}
        if kind_codes is not None:
            lacking = sorted({GESTURE_KINDS[int(c)] for c in kind_codes} - set(by_kind))
            if lacking:
                raise f.fail("kinds", "a trigger for every kind of clip",
                             f"clips of {', '.join(lacking)} without one")
        for kind, part in by_kind.items():
            prefix = "trig." if part is trig else f"trig.{kind}."
            _check_trigger(ArchiveFields(path, part, prefix), Dq, fps)
    return graph


def _check_trigger(f: ArchiveFields, Dq: int, fps: float) -> None:
    """One gesture trigger's arrays (:class:`kinesics.learn.gestures.NodTrigger`)."""
    left = f.array("tree_left", "int", (None,), lo=-1, what="tree children")
    nt = left.shape[0]
    if nt == 0:
        raise f.fail("tree_left", "a tree of at least one node", "none")
    right = f.array("tree_right", "int", (nt,), lo=-1, hi=nt - 1, what="tree children")
    feat = f.array("tree_feature", "int", (nt,), lo=-2, hi=Dq - 1, what="tree features")
    f.array("tree_threshold", "float", (nt,), what="tree thresholds")
    f.array("tree_value", "float", (nt,), lo=0.0, hi=1.0, what="tree probabilities")
    if f.has("tree_depth"):
        f.array("tree_depth", "int", (), lo=0, hi=64, what="a tree depth")
    inner = left >= 0
    ids = np.arange(nt)
    if np.any(inner != (right >= 0)) or np.any(left[inner] <= ids[inner]) \
            or np.any(right[inner] <= ids[inner]) or np.any(left[inner] >= nt) \
            or np.any(feat[inner] < 0):
        raise f.fail("tree_left", "a decision tree (children after their parent, a "
                     "feature at every split)", "other links")
    never = f.has("never_fires") and bool(
        f.array("never_fires", "bool", (), what="whether the trigger never fires"))
    if never and f.has("threshold"):
        raise f.fail("threshold", "no firing threshold for a trigger that never fires",
                     "one")
    if not never:
        f.array("threshold", "float", (), lo=0.0, hi=1.0, what="a probability threshold")
    f.array("refractory_frames", "int", (), lo=0, hi=10**7, what="frames")
    tfps = f.array("fps", "float", (), lo=_FPS_RANGE[0], hi=_FPS_RANGE[1], what="a rate")
    if abs(float(tfps) - fps) > 1e-9 * fps:
        raise f.fail("fps", f"the model's frame rate ({fps:g})", repr(float(tfps)))
    if f.has("train_f1"):
        _finite_or_nan(f, "train_f1", ())


def _part(arrays: dict[str, np.ndarray], prefix: str) -> dict[str, np.ndarray]:
    return {k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)}


def _finite_or_nan(f: ArchiveFields, name: str, shape: tuple) -> np.ndarray:
    a = f.array(name, "float", shape, finite=False)
    if np.any(np.isinf(a)):
        raise f.fail(name, "finite numbers (or NaN where not measured)", "an infinity")
    return a


def _params(f: ArchiveFields, cls: type, renamed: dict[str, type]) -> dict[str, Any]:
    """The component's ``params`` header: a 0-d JSON object of format 1 whose keys are
    parameters of ``cls`` (or old names in ``renamed``) with values of their annotated types."""
    a = f.array("params", "str", ())
    try:
        params = json.loads(str(a), parse_constant=_no_constant)
    except (ValueError, RecursionError) as exc:
        raise f.fail("params", "a JSON object of parameters", f"text that is not JSON ({exc})"
                     ) from None
    if not isinstance(params, dict):
        raise f.fail("params", "a JSON object of parameters", type(params).__name__)
    if params.get("format") != 1:
        raise f.fail("params.format", "format 1", repr(params.get("format")))
    sig = inspect.signature(cls.__init__)
    try:
        hints = typing.get_type_hints(cls.__init__)
    except (NameError, TypeError):  # pragma: no cover - unresolvable annotations
        hints = {}
    for k, v in params.items():
        if k == "format":
            continue
        if k not in sig.parameters and k not in renamed:
            raise f.fail(f"params.{k}", f"a parameter of {cls.__name__} "
                         f"({', '.join(p for p in sig.parameters if p != 'self')})", repr(k))
        hint = renamed.get(k, hints.get(k, Any))
        problem = type_problem(v, hint)
        if problem is not None:
            raise f.fail(f"params.{k}", problem, repr(v)[:60])
    return params


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not JSON")
