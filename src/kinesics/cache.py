"""The user's cache folder, and small facts that are costly to establish and remembered there.

The folder is ``$XDG_CACHE_HOME/kinesics``, else ``~/.cache/kinesics``. A fact is a JSON value
under a key that names everything it depends on (software versions, settings, the source of
the code that established it), so a stale fact is never read: a changed key is a new fact.
The cache is an optimisation only: a folder that cannot be read or written costs the time of
establishing the fact again, never an error.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path
from typing import Any

__all__ = ["cache_root", "recall", "remember"]

#: Most facts one file keeps (the oldest go first): keys change with versions and settings.
_MAX_FACTS = 256


def cache_root() -> Path:
    """``$XDG_CACHE_HOME/kinesics``, else ``~/.cache/kinesics``."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "kinesics"


def _read(path: Path) -> dict[str, Any]:
    try:
        with open(path, encoding="utf-8") as fh:
            facts = json.load(fh)
    except (OSError, ValueError):
        return {}
    return facts if isinstance(facts, dict) else {}


def recall(name: str, key: str) -> Any | None:
    """The fact stored under ``key`` in the cache file ``name`` (a JSON value), else ``None``."""
    return _read(cache_root() / name).get(key)


def remember(name: str, key: str, value: Any) -> None:
    """Store ``value`` (JSON) under ``key`` in the cache file ``name``: written to a temporary
    file and renamed into place, so readers see the old facts or the new ones, never half."""
    import tempfile

    root = cache_root()
    path = root / name
    with contextlib.suppress(OSError, TypeError, ValueError):
        root.mkdir(parents=True, exist_ok=True)
        facts = _read(path)
        facts.pop(key, None)
        facts[key] = value
        while len(facts) > _MAX_FACTS:
            facts.pop(next(iter(facts)))
        fd, tmp = tempfile.mkstemp(prefix=f".{name}.", dir=root)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                json.dump(facts, fh)
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
