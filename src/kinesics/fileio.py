"""Files in and out: input checks, output that never leaves half a file, and the one container
format for saved objects.

Input
-----
:func:`check_input_file` is the one check every reader makes before opening a file: it says
what is wrong with a path in words (no such file, a broken symbolic link, a folder, a device or
pipe, no permission) instead of letting a library report "format not recognised".

Output
------
Every file kinesics writes goes through :func:`atomic_write`: the path is checked first
(:func:`check_output_file`: a folder that exists, a name the file system accepts, nothing there
that is not a regular file), data lands in a temporary file in the target's folder, and that
file is renamed over the target only when complete. Inside :func:`output_group` the renames wait
until the group ends, so that all outputs of one command appear together or not at all. Any
operating-system error while writing (a full disk, a read-only file system) is a
:class:`~kinesics.errors.KinesicsError` naming the file, and the temporary file is removed.

Archives
--------
Graphs and models are saved with :func:`save_archive`: a NumPy ``.npz`` (zip) holding plain
arrays plus one JSON header (kind, format version, metadata). :func:`load_archive` reads it
member by member without NumPy's loader (no pickle is ever possible), checks every member's
declared shape against its size and the zip's checksums, and turns any corruption into one
:class:`~kinesics.errors.ModelFileError` naming the file.
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import json
import lzma
import math
import os
import stat
import struct
import types
import typing
import zipfile
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

from kinesics.errors import KinesicsError, ModelFileError

_HEADER = "__header__"
_MAGIC = "kinesics"
#: Errors of the operating system that mean "the output could not be written", wherever they
#: are raised (a streaming writer meets them inside its ``with`` block).
_WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EIO}


def clean_json(x: Any) -> Any:
    """``x`` made strictly JSON-serialisable: numpy arrays and scalars as Python values, tuples
    as lists, paths as strings, NaN and infinities as None."""
    if isinstance(x, dict):
        return {str(k): clean_json(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [clean_json(v) for v in x]
    if isinstance(x, np.ndarray):
        return clean_json(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    if isinstance(x, Path):
        return str(x)
    return x


# ---------------------------------------------------------------------------- input


def _kind_of(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISFIFO(mode):
        return "a named pipe"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def input_problem(path: str | os.PathLike) -> str | None:
    """What is wrong with ``path`` as a file to read, in words, or None when it can be read.

    The answers: an empty name, no such file, a broken symbolic link (and where it points), a
    folder, a device, pipe or socket, no permission to read it.
    """
    name = os.fspath(path)
    if name == "":
        return "expected a file name, got an empty string"
    try:
        st = os.stat(name)
    except FileNotFoundError:
        if os.path.islink(name):
            return (f"broken symbolic link: it points to {os.readlink(name)!r}, which does not "
                    "exist")
        parent = os.path.dirname(name)
        if parent and not os.path.isdir(parent):
            return f"no such file (the folder {parent} does not exist)"
        return "no such file"
    except NotADirectoryError:
        return "no such file (a part of the path is a file, not a folder)"
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})"
    if not stat.S_ISREG(st.st_mode):
        return f"is {_kind_of(st.st_mode)}, not a file"
    if not os.access(name, os.R_OK):
        return "permission denied: the file cannot be read"
    return None


def check_input_file(path: str | os.PathLike, error: type[KinesicsError] = KinesicsError,
                     what: str = "") -> Path:
    """``path`` as a :class:`~pathlib.Path` if it is a readable regular file, else ``error``.

    Parameters
    ----------
    path : path
    error : KinesicsError subclass
        Raised as ``error("PATH: what is wrong")``.
    what : str
        What the file should be (e.g. ``"model file"``), added to the message.
    """
    problem = input_problem(path)
    if problem is not None:
        expected = f"; expected a {what}" if what else ""
        raise error(f"{os.fspath(path) or repr('')}: {problem}{expected}")
    return Path(path)


# ---------------------------------------------------------------------------- output


def _name_max(folder: str) -> int:
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (OSError, ValueError, AttributeError):  # pragma: no cover - platform dependent
        return 255


def output_problem(path: str | os.PathLike) -> str | None:
    """What would stop kinesics writing ``path``, in words, or None when it can be written.

    Refused: an empty name, a name ending in a separator, a name longer than the file system
    allows, a folder that does not exist or cannot be written, and anything already at
    ``path`` that is not a regular file (a folder, a device such as ``/dev/full``, a pipe): a
    kinesics output only ever replaces a regular file.
    """
    name = os.fspath(path)
    if name == "":
        return "expected a file name, got an empty string"
    if name.endswith(("/", os.sep)):
        return "expected a file name, got a folder name (it ends in a separator)"
    folder = os.path.dirname(name) or "."
    base = os.path.basename(name)
    if base in (".", ".."):
        return f"expected a file name, got {base!r}"
    n_max = _name_max(folder) if os.path.isdir(folder) else 255
    if len(os.fsencode(base)) > n_max:
        return (f"the file name is {len(os.fsencode(base))} bytes long, more than the "
                f"{n_max} the file system allows; use a shorter name")
    try:
        st = os.stat(name)
    except FileNotFoundError:
        st = None
    except NotADirectoryError:
        return "a part of the path is a file, not a folder"
    except OSError as exc:
        return f"cannot be written ({exc.strerror or exc})"
    if st is not None and not stat.S_ISREG(st.st_mode):
        what = _kind_of(st.st_mode)
        if stat.S_ISDIR(st.st_mode):
            return "is a folder; give a file name (for example inside that folder)"
        return (f"is {what}, not a regular file; kinesics writes a new file and renames it "
                "into place, which would replace it: give the name of a regular file")
    if not os.path.isdir(folder):
        return f"the folder {folder} does not exist (create it first)"
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"permission denied: cannot create files in the folder {folder}"
    return None


def check_output_file(path: str | os.PathLike, error: type[KinesicsError] = KinesicsError
                      ) -> Path:
    """``path`` as a :class:`~pathlib.Path` if kinesics can write it, else ``error``
    naming the path and the problem (:func:`output_problem`).

    A symbolic link to a regular file is followed: the file it points to is replaced and the
    link stays. Commands call this for every output before any work, so that a bad output path
    costs nothing.
    """
    name = os.fspath(path)
    if name and os.path.islink(name) and os.path.exists(name):
        name = os.path.realpath(name)
    problem = output_problem(name)
    if problem is not None:
        raise error(f"cannot write {os.fspath(path) or repr('')}: {problem}")
    return Path(name)


def _temp_name(target: Path) -> Path:
    """A fresh hidden temporary name beside ``target`` that fits the file system's limit."""
    base = target.name
    budget = _name_max(str(target.parent)) - len(".") - len(".123456789abc.tmp")
    enc = os.fsencode(base)
    if len(enc) > budget:
        base = os.fsdecode(enc[:max(1, budget)]).rstrip("\udcff") or "out"
    return target.parent / f".{base}.{os.urandom(6).hex()}.tmp"  # not secrets: it loads OpenSSL


