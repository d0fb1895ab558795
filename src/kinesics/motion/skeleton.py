"""The skeleton: joint names, hierarchy, offsets, End Sites and per-joint BVH channel layout."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from kinesics.errors import KinesicsError, SkeletonMismatchError

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
VALID_CHANNELS = POSITION_CHANNELS + ROTATION_CHANNELS


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A joint hierarchy as BVH describes it.

    Parameters
    ----------
    names : tuple of str
        Joint names, unique, in BVH file (depth-first) order; joint 0 is the root.
    parents : ndarray of int, shape (J,)
        Parent index of each joint, ``-1`` for the root; ``parents[j] < j``.
    offsets : ndarray, shape (J, 3)
        Rest offset of each joint from its parent, in the file's length unit.
    channels : tuple of tuple of str
        Per joint, the BVH channel names in file order (e.g. ``("Zrotation", "Xrotation",
        "Yrotation")``). Determines the rotation order and which translations are animated.
    end_site_parents : ndarray of int, shape (E,)
        Joint index owning each End Site.
    end_site_offsets : ndarray, shape (E, 3)
        End Site offsets (kept: they give the extremities' length).
    position_absolute : tuple of bool
        Per joint, for joints with position channels: ``True`` when the channel values are the
        joint's absolute local translation (they replace OFFSET; the shared ReActIdle files are
        like this), ``False`` when they are added to OFFSET. Ignored for joints without position
        channels. The BVH reader decides it from the data; the writer honours it, so a file is
        reproduced channel for channel.
    euler_reference : ndarray, shape (J, 3), optional
        Per joint, the Euler angles (radians) of its rotation channels in file order at frame 0
        of the file it was read from (zero-padded for joints with fewer than 3 rotation
        channels). A rotation has several Euler triples; the BVH writer starts from the one
        nearest to these, so that ``write(read(f))`` reproduces the file's values even where they
        lie outside the principal range. A hint only: ignored by :meth:`equals` and by the
        topology checks.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_site_parents: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    end_site_offsets: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    position_absolute: tuple[bool, ...] | None = None
    euler_reference: np.ndarray | None = None

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        J = len(names)
        parents = np.asarray(self.parents, dtype=np.int64).reshape(-1)
        offsets = np.asarray(self.offsets, dtype=float)
        if J == 0:
            raise KinesicsError("a skeleton needs at least one joint")
        if len(set(names)) != J:
            dup = next(n for n in names if names.count(n) > 1)
            raise KinesicsError(f"duplicate joint name {dup!r} in skeleton")
        if parents.shape != (J,):
            raise KinesicsError(f"parents must have shape ({J},), got {parents.shape}")
        if offsets.shape != (J, 3):
            raise KinesicsError(f"offsets must have shape ({J}, 3), got {offsets.shape}")
        if parents[0] != -1 or np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, J)):
            raise KinesicsError("parents must be -1 for joint 0 and point to an earlier joint")
        channels = tuple(tuple(str(c) for c in ch) for ch in self.channels)
        if len(channels) != J:
            raise KinesicsError(f"channels must list {J} joints, got {len(channels)}")
        for name, ch in zip(names, channels, strict=True):
            bad = [c for c in ch if c not in VALID_CHANNELS]
            if bad or len(set(ch)) != len(ch):
                raise KinesicsError(f"joint {name!r}: invalid channel list {ch}")
        esp = np.asarray(self.end_site_parents, dtype=np.int64).reshape(-1)
        eso = np.asarray(self.end_site_offsets, dtype=float).reshape(-1, 3)
        if esp.shape[0] != eso.shape[0] or np.any((esp < 0) | (esp >= J)):
            raise KinesicsError("end_site_parents and end_site_offsets disagree or are invalid")
        pa = self.position_absolute
        pa = tuple([True] * J) if pa is None else tuple(bool(x) for x in pa)
        if len(pa) != J:
            raise KinesicsError(f"position_absolute must list {J} joints, got {len(pa)}")
        ref = self.euler_reference
        if ref is not None:
            ref = np.asarray(ref, dtype=float)
            if ref.shape != (J, 3) or not np.all(np.isfinite(ref)):
                raise KinesicsError(f"euler_reference must be finite with shape ({J}, 3), "
                                    f"got {ref.shape}")
            object.__setattr__(self, "euler_reference", _frozen(ref))
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "parents", _frozen(parents))
        object.__setattr__(self, "offsets", _frozen(offsets))
        object.__setattr__(self, "channels", channels)
        object.__setattr__(self, "end_site_parents", _frozen(esp))
        object.__setattr__(self, "end_site_offsets", _frozen(eso))
        object.__setattr__(self, "position_absolute", pa)

    # ------------------------------------------------------------------ queries
    @property
    def n_joints(self) -> int:
        """Number of joints ``J``."""
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of the joint called ``name``."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KinesicsError(
                f"no joint named {name!r}; joints are: {', '.join(self.names)}"
            ) from None

    def children(self, j: int) -> list[int]:
        """Indices of the joints whose parent is ``j``."""
        return [int(c) for c in np.flatnonzero(self.parents == j)]

    def rotation_order(self, j: int) -> str:
        """Axis letters of joint ``j``'s rotation channels in file order (``""`` if none)."""
        return "".join(c[0] for c in self.channels[j] if c in ROTATION_CHANNELS)

    def has_position_channels(self, j: int) -> bool:
        """Whether joint ``j`` has any position channel."""
        return any(c in POSITION_CHANNELS for c in self.channels[j])

    @property
    def animated_translation(self) -> np.ndarray:
        """Bool mask ``(J,)`` of joints whose translation comes from channels (root included)."""
        return np.array([self.has_position_channels(j) for j in range(self.n_joints)])

    @property
    def n_channels(self) -> int:
        """Total number of BVH channels (values per frame row)."""
        return sum(len(c) for c in self.channels)

    def rest_positions(self) -> np.ndarray:
        """Global rest-pose positions ``(J, 3)`` from the offsets alone (root at its offset)."""
        pos = np.zeros((self.n_joints, 3))
        for j in range(self.n_joints):
            p = self.parents[j]
            pos[j] = self.offsets[j] + (pos[p] if p >= 0 else 0.0)
        return pos

    def size(self) -> float:
        """A length scale of the figure, in the file's unit: the rest-pose bounding-box diagonal
        over joints and End Sites (falls back to 1 for a degenerate skeleton).

        Thresholds that depend on size are expressed relative to this, never in metres.
        """
        pos = self.rest_positions()
        if len(self.end_site_parents):
            pos = np.vstack((pos, pos[self.end_site_parents] + self.end_site_offsets))
        d = float(np.linalg.norm(pos.max(axis=0) - pos.min(axis=0)))
        return d if d > 0 else 1.0

    # ------------------------------------------------------------------ comparison
    def topology_difference(self, other: Skeleton) -> str | None:
        """Describe the first difference in joint names or parents, or ``None`` if they agree."""
        if self.n_joints != other.n_joints:
            return f"{self.n_joints} joints vs {other.n_joints} joints"
        for j, (a, b) in enumerate(zip(self.names, other.names, strict=True)):
            if a != b:
                return f"joint {j} is {a!r} vs {b!r}"
        for j in range(self.n_joints):
            if self.parents[j] != other.parents[j]:
                pa = self.names[self.parents[j]] if self.parents[j] >= 0 else None
                pb = other.names[other.parents[j]] if other.parents[j] >= 0 else None
                return f"parent of {self.names[j]!r} is {pa!r} vs {pb!r}"
        return None

    def check_same_topology(self, other: Skeleton, what: str = "skeletons") -> None:
        """Raise :class:`SkeletonMismatchError` naming the first difference, if any."""
        diff = self.topology_difference(other)
        if diff is not None:
            raise SkeletonMismatchError(
                f"{what} do not share joint names and parents: {diff}. Takes of one graph or "
                "model must come from the same skeleton (offsets may differ)."
            )

    def max_offset_difference(self, other: Skeleton) -> float:
        """Largest per-joint offset distance (file units) between two same-topology skeletons."""
        self.check_same_topology(other)
        return float(np.max(np.linalg.norm(self.offsets - other.offsets, axis=1)))

    def equals(self, other: Skeleton, atol: float = 0.0) -> bool:
        """Full equality: topology, channels, modes, offsets and End Sites (within ``atol``)."""
        return (
            self.topology_difference(other) is None
            and self.channels == other.channels
            and self.position_absolute == other.position_absolute
            and np.allclose(self.offsets, other.offsets, atol=atol, rtol=0)
            and np.array_equal(self.end_site_parents, other.end_site_parents)
            and np.allclose(self.end_site_offsets, other.end_site_offsets, atol=atol, rtol=0)
        )
