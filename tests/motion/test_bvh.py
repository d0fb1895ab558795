"""BVH reading and writing: round trips (shared files, random motions), errors, text quirks, CLI."""

from __future__ import annotations

import contextlib
import json
import os
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kinesics.motion.bvh as bvh_mod
from kinesics.cli import main
from kinesics.errors import BVHError, KinesicsError
from kinesics.motion import Motion, Skeleton, quat
from kinesics.motion.bvh import BVHWarning, format_bvh, parse_bvh, read_bvh, write_bvh
from kinesics.motion.skeleton import POSITION_CHANNELS, ROTATION_CHANNELS

DATA = Path(__file__).parent / "data"
TINY = DATA / "tiny.bvh"
TINY_TEXT = TINY.read_text()


def numeric_block(text: str) -> tuple[np.ndarray, list[str]]:
    """Independent reading of a BVH text: the frame rows and the flat channel-name list."""
    text = text.replace("\r\n", "\n")
    head, motion = text.split("MOTION", 1)
    names = []
    for line in head.splitlines():
        toks = line.split()
        if toks and toks[0] == "CHANNELS":
            names += toks[2:]
    k = motion.index("Frame Time")
    block = motion[motion.index("\n", k) + 1:]
    n_rows = sum(1 for ln in block.split("\n") if ln.strip())
    return np.array(block.split(), dtype=float).reshape(n_rows, len(names)), names


# ------------------------------------------------------------------ the tiny file
def test_tiny_file_is_read_faithfully() -> None:
    m = read_bvh(TINY)
    sk = m.skeleton
    assert m.n_frames == 3 and m.fps == 2.0
    assert sk.channels[2] == ("Zrotation", "Yrotation", "Xrotation")
    assert sk.channels[3] == ("Xrotation",)
    np.testing.assert_array_equal(sk.parents, [-1, 0, 1, 0])
    np.testing.assert_array_equal(sk.offsets, [[0, 1, 0], [0, 2, 0], [1, 0, 0], [0, -1, 0]])
    np.testing.assert_array_equal(sk.end_site_parents, [2, 3])
    np.testing.assert_array_equal(sk.end_site_offsets, [[0.5, 0, 0], [0, 0, 1]])
    # root: channels added to OFFSET; chest: channels are the translation
    np.testing.assert_array_equal(m.root_pos, [[10, 1, 5]] * 3)
    np.testing.assert_array_equal(m.translations[:, 1], [[0, 2, 0], [0, 2, 0], [0, 2.5, 0]])
    # joints without position channels hold their offset
    np.testing.assert_array_equal(m.translations[:, 2], [[1, 0, 0]] * 3)


def test_tiny_round_trip_reproduces_text_values_and_skeleton() -> None:
    m = read_bvh(TINY)
    text = format_bvh(m)
    a, names_a = numeric_block(TINY_TEXT)
    b, names_b = numeric_block(text)
    assert names_a == names_b
    np.testing.assert_allclose(b, a, atol=1e-9)
    m2 = parse_bvh(text)
    assert m2.skeleton.equals(m.skeleton) and m2.fps == m.fps
    assert "Frame Time: 0.5\n" in text
    # idempotent: writing what was read back gives the same text
    assert format_bvh(m2) == text


def test_values_match_pythons_float_parsing() -> None:
    row0 = "10.0 0.0 5.0 0.0 0.0 0.0 0.0 2.0 0.0 0.0 0.0 0.0 0.0 0.0 0.0 0.0"
    odd = ["0.1", "2.0000000000000004", "-3e-1", "1E2", "+0.7", "-0", "123456.789012345678"]
    text = TINY_TEXT.replace(row0, " ".join(["10.0", "0.0", "5.0", "0", "0", "0"] + odd[:3]
                                            + ["0"] * 7))
    m = parse_bvh(text)
    np.testing.assert_array_equal(m.translations[0, 1], [float(t) for t in odd[:3]])
    text = TINY_TEXT.replace(row0, " ".join(["10.0", "0.0", "5.0", "0", "0", "0"] + odd[3:6]
                                            + ["0"] * 7))
    np.testing.assert_array_equal(parse_bvh(text).translations[0, 1], [100.0, 0.7, 0.0])