def _write_error(path: Path, exc: OSError) -> KinesicsError:
    why = exc.strerror or str(exc)
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        why += " (the disk is full: free some space or write elsewhere)"
    return KinesicsError(f"cannot write {path}: {why}")


def _is_write_error(exc: BaseException) -> bool:
    return isinstance(exc, OSError) and not isinstance(exc, KinesicsError) \
        and exc.errno in _WRITE_ERRNOS


#: Temporary files waiting for their rename in the innermost :func:`output_group`.
_GROUP: contextvars.ContextVar[list[tuple[Path, Path]] | None] = contextvars.ContextVar(
    "kinesics_output_group", default=None)


def _replace(tmp: Path, target: Path) -> None:
    """Rename ``tmp`` over ``target``, refusing anything there that is not a regular file."""
    try:
        st = os.lstat(target)
    except FileNotFoundError:
        st = None
    if st is not None and not (stat.S_ISREG(st.st_mode) or stat.S_ISLNK(st.st_mode)):
        raise KinesicsError(f"cannot write {target}: it is {_kind_of(st.st_mode)} now, not a "
                            "regular file; nothing was replaced")
    try:
        os.replace(tmp, target)
    except OSError as exc:
        raise _write_error(target, exc) from None


@contextlib.contextmanager
def output_group() -> Iterator[None]:
    """Commit every :func:`atomic_write` of the block together: all files appear when the
    block ends without an error, none if it fails or is interrupted.

    Nested groups join the outermost one. Inside a group a file that was written cannot be
    read back before the group ends (it still has its temporary name).
    """
    if _GROUP.get() is not None:
        yield
        return
    pending: list[tuple[Path, Path]] = []
    token = _GROUP.set(pending)
    try:
        yield
        for _tmp, target in pending:  # every target checked before the first rename
            problem = output_problem(target)
            if problem is not None:
                raise KinesicsError(f"cannot write {target}: {problem}")
        while pending:
            tmp, target = pending[0]
            _replace(tmp, target)
            pending.pop(0)
    finally:
        _GROUP.reset(token)
        for tmp, _ in pending:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", **kwargs: Any) -> Iterator[IO]:
    """Open a temporary file beside ``path``; rename it to ``path`` only if the block succeeds.

    The path is checked first (:func:`check_output_file`). On any exception, or an interrupt,
    the temporary file is removed and ``path`` is left as it was; an operating-system error of
    writing (disk full, read-only, I/O error) becomes a :class:`KinesicsError` naming ``path``.
    Inside :func:`output_group` the rename waits for the end of the group.
    """
    target = check_output_file(path)
    tmp = _temp_name(target)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # umask applies
    except OSError as exc:
        raise _write_error(target, exc) from None
    group = _GROUP.get()
    try:
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        if group is not None:
            group.append((tmp, target))
        else:
            _replace(tmp, target)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if _is_write_error(exc):
            raise _write_error(target, exc) from None
        raise


