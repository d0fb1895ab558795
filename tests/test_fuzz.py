"""Fuzzing what users feed in (hypothesis; derandomized, so seeded; a bounded budget of examples,
about 20 s in all): the BVH reader, the model and graph loaders, the refine CSV reader and the
command line's numeric ranges.

Every property: only a KinesicsError escapes; on an error no output file appears and the
previous output file is untouched; and what the checks let through really works (a model or
graph file that passes its checks loads, a value inside an option's range is accepted).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinesics.cli import build_parser, main
from kinesics.errors import KinesicsError, ModelFileError
from kinesics.fileio import load_archive, save_archive

TINY = (Path(__file__).parent / "motion" / "data" / "tiny.bvh").read_text()

FUZZ = settings(derandomize=True, database=None, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                       HealthCheck.data_too_large])


def fuzz(n: int) -> settings:
    """The suite's settings with a budget of ``n`` examples."""
    return settings(FUZZ, max_examples=n)

#: Pieces of BVH that make interesting damage when dropped in anywhere.
TOKENS = ["{", "}", "JOINT x", "ROOT", "End Site", "OFFSET", "OFFSET 1 2", "CHANNELS 7",
          "CHANNELS 3 Xrotation", "Zposition", "MOTION", "Frames: 0", "Frames: -1",
          "Frame Time: 0", "Frame Time: 1e-320", "nan", "inf", "-1e308", "1e308", "1e9", "0",
          "\n", "\r", "\t", "\x00", "é", " ", "HIERARCHY", "Frames: 99999999"]


def _mutate_text(text: str, edits: list[tuple[int, int, str]]) -> str:
    for pos, cut, piece in edits:
        i = pos % (len(text) + 1)
        text = text[:i] + piece + text[i + cut:]
    return text


@fuzz(250)
@given(st.lists(st.tuples(st.integers(0, 2000), st.integers(0, 12),
                          st.sampled_from(TOKENS) | st.text(max_size=4)), min_size=1,
                max_size=4))
def test_bvh_reader_raises_only_bvh_errors(edits):
    from kinesics.motion.bvh import parse_bvh

    text = _mutate_text(TINY, edits)
    try:
        m = parse_bvh(text, "fuzz.bvh")
    except KinesicsError as exc:
        assert str(exc).startswith("fuzz.bvh")  # the message names the file
        return
    assert np.all(np.isfinite(m.rotations)) and m.fps > 0


@pytest.fixture(scope="module")
def work():
    with tempfile.TemporaryDirectory() as d:
        yield Path(d)


@contextlib.contextmanager
def _quiet():
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        yield


@fuzz(40)
@given(st.lists(st.tuples(st.integers(0, 2000), st.integers(0, 12), st.sampled_from(TOKENS)),
                min_size=1, max_size=3))
def test_bvh_convert_leaves_the_previous_output_alone(work, edits):
    src, out = work / "in.bvh", work / "out.bvh"
    src.write_text(_mutate_text(TINY, edits))
    out.write_text("previous output")
    with _quiet():
        rc = main(["bvh", "convert", str(src), "--out", str(out)])
    assert rc in (0, 2)
    if rc == 2:
        assert out.read_text() == "previous output"
    assert sorted(os.listdir(work)) == ["in.bvh", "out.bvh"]


# ---------------------------------------------------------------------------- model files


@pytest.fixture(scope="module")
def model_bytes(interest_model):
    return Path(interest_model[1]).read_bytes()


def _load_model(path: Path):
    from kinesics.model import MODEL_KIND, MODEL_VERSION, ListenerModel, TrainSettings
    from kinesics.modelcheck import check_model_archive

    meta, arrays, _ = load_archive(path, MODEL_KIND, (MODEL_VERSION,))
    check_model_archive(path, meta, arrays, TrainSettings)
    return ListenerModel.load(path)  # what passed the checks must load


@fuzz(60)
@given(st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), min_size=1, max_size=8),
       st.floats(0.0, 1.0))
def test_damaged_model_bytes_raise_only_model_file_errors(work, model_bytes, flips, keep):
    data = bytearray(model_bytes[: max(1, int(len(model_bytes) * (0.5 + keep / 2)))])
    for where, value in flips:
        data[int(where * (len(data) - 1))] = value
    path = work / "m.kin"
    path.write_bytes(bytes(data))
    try:
        _load_model(path)
    except ModelFileError as exc:
        assert str(exc).startswith(str(path))