# ------------------------------------------------------------------ every shared file
def test_every_shared_bvh_round_trips_channel_for_channel(reactidle: list[Path],
                                                          tmp_path: Path) -> None:
    assert len(reactidle) == 20
    total = 0
    for f in reactidle:
        original = f.read_text()
        m = read_bvh(f)
        total += m.n_frames
        assert m.fps == 1.0 / 0.041667
        sk = m.skeleton
        assert sk.n_joints == 19 and len(sk.end_site_parents) == 7
        # the rule of the brief: root added to OFFSET, the other 6-channel joints absolute
        assert sk.position_absolute[0] is False
        assert all(sk.position_absolute[j] for j in range(1, 19) if sk.has_position_channels(j))
        out = tmp_path / f.name
        write_bvh(m, out)
        written = out.read_text()
        a, names = numeric_block(original)
        b, names_b = numeric_block(written)
        assert names == names_b and a.shape == b.shape == (m.n_frames, 111)
        rot = np.array([n in ROTATION_CHANNELS for n in names])
        assert np.max(np.abs(a[:, rot] - b[:, rot])) <= 1e-5, f.name
        assert np.max(np.abs(a[:, ~rot] - b[:, ~rot])) <= 1e-6, f.name
        # the header's numbers and words are the same too
        h1 = original.split("MOTION")[0].split()
        h2 = written.split("MOTION")[0].split()
        assert len(h1) == len(h2)
        for x, y in zip(h1, h2, strict=True):
            try:
                assert abs(float(x) - float(y)) <= 1e-9
            except ValueError:
                assert x == y
        assert re.search(r"Frame Time:\s*0\.041667\n", written)
    assert total == 60533


# ------------------------------------------------------------------ random motions
def random_motion(rng: np.random.Generator, n_frames: int) -> Motion:
    """A random skeleton (random tree, channel subsets and orders) with random poses."""
    J = int(rng.integers(1, 7))
    parents = [-1] + [int(rng.integers(0, j)) for j in range(1, J)]
    dirs = rng.normal(size=(J, 3))
    offsets = dirs / np.linalg.norm(dirs, axis=1, keepdims=True) * rng.uniform(0.5, 2, (J, 1))
    offsets[0] = [0.0, rng.uniform(0.5, 1.5), 0.0] if rng.random() < 0.5 else 0.0
    channels, absolute = [], []
    for j in range(J):
        n_rot = 3 if j == 0 else int(rng.integers(0, 4))
        rots = [ROTATION_CHANNELS[k] for k in rng.permutation(3)[:n_rot]]
        if j == 0:
            pos = list(POSITION_CHANNELS)
        elif rng.random() < 0.4:
            pos = [POSITION_CHANNELS[k] for k in sorted(rng.permutation(3)[:rng.integers(1, 4)])]
        else:
            pos = []
        if j > 0 and pos:  # animated components clearly away from zero: the mode is decidable
            for c in pos:
                k = POSITION_CHANNELS.index(c)
                offsets[j, k] = rng.choice([-1, 1]) * rng.uniform(0.5, 1.5)
        ch = pos + rots
        if rng.random() < 0.3:  # channels in any order
            ch = [ch[k] for k in rng.permutation(len(ch))]
        channels.append(tuple(ch))
        absolute.append(j > 0 and rng.random() < 0.5 or not np.any(offsets[j]))
    sk = Skeleton(tuple(f"j{j}" for j in range(J)), np.array(parents), offsets, tuple(channels),
                  end_site_parents=np.array([J - 1]), end_site_offsets=rng.normal(size=(1, 3)),
                  position_absolute=tuple(absolute))
    t = np.broadcast_to(offsets, (n_frames, J, 3)).copy()
    r = np.empty((n_frames, J, 4))
    for j in range(J):
        axes = [POSITION_CHANNELS.index(c) for c in channels[j] if c in POSITION_CHANNELS]
        if j == 0:
            t[:, 0, :] = offsets[0] + rng.normal(scale=0.1, size=(n_frames, 3))
        elif axes:
            t[:, j, axes] += rng.normal(scale=0.03, size=(n_frames, len(axes)))
        order = sk.rotation_order(j)
        if len(order) == 3:
            r[:, j] = quat.normalize(rng.normal(size=(n_frames, 4)))
        else:
            q = quat.identity((n_frames,))
            for a in order:
                q = quat.mul(q, quat.axis_quat(a, rng.uniform(-np.pi, np.pi, n_frames)))
            r[:, j] = q
    return Motion(sk, t, r, float(rng.choice([24.0, 30.0, 1 / 0.041667, 120.0, 7.5])))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 12))
