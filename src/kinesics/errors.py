"""The one exception hierarchy of kinesics.

Every error a user can cause (bad file, bad argument, unfitted model) derives from
:class:`KinesicsError`. A message says what was expected, what was found, where, and what to do.
"""

from __future__ import annotations


class KinesicsError(Exception):
    """Base class of every error kinesics raises on purpose."""


class BVHError(KinesicsError):
    """A BVH file could not be read or written.

    Parameters
    ----------
    message : str
        What was expected and what was found.
    path : str or None
        The file, when known.
    line : int or None
        1-based line number in the file, when known.
    """

    def __init__(self, message: str, path: str | None = None, line: int | None = None):
        self.path = path
        self.line = line
        where = ""
        if path is not None:
            where = f"{path}:{line}: " if line is not None else f"{path}: "
        elif line is not None:
            where = f"line {line}: "
        super().__init__(f"{where}{message}")


class SkeletonMismatchError(KinesicsError):
    """Two motions that must share a skeleton do not."""


class AudioError(KinesicsError):
    """An audio file or stream could not be used."""


class CaptureError(KinesicsError):
    """A capture folder, take or sync event is unusable."""


class GraphError(KinesicsError):
    """A motion graph could not be built, loaded or walked."""


class ModelFileError(KinesicsError):
    """A saved graph or model file is damaged, truncated, foreign or of an unknown version."""


class NotFittedError(KinesicsError):
    """A learned component was used before ``fit``."""


class KinesicsWarning(UserWarning):
    """Something worked, but not as well as asked (e.g. an iteration stopped unconverged)."""