# ---------------------------------------------------------------------------- settings


def _type_problem(value: Any, hint: Any, where: str, version: str | None,
                  error: type[KinesicsError]) -> tuple[Any, str | None]:
    """``(value to use, problem)`` for a JSON/TOML value against a type annotation."""
    import dataclasses

    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None, None
        problems = []
        for a in args:
            if a is type(None):
                continue
            v, p = _type_problem(value, a, where, version, error)
            if p is None:
                return v, None
            problems.append(p)
        return value, " or ".join(problems) + (" or null" if type(None) in args else "")
    if dataclasses.is_dataclass(hint):
        if isinstance(value, hint):
            return value, None
        if not isinstance(value, dict):
            return value, "a table of settings"
        return settings_from_dict(hint, value, where, error, version), None
    if hint is bool:
        return value, None if isinstance(value, bool) else "true or false"
    if hint is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
        return value, None if ok else "an integer"
    if hint is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool) \
            and math.isfinite(value)
        return (float(value) if ok else value), None if ok else "a finite number"
    if hint is str:
        return value, None if isinstance(value, str) else "a string"
    if origin is tuple:
        if not isinstance(value, list | tuple):
            return value, "a list"
        inner = args[0] if args else Any
        out = []
        for i, v in enumerate(value):
            w, p = _type_problem(v, inner, f"{where}[{i}]", version, error)
            if p is not None:
                return value, f"a list of {p.removeprefix('a ').removeprefix('an ')}s"
            out.append(w)
        return tuple(out), None
    if origin is dict:
        if not isinstance(value, dict):
            return value, "a table"
        kt, vt = args if args else (Any, Any)
        for k, v in value.items():
            _, p = _type_problem(k, kt, where, version, error)
            _, q = _type_problem(v, vt, where, version, error)
            if p or q:
                return value, f"a table of {vt.__name__ if hasattr(vt, '__name__') else vt}"
        return value, None
    return value, None  # Any or an annotation this checker does not know: left to the class


def type_problem(value: Any, hint: Any) -> str | None:
    """What a JSON or TOML ``value`` should be to fit the type annotation ``hint`` (e.g.
    ``"an integer"``), or None when it fits (see :func:`settings_from_dict`)."""
    try:
        _, problem = _type_problem(value, hint, "", None, KinesicsError)
    except KinesicsError as exc:
        return f"valid settings ({exc})"
    return problem