def test_random_motions_round_trip(seed: int, n_frames: int) -> None:
    m = random_motion(np.random.default_rng(seed), n_frames)
    text = format_bvh(m)
    m2 = parse_bvh(text)
    assert m2.fps == m.fps
    sk, sk2 = m.skeleton, m2.skeleton
    perm = [sk2.index(n) for n in sk.names]  # the file is written depth first
    for j, p in enumerate(perm):
        if sk.has_position_channels(j):
            assert sk2.position_absolute[p] == sk.position_absolute[j]
    for j, p in enumerate(perm):
        assert sk2.channels[p] == sk.channels[j]
        np.testing.assert_allclose(sk2.offsets[p], sk.offsets[j], atol=1e-6)
        assert np.max(quat.angle_between(m2.rotations[:, p], m.rotations[:, j])) < 1e-7
        np.testing.assert_allclose(m2.translations[:, p], m.translations[:, j], atol=1e-6)
    # global positions agree, joint by joint
    np.testing.assert_allclose(m2.global_positions()[:, perm], m.global_positions(), atol=1e-5)
    np.testing.assert_allclose(m2.end_site_positions(), m.end_site_positions(), atol=1e-5)
    # writing what was read reproduces the text exactly
    assert format_bvh(m2) == format_bvh(parse_bvh(format_bvh(m2)))


def test_frame_time_written_reproduces_fps_exactly() -> None:
    m = read_bvh(TINY)
    for fps in (24.0, 30.0, 1 / 0.041667, 29.97, 1 / 3, 1000.0, 23.976):
        r = m.resample(fps)
        back = parse_bvh(format_bvh(r))
        if fps == 29.97:  # no float x has 1 / x == 29.97: nearest instead
            assert abs(back.fps - fps) <= np.spacing(fps)
        else:
            assert back.fps == fps
    assert "Frame Time: 0.041667\n" in format_bvh(m.resample(1 / 0.041667))


def test_euler_reference_reproduces_angles_outside_the_principal_range() -> None:
    text = TINY_TEXT.replace(
        "10.0 0.0 5.0 0.0 0.0 0.0 0.0 2.0 0.0 0.0 0.0 0.0 0.0 0.0 0.0 0.0",
        "10.0 0.0 5.0 200.0 120.0 -270.0 0.0 2.0 0.0 0.0 0.0 0.0 370.0 100.0 -190.0 400.0")
    m = parse_bvh(text)
    a, _ = numeric_block(text)
    b, _ = numeric_block(format_bvh(m))
    np.testing.assert_allclose(b[0], a[0], atol=1e-6)
    np.testing.assert_allclose(quat.angle_between(parse_bvh(format_bvh(m)).rotations,
                                                  m.rotations), 0.0, atol=1e-7)


def test_write_reorders_a_non_depth_first_skeleton_consistently() -> None:
    sk = Skeleton(("root", "a", "b", "a_child"), np.array([-1, 0, 0, 1]),
                  np.array([[0, 0, 0], [1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0]]),
                  (POSITION_CHANNELS + ("Zrotation", "Xrotation", "Yrotation"),
                   ("Xrotation", "Yrotation", "Zrotation"), ("Yrotation",), ("Zrotation",)))
    rng = np.random.default_rng(1)
    r = np.stack([quat.normalize(rng.normal(size=(4, 4))),
                  quat.normalize(rng.normal(size=(4, 4))),
                  quat.axis_quat("Y", rng.uniform(-3, 3, 4)),
                  quat.axis_quat("Z", rng.uniform(-3, 3, 4))], axis=1)
    m = Motion.from_root(sk, rng.normal(size=(4, 3)), r, 30.0)
    m2 = parse_bvh(format_bvh(m, precision=9))
    assert m2.skeleton.names == ("root", "a", "a_child", "b")
    np.testing.assert_allclose(m2.global_positions()[:, [0, 1, 3, 2]], m.global_positions(),
                               atol=1e-7)


