"""BVH files other tools wrote come back with every value they hold: Euler angles outside the
principal range, wrapped at +-180 from one frame to the next, on the other Euler branch or at
gimbal lock; tab- and CRLF-separated files, names with colons, exporters' channel spelling."""

from __future__ import annotations

import io

import numpy as np
import pytest

from kinesics.cli import main
from kinesics.motion import Motion
from kinesics.motion.bvh import format_bvh, parse_bvh, read_bvh

ORDERS = ["Zrotation Xrotation Yrotation", "Xrotation Yrotation Zrotation",
          "Yrotation Xrotation Zrotation", "Zrotation Yrotation Xrotation"]


def foreign_file(n_joints: int, frames: int, seed: int, newline: str = "\n",
                 sep: str = " ", frame_time: str = "0.0083333") -> tuple[str, np.ndarray]:
    """A chain of joints (Mixamo-style names with colons, mixed rotation orders, a 2-channel
    joint) whose angles are what exporters write: any value in -400..400 degrees, jumping from
    frame to frame, some at gimbal lock (middle angle exactly 90)."""
    rng = np.random.default_rng(seed)
    lines = ["HIERARCHY", "ROOT mixamorig:Hips", "{", "\tOFFSET 0.0 95.0 0.0",
             "\tCHANNELS 6 Xposition Yposition ZPosition " + ORDERS[0]]
    n_ch = 6
    for j in range(1, n_joints):
        ind = "\t" * j
        lines += [f"{ind}JOINT mixamorig:Bone{j}", ind + "{",
                  f"{ind}\tOFFSET 0.0 {3 + j % 5}.5 0.0"]
        if j % 7 == 3:
            lines.append(f"{ind}\tCHANNELS 2 Zrotation Xrotation")
            n_ch += 2
        else:
            lines.append(f"{ind}\tCHANNELS 3 {ORDERS[j % len(ORDERS)]}")
            n_ch += 3
    ind = "\t" * n_joints
    lines += [f"{ind}End Site", ind + "{", f"{ind}\tOFFSET 0.0 2.0 0.0", ind + "}"]
    lines += ["\t" * j + "}" for j in range(n_joints - 1, -1, -1)]
    lines += ["MOTION", f"Frames:{sep}{frames}", f"Frame Time:{sep}{frame_time}"]
    data = rng.uniform(-180.0, 180.0, (frames, n_ch))
    data[: frames // 3] = rng.uniform(-400.0, 400.0, (frames // 3, n_ch))  # unwrapped values
    data[frames // 2: frames // 2 + 5, 7] = 90.0  # gimbal lock of joint 1 (X Y Z: Y is 2nd)
    data[:, :3] = rng.uniform(-50.0, 50.0, (frames, 3))
    rows = [sep.join(f"{v:.4f}" for v in r) for r in data]
    return newline.join(lines + rows) + newline, np.round(data, 4)


def _values(text: str) -> np.ndarray:
    body = text.replace("\r\n", "\n").split("Frame Time:")[1].split("\n", 1)[1]
    return np.loadtxt(io.StringIO(body), ndmin=2)


@pytest.mark.parametrize(("n_joints", "newline", "sep"), [(12, "\n", " "), (75, "\r\n", "\t"),
                                                         (100, "\n", "\t")])
def test_foreign_euler_values_are_written_back_unchanged(n_joints, newline, sep):
    text, values = foreign_file(n_joints, 60, seed=n_joints, newline=newline, sep=sep)
    m = parse_bvh(text)
    assert m.fps == pytest.approx(120.0, rel=1e-4)
    out = format_bvh(m, precision=4)
    np.testing.assert_array_equal(_values(out), values)
    # without the angles the file held, only the rotations: the same rotations, other numbers
    # (what every file of another tool used to come back as)
    bare = Motion(m.skeleton, m.translations, m.rotations, m.fps)
    changed = np.abs(_values(format_bvh(bare, precision=4)) - values).max()
    assert changed > 100.0
    # a slice of the take (what 'kinesics sync' writes) keeps the values too
    np.testing.assert_array_equal(_values(format_bvh(m[10:40], precision=4)), values[10:40])


def test_bvh_convert_keeps_every_value(tmp_path, capsys):
    text, values = foreign_file(20, 40, seed=3, newline="\r\n", sep="\t")
    src = tmp_path / "cmu.bvh"
    src.write_bytes(text.encode())
    assert main(["bvh", "convert", str(src), "--out", str(tmp_path / "out.bvh")]) == 0
    back = (tmp_path / "out.bvh").read_text()
    np.testing.assert_array_equal(_values(back), values)
    assert "ZPosition" not in back and "Zposition" in back  # the spelling is normalised
    # and the result reads back to the same rotations
    np.testing.assert_allclose(read_bvh(tmp_path / "out.bvh").rotations, parse_bvh(text).rotations,
                               atol=1e-12)
    capsys.readouterr()


def test_resampled_output_is_continuous(tmp_path, capsys):
    text, _ = foreign_file(8, 120, seed=5)
    src = tmp_path / "a.bvh"
    src.write_text(text)
    assert main(["bvh", "convert", str(src), "--out", str(tmp_path / "b.bvh"), "--fps",
                 "60"]) == 0
    m = read_bvh(tmp_path / "b.bvh")
    assert m.n_frames == 60 and m.fps == 60.0
    np.testing.assert_allclose(m.rotations[0], parse_bvh(text).rotations[0], atol=1e-6)
    capsys.readouterr()
