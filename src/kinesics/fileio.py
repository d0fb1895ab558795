"""File output that never leaves half a file, and the one container format for saved objects.

Every file kinesics writes goes through :func:`atomic_write`: data lands in a temporary file in
the target's folder and is renamed over the target only when complete.

Graphs and models are saved with :func:`save_archive`: a NumPy ``.npz`` (zip) holding plain
arrays plus one JSON header (kind, format version, metadata). It is read with
``allow_pickle=False`` and checked before use; nothing is ever pickled.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

from kinesics.errors import KinesicsError, ModelFileError

_HEADER = "__header__"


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

_MAGIC = "kinesics"


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", **kwargs: Any) -> Iterator[IO]:
    """Open a temporary file beside ``path``; rename it to ``path`` only if the block succeeds.

    On any exception the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise KinesicsError(f"cannot write {path}: folder {folder} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    # mkstemp creates the file private (0600); give it the permissions an ordinary new file
    # gets (0666 less the umask), so that graphs, models and BVH files can be shared
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def settings_from_dict(cls: type, d: Any, what: str, error: type[KinesicsError] = KinesicsError):
    """A settings dataclass ``cls`` from a JSON object, as read back from a saved file.

    Raises ``error`` naming ``what`` for a non-object, for unknown keys (a newer kinesics wrote
    them) and for values the dataclass refuses.
    """
    import dataclasses

    if not isinstance(d, dict):
        raise error(f"{what} must be a JSON object, got {d!r}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise error(f"unknown {what} {unknown} (made by a newer kinesics?); known: "
                    f"{', '.join(sorted(names))}")
    try:
        return cls(**d)
    except (TypeError, ValueError) as exc:
        raise error(f"bad {what} ({exc})") from None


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
        if a.dtype == object:
            raise KinesicsError(f"array {name!r} has dtype object; it cannot be saved safely")
        payload[name] = a
    if _HEADER in payload:
        raise KinesicsError(f"array name {_HEADER!r} is reserved")
    payload[_HEADER] = np.frombuffer(json.dumps(header).encode("utf-8"), dtype=np.uint8)
    with atomic_write(path, "wb") as fh:
        np.savez_compressed(fh, **payload)


def load_archive(path: str | os.PathLike, kind: str,
                 versions: tuple[int, ...]) -> tuple[dict[str, Any], dict[str, np.ndarray], int]:
    """Load a file written by :func:`save_archive`, refusing anything else clearly.

    Returns
    -------
    meta : dict
    arrays : dict of str to ndarray
    version : int
        The file's format version (one of ``versions``).

    Raises
    ------
    ModelFileError
        The file is missing, truncated, damaged, of another kind or of an unknown version.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: no such file")
    what = f"{path}: not a kinesics {kind} file"
    if not zipfile.is_zipfile(path):
        # checked first: np.load would otherwise try other formats (and suggest unpickling)
        raise ModelFileError(f"{what} (it is not a kinesics archive, or it is truncated)")
    try:
        with np.load(path, allow_pickle=False) as z:
            if _HEADER not in z.files:
                raise ModelFileError(f"{what} (no kinesics header)")
            header = json.loads(bytes(z[_HEADER]).decode("utf-8"))
            arrays = {k: z[k] for k in z.files if k != _HEADER}
    except ModelFileError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError, UnicodeDecodeError,
            zipfile.LargeZipFile) as exc:
        raise ModelFileError(f"{what}, or it is damaged or truncated ({exc})") from None
    if not isinstance(header, dict) or header.get("magic") != _MAGIC:
        raise ModelFileError(f"{what} (bad header)")
    if header.get("kind") != kind:
        raise ModelFileError(f"{path}: holds a kinesics {header.get('kind')!r} file, "
                             f"expected a {kind!r} file")
    version = header.get("version")
    if version not in versions:
        raise ModelFileError(
            f"{path}: {kind} file format version {version!r} is not supported by this kinesics "
            f"(it reads version {', '.join(map(str, versions))}); re-create it or upgrade kinesics"
        )
    return header.get("meta", {}), arrays, int(version)


def require(arrays: dict[str, np.ndarray], path: str | os.PathLike, names: list[str]) -> None:
    """Raise :class:`ModelFileError` if any of ``names`` is missing from a loaded archive."""
    missing = [n for n in names if n not in arrays]
    if missing:
        raise ModelFileError(f"{path}: damaged file, missing {', '.join(missing)}")