def test_precision_controls_decimals() -> None:
    m = read_bvh(TINY)
    assert "10.000 0.000 5.000" in format_bvh(m, precision=3)
    with pytest.raises(BVHError, match="precision"):
        format_bvh(m, precision=-1)


def test_zero_frames_round_trip() -> None:
    text = TINY_TEXT.split("MOTION")[0] + "MOTION\nFrames: 0\nFrame Time: 0.25\n"
    m = parse_bvh(text)
    assert m.n_frames == 0 and m.fps == 4.0
    assert parse_bvh(format_bvh(m)).skeleton.equals(m.skeleton)


# ------------------------------------------------------------------ text quirks
def test_crlf_tabs_blank_lines_trailing_spaces_and_cr_only() -> None:
    ref = read_bvh(TINY)
    variants = {
        "crlf": TINY_TEXT.replace("\n", "\r\n"),
        "cr": TINY_TEXT.replace("\n", "\r"),
        "spaces": TINY_TEXT.replace("\t", "    "),
        "mixed": "\n\n" + TINY_TEXT.replace("\t", " \t ").replace("\n", "  \t\n\n"),
        "tabs_in_rows": TINY_TEXT.replace("0.0 2.0 0.0", "0.0\t2.0\t\t0.0"),
        "bom": "\ufeff" + TINY_TEXT,
        "no_final_newline": TINY_TEXT.rstrip("\n"),
        "brace_same_line": TINY_TEXT.replace("JOINT leg\n\t{", "JOINT leg {")
                                    .replace("End Site\n\t\t\t{", "End Site {"),
    }
    for name, text in variants.items():
        m = parse_bvh(text, name)
        assert m.skeleton.equals(ref.skeleton), name
        np.testing.assert_array_equal(m.rotations, ref.rotations, err_msg=name)
        np.testing.assert_array_equal(m.translations, ref.translations, err_msg=name)


def test_crlf_file_on_disk(tmp_path: Path) -> None:
    p = tmp_path / "crlf.bvh"
    p.write_bytes(TINY_TEXT.replace("\n", "\r\n").encode())
    np.testing.assert_array_equal(read_bvh(p).rotations, read_bvh(TINY).rotations)


def test_joint_names_with_spaces_survive() -> None:
    text = TINY_TEXT.replace("JOINT leg", "JOINT Left Leg")
    m = parse_bvh(text)
    assert m.skeleton.names[3] == "Left Leg"
    assert parse_bvh(format_bvh(m)).skeleton.names[3] == "Left Leg"


