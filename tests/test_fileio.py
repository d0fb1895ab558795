"""Input checks, atomic output, output groups and the archive reader of kinesics.fileio."""

from __future__ import annotations

import errno
import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest

from kinesics import fileio
from kinesics.errors import KinesicsError, ModelFileError
from kinesics.fileio import (
    atomic_write,
    check_input_file,
    check_output_file,
    load_archive,
    output_group,
    save_archive,
    settings_from_dict,
)


def _listing(folder: Path) -> list[str]:
    return sorted(os.listdir(folder))


# ---------------------------------------------------------------------------- input


def test_input_problems_are_named(tmp_path):
    (tmp_path / "dir").mkdir()
    os.symlink(tmp_path / "gone", tmp_path / "broken")
    os.mkfifo(tmp_path / "pipe")
    cases = {
        "": r"'': expected a file name, got an empty string",
        str(tmp_path / "nope"): r"nope: no such file; expected a model file",
        str(tmp_path / "dir"): r"dir: is a folder, not a file",
        str(tmp_path / "broken"): r"broken: broken symbolic link: it points to '.*gone'",
        str(tmp_path / "pipe"): r"pipe: is a named pipe, not a file",
        "/dev/null": r"/dev/null: is a character device, not a file",
        str(tmp_path / "x" / "y"): r"no such file \(the folder .*x does not exist\)",
    }
    for path, pattern in cases.items():
        with pytest.raises(ModelFileError, match=pattern):
            check_input_file(path, ModelFileError, "model file")
    (tmp_path / "ok").write_text("x")
    assert check_input_file(tmp_path / "ok") == tmp_path / "ok"


# ---------------------------------------------------------------------------- output


@pytest.mark.parametrize(("name", "pattern"), [
    ("", r"expected a file name, got an empty string"),
    ("sub/", r"got a folder name"),
    ("dir", r"is a folder; give a file name"),
    ("x" * 300, r"the file name is 300 bytes long, more than the 255"),
    ("missing/out.bvh", r"the folder .*missing does not exist"),
    ("/dev/full", r"is a character device, not a regular file"),
    ("pipe", r"is a named pipe, not a regular file"),
])
def test_outputs_that_cannot_be_written_are_refused_before_anything_is_made(
        tmp_path, monkeypatch, name, pattern):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "dir").mkdir()
    os.mkfifo(tmp_path / "pipe")
    before = _listing(tmp_path)
    with pytest.raises(KinesicsError, match=pattern):
        with atomic_write(name, "w") as fh:
            fh.write("data")
    assert _listing(tmp_path) == before
    if name == "/dev/full":
        assert Path("/dev/full").is_char_device()  # never replaced by a regular file


def test_symbolic_link_to_a_file_is_followed_and_kept(tmp_path):
    target = tmp_path / "real.txt"
    target.write_text("old")
    os.symlink(target, tmp_path / "link.txt")
    with atomic_write(tmp_path / "link.txt") as fh:
        fh.write("new")
    assert (tmp_path / "link.txt").is_symlink() and target.read_text() == "new"


def test_a_full_disk_is_one_error_naming_the_file_and_leaves_nothing(tmp_path, monkeypatch):
    target = tmp_path / "out.csv"
    target.write_text("previous")
    real_fsync = os.fsync

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(fileio.os, "fsync", full)
    with pytest.raises(KinesicsError, match=r"cannot write .*out\.csv: No space left on device "
                                            r"\(the disk is full"):
        with atomic_write(target) as fh:
            fh.write("x" * 1000)
    monkeypatch.setattr(fileio.os, "fsync", real_fsync)
    assert target.read_text() == "previous" and _listing(tmp_path) == ["out.csv"]


def test_a_read_only_folder_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(fileio.os, "access", lambda p, mode: False)
    with pytest.raises(KinesicsError, match=r"permission denied: cannot create files in"):
        check_output_file(tmp_path / "out.bvh")


def test_the_temporary_name_fits_the_file_system(tmp_path):
    name = "n" * 250 + ".bvh"  # legal, but ".NAME.XXXX.tmp" would not be
    with atomic_write(tmp_path / name) as fh:
        fh.write("ok")
    assert _listing(tmp_path) == [name]