def _junk_array(draw) -> np.ndarray:
    kind = draw(st.sampled_from(["float", "int", "bool", "str", "uint8"]))
    shape = tuple(draw(st.lists(st.integers(0, 4), max_size=3)))
    n = math.prod(shape)
    if kind == "float":
        vals = draw(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64),
                             min_size=n, max_size=n))
        return np.array(vals, dtype=float).reshape(shape)
    if kind == "int":
        vals = draw(st.lists(st.integers(-2**40, 2**40), min_size=n, max_size=n))
        return np.array(vals, dtype=np.int64).reshape(shape)
    if kind == "bool":
        return np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)),
                        dtype=bool).reshape(shape)
    if kind == "uint8":
        return np.array(draw(st.lists(st.integers(0, 255), min_size=n, max_size=n)),
                        dtype=np.uint8).reshape(shape)
    return np.array(draw(st.lists(st.text(max_size=6), min_size=n, max_size=n)),
                    dtype=str).reshape(shape)


JSON = st.recursive(st.none() | st.booleans() | st.integers(-10**6, 10**6)
                    | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=8),
                    lambda inner: st.lists(inner, max_size=3)
                    | st.dictionaries(st.text(max_size=6), inner, max_size=3), max_leaves=8)


@st.composite
def archive_edits(draw, keys: list[str], meta_keys: list[tuple[str, ...]]):
    edits = []
    for _ in range(draw(st.integers(1, 3))):
        what = draw(st.sampled_from(["replace", "delete", "scale", "meta"]))
        if what == "meta":
            edits.append(("meta", draw(st.sampled_from(meta_keys)), draw(JSON)))
        else:
            key = draw(st.sampled_from(keys))
            edits.append((what, key, _junk_array(draw) if what == "replace" else
                          draw(st.sampled_from([-1.0, 0.0, 1.5, 1e300, np.nan]))))
    return edits


def _apply(meta: dict, arrays: dict, edits) -> tuple[dict, dict]:
    meta = json.loads(json.dumps(meta))
    arrays = dict(arrays)
    for what, key, value in edits:
        if what == "meta":
            d = meta
            for k in key[:-1]:
                d = d.setdefault(k, {}) if isinstance(d, dict) else {}
            if isinstance(d, dict):
                d[key[-1]] = value
        elif what == "delete":
            arrays.pop(key, None)
        elif what == "replace":
            arrays[key] = value
        elif key in arrays and arrays[key].dtype.kind in "fiu":
            with np.errstate(all="ignore"):
                arrays[key] = (arrays[key] * value).astype(arrays[key].dtype)
    return meta, arrays