# ------------------------------------------------------------------ errors
ROW1 = "10.0 0.0 5.0 0.0 0.0 90.0 0.0 2.0 0.0 0.0 0.0 90.0 0.0 90.0 0.0 90.0"
ERRORS = {
    # name: (text, line, regex)
    "empty file": ("", 1, "empty file"),
    "only blanks": ("\n  \n\t\n", 1, "empty file"),
    "missing HIERARCHY": (TINY_TEXT.replace("HIERARCHY\n", ""), 1, "missing HIERARCHY"),
    "starts with MOTION": ("MOTION\nFrames: 0\n", 1, "missing HIERARCHY"),
    "missing MOTION": (TINY_TEXT.split("MOTION")[0], 29, "missing MOTION"),
    "extra closing brace": (TINY_TEXT.replace("}\nMOTION", "}\n}\nMOTION"), 30,
                            "unbalanced braces.*closes nothing"),
    "missing closing brace": (TINY_TEXT.replace("\t}\n}\nMOTION", "\t}\nMOTION"), 29,
                              "unbalanced braces.*'hips' opened at line 2"),
    "unclosed at end of file": (TINY_TEXT.split("MOTION")[0].rstrip("}\n"), 27,
                                "unbalanced braces"),
    "unknown channel": (TINY_TEXT.replace("CHANNELS 1 Xrotation", "CHANNELS 1 Xrotaton"), 23,
                        "unknown channel name 'Xrotaton'"),
    "CHANNELS count too big": (TINY_TEXT.replace("CHANNELS 3 Zrot", "CHANNELS 4 Zrot"), 13,
                               "CHANNELS says 4 channels but lists 3"),
    "CHANNELS count too small": (TINY_TEXT.replace("CHANNELS 3 Zrot", "CHANNELS 2 Zrot"), 13,
                                 "CHANNELS says 2 channels but lists 3"),
    "CHANNELS count not a number": (TINY_TEXT.replace("CHANNELS 3 Zrot", "CHANNELS x Zrot"), 13,
                                    "channel count"),
    "row too short": (TINY_TEXT.replace(ROW1, ROW1.rsplit(" ", 1)[0]), 34,
                      "frame row has 15 values, expected 16"),
    "row too long": (TINY_TEXT.replace(ROW1, ROW1 + " 1.0"), 34,
                     "frame row has 17 values, expected 16"),
    "fewer rows than Frames": (TINY_TEXT.replace("Frames: 3", "Frames: 5"), 35,
                               "truncated: found 3 frame rows, expected 5"),
    "cut in the last row": (TINY_TEXT[:-20], 35, "truncated: the last frame row has 11 of 16"),
    "no rows at all": (TINY_TEXT.split("10.0 0.0 5.0")[0], 32,
                       "truncated: found 0 frame rows, expected 3"),
    "non-numeric value": (TINY_TEXT.replace(ROW1, ROW1.replace("90.0", "abc", 1)), 34,
                          "value 6 .*expected a number, found 'abc'"),
    "NaN value": (TINY_TEXT.replace(ROW1, ROW1.replace("90.0", "nan", 1)), 34,
                  "expected a finite number, found 'nan'"),
    "infinite value": (TINY_TEXT.replace(ROW1, ROW1.replace("5.0", "-inf", 1)), 34,
                       "value 3 .*finite number, found '-inf'"),
    "Frame Time zero": (TINY_TEXT.replace("Frame Time: 0.5", "Frame Time: 0"), 32,
                        r"Frame Time: expected seconds per frame from 1e-05 to 3600.*found 0$"),
    "Frame Time negative": (TINY_TEXT.replace("Frame Time: 0.5", "Frame Time: -0.04"), 32,
                            r"Frame Time: expected .*found -0.04$"),
    "Frame Time denormal": (TINY_TEXT.replace("Frame Time: 0.5", "Frame Time: 1e-320"), 32,
                            r"Frame Time: expected .*found 1e-320$"),
    "seven channels": (TINY_TEXT.replace("CHANNELS 1 Xrotation",
                                         "CHANNELS 7 Xrotation Yrotation Zrotation Xposition "
                                         "Yposition Zposition Xrotation"), 23,
                       r"a joint has 0 to 6 channels, found a count of 7 for joint 'leg'"),
    "huge offset": (TINY_TEXT.replace("OFFSET 1.0 0.0 0.0", "OFFSET 1e308 0.0 0.0"), 12,
                    r"OFFSET: expected a number of magnitude at most 1e\+09, found '1e308'"),
    "huge value": (TINY_TEXT.replace(ROW1, ROW1.replace("5.0", "2e9", 1)), 34,
                   r"value 3 .*magnitude at most 1e\+09, found '2e9'"),
    "Frame Time NaN": (TINY_TEXT.replace("Frame Time: 0.5", "Frame Time: nan"), 32,
                       "finite number"),
    "Frame Time missing": (TINY_TEXT.replace("Frame Time: 0.5\n", ""), 32,
                           "expected 'Frame Time: T'"),
    "Frames not a number": (TINY_TEXT.replace("Frames: 3", "Frames: three"), 31,
                            "whole number, found 'three'"),
    "Frames missing": (TINY_TEXT.replace("Frames: 3\n", ""), 31, "expected 'Frames: N'"),
    "duplicate joint name": (TINY_TEXT.replace("JOINT leg", "JOINT arm"), 20,
                             "duplicate joint name 'arm' .*line 10"),
    "missing OFFSET": (TINY_TEXT.replace("\t\t\tOFFSET 1.0 0.0 0.0\n", ""), 17,
                       "missing OFFSET for joint 'arm'"),
    "missing End Site OFFSET": (TINY_TEXT.replace("\t\t\t\tOFFSET 0.5 0.0 0.0\n", ""), 16,
                                "missing OFFSET in the End Site opened at line 14"),
    "OFFSET with two numbers": (TINY_TEXT.replace("OFFSET 1.0 0.0 0.0", "OFFSET 1.0 0.0"), 12,
                                "OFFSET needs 3 numbers, found 2"),
    "OFFSET not numeric": (TINY_TEXT.replace("OFFSET 1.0 0.0 0.0", "OFFSET 1.0 y 0.0"), 12,
                           "OFFSET: expected a number, found 'y'"),
    "unexpected keyword": (TINY_TEXT.replace("JOINT leg", "JIONT leg"), 20, "unexpected 'JIONT'"),
    "second ROOT": (TINY_TEXT.replace("}\nMOTION", "}\nROOT x\n{\nOFFSET 0 0 0\n}\nMOTION"), 30,
                    "second ROOT"),
    "End Site with channels": (TINY_TEXT.replace("OFFSET 0.5 0.0 0.0",
                                                 "OFFSET 0.5 0.0 0.0\nCHANNELS 1 Xrotation"), 17,
                               "End Site cannot have CHANNELS"),
    "no channels at all": (
        "HIERARCHY\nROOT a\n{\n\tOFFSET 0 0 0\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n\n", 2,
        "no CHANNELS"),
}