def test_output_group_commits_all_files_together_or_none(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.png"
    a.write_text("old a")
    with pytest.raises(KinesicsError, match="second output failed"):
        with output_group():
            with atomic_write(a) as fh:
                fh.write("new a")
            assert a.read_text() == "old a"  # nothing is renamed before the group ends
            raise KinesicsError("second output failed")
    assert a.read_text() == "old a" and _listing(tmp_path) == ["a.csv"]
    with output_group():
        with atomic_write(a) as fh:
            fh.write("new a")
        with output_group():  # nested groups join the outer one
            with atomic_write(b) as fh:
                fh.write("new b")
        assert not b.exists()
    assert a.read_text() == "new a" and b.read_text() == "new b"
    assert _listing(tmp_path) == ["a.csv", "b.png"]


def test_output_group_cleans_up_on_interrupt(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with output_group():
            with atomic_write(tmp_path / "x.bvh") as fh:
                fh.write("partial")
            raise KeyboardInterrupt
    assert _listing(tmp_path) == []


def test_output_group_refuses_a_target_that_became_a_folder(tmp_path):
    target = tmp_path / "t.csv"
    with pytest.raises(KinesicsError, match=r"t\.csv: is a folder"):
        with output_group():
            with atomic_write(target) as fh:
                fh.write("x")
            target.mkdir()
    assert target.is_dir() and _listing(target) == []
    assert _listing(tmp_path) == ["t.csv"]


# ---------------------------------------------------------------------------- settings


def test_settings_are_checked_against_their_annotations():
    from kinesics.audio import ProsodyConfig
    from kinesics.graph import GraphConfig

    with pytest.raises(KinesicsError, match=r"p\.semitones: expected true or false, found "
                                            r"'false'"):
        settings_from_dict(ProsodyConfig, {"semitones": "false"}, "p")
    with pytest.raises(KinesicsError, match=r"g\.blend_s: expected a finite number, found "
                                            r"'fast'"):
        settings_from_dict(GraphConfig, {"blend_s": "fast"}, "g")
    with pytest.raises(KinesicsError, match=r"p\.windows_s: expected a list of finite numbers"):
        settings_from_dict(ProsodyConfig, {"windows_s": [2.0, None]}, "p")
    with pytest.raises(KinesicsError, match=r"made by a newer kinesics \(version 9\.1; this is"):
        settings_from_dict(ProsodyConfig, {"pitch_floor_hz": 80.0, "vibrato": 1}, "p",
                           version="9.1")
    with pytest.raises(KinesicsError, match=r"p: ProsodyConfig\.long_window_s must be from"):
        settings_from_dict(ProsodyConfig, {"long_window_s": 1e9}, "p")
    cfg = settings_from_dict(ProsodyConfig, {"windows_s": [2, 4.0], "long_window_s": None}, "p")
    assert cfg.windows_s == (2.0, 4.0) and cfg.long_window_s is None


# ---------------------------------------------------------------------------- archives


def _archive(tmp_path) -> Path:
    path = tmp_path / "a.kin"
    save_archive(path, "model", 1, {"x": 1}, {"v": np.arange(6.0).reshape(2, 3),
                                              "s": np.array(["ab", "c"])})
    return path


def test_archive_round_trip_gives_writeable_arrays(tmp_path):
    meta, arrays, version = load_archive(_archive(tmp_path), "model", (1,))
    assert meta == {"x": 1} and version == 1
    np.testing.assert_array_equal(arrays["v"], np.arange(6.0).reshape(2, 3))
    assert arrays["s"].tolist() == ["ab", "c"]
    arrays["v"][0, 0] = 5.0  # writeable


def _rewrite(path: Path, member: str, data: bytes, method: int = zipfile.ZIP_DEFLATED) -> None:
    with zipfile.ZipFile(path) as zf:
        items = {i.filename: zf.read(i) for i in zf.infolist()}
    items[member] = data
    with zipfile.ZipFile(path, "w", method) as zf:
        for k, v in items.items():
            zf.writestr(k, v)


def test_archive_corruptions_are_one_model_file_error(tmp_path):
    path = _archive(tmp_path)
    good = path.read_bytes()
    npy = io.BytesIO()
    np.save(npy, np.arange(4.0))
    header_len = len(npy.getvalue()) - 32
    cases = {
        # a header claiming more data than follows (NumPy would allocate it)
        "v.npy": npy.getvalue()[:header_len].replace(b"(4,)", b"(99999999999,)")
        + npy.getvalue()[header_len:],
        "o.npy": _npy_object(),
        "__header__.npy": _npy_bytes(b"{not json"),
    }
    for member, data in cases.items():
        path.write_bytes(good)
        _rewrite(path, member, data)
        with pytest.raises(ModelFileError, match=r"a\.kin: "):
            load_archive(path, "model", (1,))
    # stored with an unsupported compression method: NotImplementedError inside zipfile
    path.write_bytes(good)
    raw = bytearray(good)
    i = raw.find(b"PK\x03\x04")
    raw[i + 8:i + 10] = (99).to_bytes(2, "little")
    j = raw.find(b"PK\x01\x02")
    raw[j + 10:j + 12] = (99).to_bytes(2, "little")
    path.write_bytes(bytes(raw))
    with pytest.raises(ModelFileError, match=r"a\.kin: "):
        load_archive(path, "model", (1,))


def _npy_bytes(text: bytes) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.frombuffer(text, dtype=np.uint8))
    return buf.getvalue()


def _npy_object() -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    return buf.getvalue()


def test_archive_header_fields_are_checked(tmp_path):
    path = tmp_path / "h.kin"
    for header, pattern in [
        ({"magic": "kinesics", "kind": "model", "version": True, "meta": {}},
         "version True is not supported"),
        ({"magic": "kinesics", "kind": "model", "version": 1, "meta": []},
         "field meta: expected a JSON object"),
        ({"magic": "other", "kind": "model", "version": 1}, "bad header"),
    ]:
        save_archive(path, "model", 1, {}, {"x": np.zeros(2)})
        _rewrite(path, "__header__.npy", _npy_bytes(json.dumps(header).encode()))
        with pytest.raises(ModelFileError, match=pattern):
            load_archive(path, "model", (1,))
    _rewrite(path, "__header__.npy", _npy_bytes(b'{"magic": "kinesics", "kind": "model", '
                                                b'"version": 1, "meta": {"x": NaN}}'))
    with pytest.raises(ModelFileError, match="bad JSON header .*NaN"):
        load_archive(path, "model", (1,))