def _meta_keys(meta: dict, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = []
    for k, v in meta.items():
        out.append(prefix + (k,))
        if isinstance(v, dict) and len(prefix) < 2:
            out += _meta_keys(v, prefix + (k,))
    return out


@pytest.fixture(scope="module")
def model_parts(interest_model):
    from kinesics.model import MODEL_VERSION

    meta, arrays, _ = load_archive(interest_model[1], "model", (MODEL_VERSION,))
    return meta, arrays


@fuzz(80)
@given(data=st.data())
def test_structured_model_damage_is_caught_by_the_checks(work, model_parts, data):
    meta, arrays = model_parts
    edits = data.draw(archive_edits(sorted(arrays), sorted(_meta_keys(meta))))
    m, a = _apply(meta, arrays, edits)
    path = work / "s.kin"
    from kinesics.model import MODEL_VERSION

    save_archive(path, "model", MODEL_VERSION, m, a)
    try:
        _load_model(path)
    except ModelFileError as exc:
        assert str(exc).startswith(str(path)), exc


# ---------------------------------------------------------------------------- graph files


@pytest.fixture(scope="module")
def graph_parts(tmp_path_factory):
    from kinesics.graph import build_graph
    from tests.graph.synthetic import sine_take

    path = tmp_path_factory.mktemp("fuzzgraph") / "g.kgraph"
    build_graph([sine_take(20.0, seed=0), sine_take(20.0, seed=1)]).save(path)
    meta, arrays, _ = load_archive(path, "graph", (1,))
    return path.read_bytes(), meta, arrays


@fuzz(80)
@given(data=st.data())
def test_graph_damage_raises_only_model_file_errors(work, graph_parts, data):
    from kinesics.graph import MotionGraph, random_walk

    raw, meta, arrays = graph_parts
    path = work / "g.kgraph"
    if data.draw(st.booleans()):
        edits = data.draw(archive_edits(sorted(arrays), sorted(_meta_keys(meta))))
        save_archive(path, "graph", 1, *_apply(meta, arrays, edits))
    else:
        b = bytearray(raw)
        for _ in range(data.draw(st.integers(1, 6))):
            b[data.draw(st.integers(0, len(b) - 1))] = data.draw(st.integers(0, 255))
        path.write_bytes(bytes(b))
    try:
        g = MotionGraph.load(path)
    except ModelFileError as exc:
        assert str(exc).startswith(str(path)), exc
        return
    random_walk(g, 200, seed=1)  # a graph that loads can be walked


# ---------------------------------------------------------------------------- refine CSV

CSV_PIECES = ["edge,combination,label\n", "0,0,good\n", "1,2,bad\n", "3,0,very_bad\n", ",,\n",
              "\"", "\"\"", "x" * 140_000, "\xff", "\x00", "\r\n", "9999999,0,good\n", "-1,0,bad\n",
              "0,0\n", "0,0,good,extra\n", "edge;combination;label\n", "\ufeff", "nan,0,good\n"]


@fuzz(150)
@given(st.lists(st.sampled_from(CSV_PIECES) | st.text(max_size=6), min_size=0, max_size=6),
       st.booleans())
def test_feedback_csv_reader_raises_only_errors_with_file_and_line(work, pieces, latin):
    from kinesics.cli.model import read_feedback

    path = work / "fb.csv"
    text = "".join(pieces)
    path.write_bytes(text.encode("latin-1", "replace") if latin else text.encode())
    try:
        items = read_feedback(str(path), edges=10, combinations=4)
    except KinesicsError as exc:
        assert str(exc).startswith(f"{path}:"), exc  # FILE:LINE: ...
        return
    assert all(0 <= it[0] < 10 and 0 <= it[1] < 4 for it in items)


@fuzz(12)
@given(st.lists(st.sampled_from(CSV_PIECES[:6] + CSV_PIECES[10:]), min_size=1, max_size=4))
def test_refine_leaves_the_previous_model_alone(work, interest_model, pieces):
    fb, out = work / "fb2.csv", work / "new.kin"
    fb.write_text("".join(pieces), encoding="utf-8", errors="replace")
    out.write_bytes(b"previous model")
    with _quiet():
        rc = main(["refine", str(interest_model[1]), str(fb), "--out", str(out)])
    assert rc in (0, 2)
    if rc == 2:
        assert out.read_bytes() == b"previous model"
    assert not [n for n in os.listdir(work) if n.endswith(".tmp")]


# ---------------------------------------------------------------------------- CLI ranges


def _number_options() -> list[tuple[str, str, tuple]]:
    """Every numeric option of every command: (command path, option, its range)."""
    out = []

    def walk(parser, path):
        for action in parser._actions:
            rng = getattr(action.type, "range", None)
            if rng is not None and action.option_strings:
                out.append((path, action.option_strings[0], rng))
            if hasattr(action, "choices") and isinstance(action.choices, dict):
                for name, sub in action.choices.items():
                    walk(sub, path + (name,))

    walk(build_parser(), ())
    return out


OPTIONS = _number_options()


def test_every_numeric_option_has_a_range():
    import argparse

    untyped = []

    def walk(parser, path):
        for action in parser._actions:
            if action.type in (int, float):
                untyped.append((path, action.option_strings))
            if isinstance(getattr(action, "choices", None), dict):
                for name, sub in action.choices.items():
                    walk(sub, path + (name,))

    walk(build_parser(), ())
    assert not untyped, f"numeric options without a range: {untyped}"
    assert len(OPTIONS) >= 40 and isinstance(build_parser(), argparse.ArgumentParser)


@fuzz(300)
@given(st.sampled_from(OPTIONS), st.floats(allow_nan=True, allow_infinity=True)
       | st.integers(-2**40, 2**40) | st.sampled_from(["", "x", "1e", "--", "0x10"]))
def test_option_ranges_are_what_the_parser_enforces(option, value):
    path, flag, (kind, lo, hi, lo_open, hi_open) = option
    parser = build_parser()
    sub = parser
    for name in path:
        sub = next(a for a in sub._actions if isinstance(getattr(a, "choices", None), dict)
                   ).choices[name]
    action = next(a for a in sub._actions if flag in a.option_strings)
    text = str(value)
    try:
        v = kind(text)
        ok = not (kind is float and not math.isfinite(v))
        ok = ok and not (lo is not None and (v <= lo if lo_open else v < lo))
        ok = ok and not (hi is not None and (v >= hi if hi_open else v > hi))
    except ValueError:
        ok = False
    import argparse

    if ok:
        assert action.type(text) == kind(text)
    else:
        with pytest.raises(argparse.ArgumentTypeError, match=r"expected .*got"):
            action.type(text)


def test_archives_with_odd_members_are_refused(work):
    path = work / "odd.kin"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("__header__.npy", b"junk")
        zf.writestr("readme.txt", b"hello")
    with pytest.raises(ModelFileError, match=str(path)):
        load_archive(path, "model", (1,))