@pytest.mark.parametrize("name", list(ERRORS))
def test_errors_name_file_and_line(name: str) -> None:
    text, line, pattern = ERRORS[name]
    with pytest.raises(BVHError, match=pattern) as info:
        parse_bvh(text, "take.bvh")
    assert info.value.path == "take.bvh"
    assert info.value.line == line, str(info.value)
    assert str(info.value).startswith(f"take.bvh:{line}: ")


def test_more_rows_than_declared_warns_and_reads_the_declared_frames() -> None:
    text = TINY_TEXT.replace("Frames: 3", "Frames: 2")
    with pytest.warns(BVHWarning, match=r"take.bvh:35: 1 frame row\(s\) more than the 2"):
        m = parse_bvh(text, "take.bvh")
    assert m.n_frames == 2
    np.testing.assert_array_equal(m.rotations, read_bvh(TINY).rotations[:2])
    # the extra rows are not judged, even when malformed
    with pytest.warns(BVHWarning, match="2 frame row"):
        m = parse_bvh(text + "1 2 3\n", "take.bvh")
    assert m.n_frames == 2


def test_every_truncation_fails_cleanly_and_never_hangs() -> None:
    full = read_bvh(TINY)
    last_row = TINY_TEXT.rstrip("\n").rsplit("\n", 1)[0] + "\n"
    for cut in range(len(TINY_TEXT)):
        text = TINY_TEXT[:cut]
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                m = parse_bvh(text, "cut.bvh")
        except BVHError as exc:
            assert exc.line is not None and exc.path == "cut.bvh"
            continue
        # the only readable prefixes are those holding every declared frame, whose last
        # number may be cut after a digit ("90.0" -> "90." or "9"): then the values differ
        assert len(text) > len(last_row), cut
        assert m.n_frames == 3
        np.testing.assert_array_equal(m.rotations[:2], full.rotations[:2])


def test_read_errors_for_missing_and_binary_files(tmp_path: Path) -> None:
    with pytest.raises(BVHError, match="no such file"):
        read_bvh(tmp_path / "nope.bvh")
    p = tmp_path / "bin.bvh"
    p.write_bytes(b"\x00\x01\x02HIERARCHY")
    with pytest.raises(BVHError, match="binary"):
        read_bvh(p)
    with pytest.raises(BVHError, match=re.escape(str(tmp_path / "bad.bvh")) + ":34:"):
        bad = tmp_path / "bad.bvh"
        bad.write_text(ERRORS["row too short"][0])
        read_bvh(bad)