def settings_from_dict(cls: type, d: Any, what: str, error: type[KinesicsError] = KinesicsError,
                       version: str | None = None):
    """A settings dataclass ``cls`` from a JSON or TOML table, checked field by field.

    Every value is checked against the field's own type annotation (``bool``, ``int``, finite
    ``float``, ``str``, ``X | None``, ``tuple[float, ...]``, ``dict[str, float]``, nested
    settings dataclasses) before the dataclass's own checks of ranges and relations run.

    Parameters
    ----------
    cls : dataclass type
    d : Any
        The table as read back.
    what : str
        Where it came from, named in messages (e.g. ``"model.kin: settings"``).
    error : KinesicsError subclass
        Raised for every problem.
    version : str, optional
        The software version that wrote the table: unknown keys are then reported as "made by
        a newer kinesics (version X)".

    Raises
    ------
    error
        A non-table, an unknown key, a value of the wrong type, or a value the dataclass
        refuses (its own message, with ``what``).
    """
    import dataclasses

    from kinesics import __version__

    if not isinstance(d, dict):
        raise error(f"{what}: expected a table of settings, found {_short(d)}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        newer = (f"made by a newer kinesics (version {version}; this is {__version__}): "
                 "upgrade kinesics to read it" if version and version != __version__ else
                 "not known to this kinesics (a newer one may have written them)")
        raise error(f"{what}: unknown setting(s) {', '.join(map(repr, unknown))}, {newer}; "
                    f"known: {', '.join(sorted(names))}")
    try:
        hints = typing.get_type_hints(cls)
    except (NameError, TypeError):  # pragma: no cover - unresolvable annotations
        hints = {}
    values = {}
    for k, v in d.items():
        hint = hints.get(k, Any)
        w, problem = _type_problem(v, hint, f"{what}.{k}", version, error)
        if problem is not None:
            raise error(f"{what}.{k}: expected {problem}, found {_short(v)}")
        values[k] = w
    try:
        return cls(**values)
    except (TypeError, ValueError, KinesicsError) as exc:
        raise error(f"{what}: {exc}") from None


def _short(x: Any, n: int = 60) -> str:
    s = repr(x)
    return s if len(s) <= n else s[:n - 3] + "..."


# ---------------------------------------------------------------------------- archives


def save_archive(path: str | os.PathLike, kind: str, version: int, meta: dict[str, Any],
                 arrays: dict[str, np.ndarray]) -> None:
    """Save ``arrays`` and a JSON ``meta`` as one versioned file of the given ``kind``.

    Parameters
    ----------
    path : path
        Target file (written atomically). Any name; ``.npz`` is not appended.
    kind : str
        What the file holds (``"graph"``, ``"model"``); checked on load.
    version : int
        Format version of that kind; checked on load.
    meta : dict
        JSON-serialisable metadata.
    arrays : dict of str to ndarray
        Numeric or fixed-width string arrays (object arrays are refused).
    """
    header = {"magic": _MAGIC, "kind": kind, "version": int(version), "meta": meta}
    payload = {}
    for name, a in arrays.items():
        a = np.asarray(a)
        if a.dtype.hasobject:
            raise KinesicsError(f"array {name!r} has dtype object; it cannot be saved safely")
        payload[name] = a
    if _HEADER in payload:
        raise KinesicsError(f"array name {_HEADER!r} is reserved")
    payload[_HEADER] = np.frombuffer(json.dumps(header).encode("utf-8"), dtype=np.uint8)
    with atomic_write(path, "wb") as fh:
        np.savez_compressed(fh, **payload)


#: What a damaged archive can raise while it is read (zip structure, compression, the .npy
#: headers, the JSON header): every one becomes a ModelFileError.
_DAMAGE = (zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, lzma.LZMAError, EOFError,
           OSError, ValueError, KeyError, IndexError, TypeError, UnicodeDecodeError,
           struct.error, SyntaxError, OverflowError, MemoryError, RecursionError,
           NotImplementedError, RuntimeError)


def _reject_constant(name: str) -> Any:
    raise ValueError(f"the JSON header holds {name}, which is not JSON")


def _read_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo) -> np.ndarray:
    """One ``.npy`` member, its declared shape checked against its size; no pickle."""
    with zf.open(info) as fp:
        major, _ = np.lib.format.read_magic(fp)
        if major == 1:
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fp)
        elif major in (2, 3):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fp)
        else:
            raise ValueError(f"unknown .npy format version {major}")
        if dtype.hasobject:
            raise ValueError("it holds Python objects (only plain arrays are allowed)")
        if not all(isinstance(s, int) and s >= 0 for s in shape):
            raise ValueError(f"bad array shape {shape!r}")
        count = math.prod(shape)
        nbytes = count * dtype.itemsize
        header_len = fp.tell()
        if nbytes != info.file_size - header_len:
            raise ValueError(f"the array header declares {shape} of {dtype} ({nbytes} bytes) "
                             f"but {info.file_size - header_len} bytes follow")
        buf = bytearray(nbytes)
        view = memoryview(buf)
        got = 0
        while got < nbytes:
            n = fp.readinto(view[got:])
            if not n:
                raise EOFError("the array data ends early")
            got += n
        if fp.read(1):
            raise ValueError("data after the array")
    a = np.frombuffer(buf, dtype=dtype, count=count)
    return a.reshape(shape, order="F" if fortran else "C")