# ------------------------------------------------------------------ atomic writing
def test_failed_write_leaves_target_untouched_and_no_temp_file(tmp_path: Path,
                                                              monkeypatch) -> None:
    m = read_bvh(TINY)
    target = tmp_path / "out.bvh"
    target.write_text("previous content")
    real = bvh_mod.atomic_write

    @contextlib.contextmanager
    def failing(path, mode, **kwargs):
        with real(path, mode, **kwargs) as fh:
            class HalfThenFail:
                def write(self, s: str) -> int:
                    fh.write(s[: len(s) // 2])
                    fh.flush()
                    raise OSError(28, "No space left on device")
            yield HalfThenFail()

    monkeypatch.setattr(bvh_mod, "atomic_write", failing)
    with pytest.raises(KinesicsError, match=r"cannot write .*out\.bvh: No space left on device "
                                            r"\(the disk is full"):
        write_bvh(m, target)
    assert target.read_text() == "previous content"
    assert sorted(os.listdir(tmp_path)) == ["out.bvh"]
    monkeypatch.undo()
    write_bvh(m, target)
    assert parse_bvh(target.read_text()).n_frames == 3
    assert sorted(os.listdir(tmp_path)) == ["out.bvh"]


def test_write_into_missing_folder_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(KinesicsError, match="does not exist"):
        write_bvh(read_bvh(TINY), tmp_path / "no" / "out.bvh")


# ------------------------------------------------------------------ CLI
def test_cli_convert_and_info(tmp_path: Path, capsys) -> None:
    out = tmp_path / "copy.bvh"
    assert main(["bvh", "convert", str(TINY), "--out", str(out)]) == 0
    a, _ = numeric_block(TINY_TEXT)
    b, _ = numeric_block(out.read_text())
    np.testing.assert_allclose(b, a, atol=1e-9)
    capsys.readouterr()

    res = tmp_path / "res.bvh"
    assert main(["bvh", "convert", str(TINY), "--out", str(res), "--fps", "4", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["frames"] == 6 and d["fps"] == 4.0 and d["input_frames"] == 3
    r = read_bvh(res)
    assert r.fps == 4.0 and r.n_frames == 6
    # frame 1 of the 4 fps file is halfway between frames 0 and 1 of the 2 fps one
    src = read_bvh(TINY)
    half = quat.slerp(src.rotations[0], src.rotations[1], 0.5)
    np.testing.assert_allclose(quat.angle_between(r.rotations[1], half), 0.0, atol=1e-7)

    assert main(["bvh", "info", str(TINY), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert (d["frames"], d["fps"], d["duration_s"], d["n_joints"], d["n_channels"]) == \
        (3, 2.0, 1.5, 4, 16)
    assert d["file_bytes"] == TINY.stat().st_size and d["n_end_sites"] == 2
    assert d["joints"][1] == {"name": "chest", "parent": "hips",
                              "channels": ["Xposition", "Yposition", "Zposition", "Yrotation",
                                           "Xrotation", "Zrotation"],
                              "rotation_order": "YXZ", "translation": "absolute"}
    assert d["joints"][0]["translation"] == "added to OFFSET"
    assert main(["bvh", "info", str(TINY)]) == 0
    text = capsys.readouterr().out
    assert "3 frames at 2 fps" in text and "4 joints, 16 channels" in text


def test_cli_errors_are_one_line_with_exit_code_2(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.bvh"
    bad.write_text(ERRORS["fewer rows than Frames"][0])
    assert main(["bvh", "info", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"{bad}:35: file is truncated" in err
    assert main(["bvh", "convert", str(TINY), "--out", str(tmp_path / "x.bvh"),
                 "--fps", "-3"]) == 2
    assert "--fps" in capsys.readouterr().err
    assert not (tmp_path / "x.bvh").exists()
    assert main(["bvh"]) == 2  # no subcommand: help on stderr
    assert "convert" in capsys.readouterr().err