def load_archive(path: str | os.PathLike, kind: str,
                 versions: tuple[int, ...]) -> tuple[dict[str, Any], dict[str, np.ndarray], int]:
    """Load a file written by :func:`save_archive`, refusing anything else clearly.

    Returns
    -------
    meta : dict
        The JSON metadata (a dict; values are checked by the caller).
    arrays : dict of str to ndarray
        Every array, its declared shape matching its size (writeable copies).
    version : int
        The file's format version (one of ``versions``).

    Raises
    ------
    ModelFileError
        The path is not a readable file; the file is not a zip archive, is truncated or
        damaged (checksums, compression, array headers, sizes), has no or a bad header, is of
        another kind or of an unknown version. The message names the file.
    """
    path = check_input_file(path, ModelFileError, f"kinesics {kind} file")
    what = f"{path}: not a kinesics {kind} file"
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
            names = [i.filename for i in infos]
            if f"{_HEADER}.npy" not in names:
                raise ModelFileError(f"{what} (no kinesics header)")
            if len(set(names)) != len(names):
                raise ModelFileError(f"{path}: damaged {kind} file (an array is stored twice)")
            arrays: dict[str, np.ndarray] = {}
            for info in infos:
                if not info.filename.endswith(".npy") or info.is_dir():
                    raise ModelFileError(f"{path}: damaged {kind} file (unexpected member "
                                         f"{info.filename!r})")
                key = info.filename[:-4]
                try:
                    arrays[key] = _read_member(zf, info)
                except _DAMAGE as exc:
                    raise ModelFileError(f"{path}: damaged or truncated {kind} file: array "
                                         f"{key!r} cannot be read ({exc})") from None
    except ModelFileError:
        raise
    except _DAMAGE as exc:
        raise ModelFileError(f"{what} (it is not a kinesics archive, or it is truncated or "
                             f"damaged: {exc})") from None
    raw = arrays.pop(_HEADER)
    try:
        if raw.dtype != np.uint8 or raw.ndim != 1:
            raise ValueError(f"header stored as {raw.dtype} {raw.shape}")
        header = json.loads(raw.tobytes().decode("utf-8"), parse_constant=_reject_constant)
    except _DAMAGE as exc:
        raise ModelFileError(f"{path}: damaged {kind} file: bad JSON header ({exc})") from None
    if not isinstance(header, dict) or header.get("magic") != _MAGIC:
        raise ModelFileError(f"{what} (bad header)")
    if header.get("kind") != kind:
        raise ModelFileError(f"{path}: holds a kinesics {header.get('kind')!r} file, "
                             f"expected a {kind!r} file")
    version = header.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version not in versions:
        raise ModelFileError(
            f"{path}: {kind} file format version {version!r} is not supported by this kinesics "
            f"(it reads version {', '.join(map(str, versions))}); re-create it or upgrade kinesics"
        )
    meta = header.get("meta", {})
    if not isinstance(meta, dict):
        raise ModelFileError(f"{path}: damaged {kind} file: field meta: expected a JSON "
                             f"object, found {_short(meta)}")
    return meta, arrays, int(version)


def require(arrays: dict[str, np.ndarray], path: str | os.PathLike, names: list[str]) -> None:
    """Raise :class:`ModelFileError` if any of ``names`` is missing from a loaded archive."""
    missing = [n for n in names if n not in arrays]
    if missing:
        raise ModelFileError(f"{path}: damaged file, missing {', '.join(missing)}")



class ArchiveFields:
    """Field-by-field checks of a loaded archive, each failure one :class:`ModelFileError`.

    Every message names the file and the field and says what was expected and what was found:
    ``PATH: damaged file: field graph.node_frame: expected ..., found ...``.

    Parameters
    ----------
    path : path
        The file, named in every message.
    arrays : dict of str to ndarray
        The archive's arrays (as :func:`load_archive` returns them), without ``prefix``.
    prefix : str
        Prepended to field names in messages (``"graph."`` for the graph inside a model).
    """

    _KINDS = {"float": "f", "int": "iu", "bool": "b", "str": "U"}

    def __init__(self, path: str | os.PathLike, arrays: dict[str, np.ndarray], prefix: str = ""):
        self.path = os.fspath(path)
        self.arrays = arrays
        self.prefix = prefix

    def fail(self, name: str, expected: str, found: str) -> ModelFileError:
        """The error for field ``name`` (raise it)."""
        return ModelFileError(f"{self.path}: damaged file: field {self.prefix}{name}: expected "
                              f"{expected}, found {found}; re-create the file")

    def has(self, name: str) -> bool:
        """Whether the archive holds array ``name``."""
        return name in self.arrays

    def array(self, name: str, kind: str, shape: tuple[int | None, ...] | None = None, *,
              lo: float | None = None, hi: float | None = None, finite: bool = True,
              what: str = "") -> np.ndarray:
        """Array ``name``, checked.

        Parameters
        ----------
        kind : {"float", "int", "bool", "str"}
            The dtype family (ints may be stored unsigned; bools only as bools; floats as any
            float).
        shape : tuple, optional
            Required shape; ``None`` entries take any length.
        lo, hi : float, optional
            Inclusive range of every value (numbers only).
        finite : bool
            Floats must be finite.
        what : str
            What the values mean, for the message (e.g. "node indices").

        Returns
        -------
        ndarray
            The array (ints as int64, floats as float64).
        """
        if name not in self.arrays:
            raise self.fail(name, f"an array of {kind}s", "nothing (the array is missing)")
        a = self.arrays[name]
        exp = f"{what or 'an array'} of {kind}s" + (f" with shape {_shape_text(shape)}"
                                                     if shape is not None else "")
        if not isinstance(a, np.ndarray) or a.dtype.kind not in self._KINDS[kind]:
            raise self.fail(name, exp, f"dtype {getattr(a, 'dtype', type(a).__name__)}")
        if shape is not None and (a.ndim != len(shape) or any(
                s is not None and s != n for s, n in zip(shape, a.shape, strict=True))):
            raise self.fail(name, exp, f"shape {a.shape}")
        if kind == "float":
            a = a.astype(np.float64, copy=False)
            if finite and a.size and not np.all(np.isfinite(a)):
                bad = int(np.count_nonzero(~np.isfinite(a)))
                raise self.fail(name, "finite numbers", f"{bad} NaN or infinite value(s)")
        elif kind == "int":
            if a.dtype.kind == "u" and a.dtype.itemsize >= 8 and a.size \
                    and int(a.max()) > np.iinfo(np.int64).max:
                raise self.fail(name, exp, f"the value {int(a.max())}")
            a = a.astype(np.int64, copy=False)
        if kind in ("float", "int") and a.size:
            if lo is not None and a.min() < lo:
                raise self.fail(name, f"{what or 'values'} >= {lo:g}", _num(a.min()))
            if hi is not None and a.max() > hi:
                raise self.fail(name, f"{what or 'values'} <= {hi:g}", _num(a.max()))
        return a

    def meta_value(self, meta: dict, key: str, kind: type, *, lo: float | None = None,
                   hi: float | None = None, optional: bool = False, default: Any = None) -> Any:
        """``meta[key]`` checked to be a JSON value of ``kind`` (int, float, str, bool, dict,
        list) within ``[lo, hi]``; a missing optional key gives ``default``."""
        name = {float: "finite number", int: "whole number", str: "string",
                bool: "true or false", dict: "JSON object", list: "JSON list"}.get(
                    kind, kind.__name__)
        if key not in meta:
            if optional:
                return default
            raise self.fail(key, f"a {name}", "nothing (the field is missing)")
        v = meta[key]
        if kind is float:
            ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
        elif kind is int:
            ok = isinstance(v, int) and not isinstance(v, bool)
        else:
            ok = isinstance(v, kind)
        if not ok:
            raise self.fail(key, f"a {name}", _short(v))
        if lo is not None and v < lo or hi is not None and v > hi:
            rng = (f"from {lo:g} to {hi:g}" if lo is not None and hi is not None else
                   f">= {lo:g}" if lo is not None else f"<= {hi:g}")
            raise self.fail(key, f"a {name} {rng}", _short(v))
        return float(v) if kind is float else v


def _num(x: Any) -> str:
    x = x.item() if isinstance(x, np.generic) else x
    return f"{x:g}" if isinstance(x, float) else str(x)


def _shape_text(shape: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("any" if s is None else str(s) for s in shape) + \
        ("," if len(shape) == 1 else "") + ")"
