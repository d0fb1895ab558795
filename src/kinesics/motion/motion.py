"""The Motion type: a take as arrays over frames and joints, and the operations on it."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from kinesics.errors import KinesicsError
from kinesics.motion import quat
from kinesics.motion.skeleton import Skeleton


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Motion:
    """Motion of one skeleton over frames.

    Parameters
    ----------
    skeleton : Skeleton
        The joint hierarchy.
    translations : ndarray, shape (F, J, 3)
        Local translation of every joint in its parent's frame, in the file's length unit.
        Column 0 is the root position in world space. Joints without position channels hold
        their skeleton offset; joints with position channels hold the (absolute) animated
        translation, so such channels are pose data like rotations.
    rotations : ndarray, shape (F, J, 4)
        Local unit quaternions ``(w, x, y, z)``.
    fps : float
        Frames per second (a float: 1 / 0.041667 is not 24).
    channel_angles : ndarray, shape (F, J, 3), optional
        The Euler angles (radians) each frame's rotations were read from: per joint, its
        rotation channel values in file order, zero-padded for joints with fewer than three.
        A rotation has several Euler triples; the BVH writer writes these where they still
        give the frame's rotation, so that ``write(read(f))`` keeps every value of ``f``, also
        those another tool wrote outside the principal range or on the other Euler branch.
        Kept by slicing and :meth:`with_skeleton`; dropped by everything that makes new
        rotations (a new Motion made from arrays has none).

    Notes
    -----
    Frozen: arrays are read-only and every operation returns a new Motion.
    World axes: Y is up, the floor is the X-Z plane (the BVH convention).
    """

    skeleton: Skeleton
    translations: np.ndarray
    rotations: np.ndarray
    fps: float
    channel_angles: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.translations, dtype=float)
        r = np.asarray(self.rotations, dtype=float)
        J = self.skeleton.n_joints
        if t.ndim != 3 or t.shape[1:] != (J, 3):
            raise KinesicsError(f"translations must have shape (F, {J}, 3), got {t.shape}")
        if r.shape != t.shape[:2] + (4,):
            raise KinesicsError(f"rotations must have shape {t.shape[:2] + (4,)}, got {r.shape}")
        fps = float(self.fps)
        if not np.isfinite(fps) or fps <= 0:
            raise KinesicsError(f"fps must be a positive number, got {self.fps!r}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(r))):
            raise KinesicsError("motion holds non-finite values (NaN or infinity)")
        if self.channel_angles is not None:
            a = np.asarray(self.channel_angles, dtype=float)
            if a.shape != t.shape or not np.all(np.isfinite(a)):
                raise KinesicsError(f"channel_angles must be finite with shape {t.shape}, got "
                                    f"{a.shape}")
            object.__setattr__(self, "channel_angles", _frozen(a))
        object.__setattr__(self, "translations", _frozen(t))
        object.__setattr__(self, "rotations", _frozen(r))
        object.__setattr__(self, "fps", fps)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_root(cls, skeleton: Skeleton, root_pos: np.ndarray, rotations: np.ndarray,
                  fps: float) -> Motion:
        """Build a Motion from root positions ``(F, 3)``; other joints take their offsets."""
        root_pos = np.asarray(root_pos, dtype=float)
        F = root_pos.shape[0]
        t = np.broadcast_to(skeleton.offsets, (F, skeleton.n_joints, 3)).copy()
        t[:, 0] = root_pos
        return cls(skeleton, t, rotations, fps)

    # ------------------------------------------------------------------ basic properties
    @property
    def n_frames(self) -> int:
        """Number of frames ``F``."""
        return int(self.translations.shape[0])

    @property
    def n_joints(self) -> int:
        """Number of joints ``J``."""
        return self.skeleton.n_joints

    @property
    def frame_time_s(self) -> float:
        """Seconds per frame."""
        return 1.0 / self.fps

    @property
    def duration_s(self) -> float:
        """Length in seconds, ``F / fps`` (each frame covers one frame time)."""
        return self.n_frames / self.fps

    @property
    def root_pos(self) -> np.ndarray:
        """Root position per frame, shape ``(F, 3)``."""
        return self.translations[:, 0]

    def __len__(self) -> int:
        return self.n_frames

    # ------------------------------------------------------------------ slicing / joining
    def __getitem__(self, key: slice | np.ndarray | Sequence[int]) -> Motion:
        """Frames selected by a slice or an index array, as a new Motion.

        An integer ``k`` gives the one-frame Motion of frame ``k`` (negative counts from the
        end); out of range raises ``IndexError``.
        """
        if isinstance(key, int | np.integer):
            k = int(key)
            if not -self.n_frames <= k < self.n_frames:
                raise IndexError(f"frame {k} out of range for a motion of {self.n_frames} frames")
            k %= self.n_frames
            key = slice(k, k + 1)
        ang = None if self.channel_angles is None else self.channel_angles[key]
        return Motion(self.skeleton, self.translations[key], self.rotations[key], self.fps, ang)

    def slice(self, start: int, stop: int) -> Motion:
        """Frames ``start`` to ``stop - 1``."""
        return self[start:stop]

    def with_skeleton(self, skeleton: Skeleton) -> Motion:
        """The same pose data on another skeleton of the same topology.

        Joints without position channels take the new skeleton's offsets; animated translations
        (root and joints with position channels) are kept, since they are pose data.
        """
        self.skeleton.check_same_topology(skeleton)
        t = self.translations.copy()
        fixed = ~_animated_components(skeleton)  # (J, 3): per axis, not per joint
        t[:, fixed] = skeleton.offsets[fixed]
        if skeleton.channels != self.skeleton.channels:
            return Motion(skeleton, t, self.rotations, self.fps)
        return Motion(skeleton, t, self.rotations, self.fps, self.channel_angles)

    # ------------------------------------------------------------------ kinematics
    def forward_kinematics(self) -> tuple[np.ndarray, np.ndarray]:
        """Global joint positions ``(F, J, 3)`` and rotations ``(F, J, 4)``, all frames at once."""
        return forward_kinematics(self.skeleton, self.translations, self.rotations)

    def global_positions(self) -> np.ndarray:
        """Global joint positions ``(F, J, 3)``."""
        return self.forward_kinematics()[0]

    def end_site_positions(self) -> np.ndarray:
        """Global End Site positions ``(F, E, 3)``."""
        pos, rot = self.forward_kinematics()
        sk = self.skeleton
        return pos[:, sk.end_site_parents] + quat.rotate(rot[:, sk.end_site_parents],
                                                         sk.end_site_offsets)

    def angular_velocity(self) -> np.ndarray:
        """Local joint angular velocity ``(F, J, 3)`` in rad/s (rotation vector per second).

        Central differences inside, one-sided at the ends; a single frame gives zeros.
        """
        return angular_velocity(self.rotations, self.fps)

    def root_velocity(self) -> np.ndarray:
        """Root linear velocity ``(F, 3)`` in file units per second (central differences)."""
        if self.n_frames < 2:
            return np.zeros((self.n_frames, 3))
        return np.gradient(self.root_pos, axis=0) * self.fps

    # ------------------------------------------------------------------ resampling
    def resample(self, fps: float, n_frames: int | None = None) -> Motion:
        """Resample to another frame rate (linear for translations, slerp for rotations).

        Frame ``k`` of the result is the pose at time ``k / fps``. By default the result has
        ``round(F * fps / self.fps)`` frames, i.e. the same duration.
        """
        fps = float(fps)
        if not np.isfinite(fps) or fps <= 0:
            raise KinesicsError(f"target fps must be a positive number, got {fps!r}")
        if n_frames is None:
            n_frames = max(1, int(round(self.n_frames * fps / self.fps)))
        times = np.arange(n_frames) / fps
        return self.sample(times, fps)

    def sample(self, times_s: np.ndarray, fps: float | None = None) -> Motion:
        """Poses at arbitrary times (seconds from frame 0), clamped to the take's range."""
        F = self.n_frames
        if F == 0:
            raise KinesicsError("cannot sample an empty motion")
        x = np.clip(np.asarray(times_s, dtype=float) * self.fps, 0.0, F - 1)
        i0 = np.floor(x).astype(np.int64)
        i0 = np.minimum(i0, max(F - 2, 0))
        i1 = np.minimum(i0 + 1, F - 1)
        a = (x - i0)[:, None]
        t = self.translations[i0] * (1 - a[..., None]) + self.translations[i1] * a[..., None]
        r = quat.slerp(self.rotations[i0], self.rotations[i1], a)
        return Motion(self.skeleton, t, r, self.fps if fps is None else fps)


def _animated_components(skeleton: Skeleton) -> np.ndarray:
    """Bool ``(J, 3)``: which translation components come from position channels."""
    out = np.zeros((skeleton.n_joints, 3), dtype=bool)
    for j, ch in enumerate(skeleton.channels):
        for c in ch:
            if c.endswith("position"):
                out[j, "XYZ".index(c[0])] = True
    return out


def forward_kinematics(skeleton: Skeleton, translations: np.ndarray,
                       rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Global positions ``(..., J, 3)`` and rotations ``(..., J, 4)`` of local poses.

    Vectorised over all leading (frame) axes; one step per joint down the hierarchy.
    """
    parents = skeleton.parents
    gpos = np.empty(translations.shape)
    grot = np.empty(rotations.shape)
    for j in range(skeleton.n_joints):
        p = parents[j]
        if p < 0:
            gpos[..., j, :] = translations[..., j, :]
            grot[..., j, :] = rotations[..., j, :]
        else:
            grot[..., j, :] = quat.mul(grot[..., p, :], rotations[..., j, :])
            gpos[..., j, :] = gpos[..., p, :] + quat.rotate(grot[..., p, :],
                                                            translations[..., j, :])
    return gpos, grot


def rotation_steps(motion: Motion) -> np.ndarray:
    """Per-frame change of every joint's local rotation, radians, shape ``(F-1, J)``: the
    angle from frame ``f`` to frame ``f + 1`` (the one definition of a "per-frame rotation
    change" used by the graph's pop filter, the walk figures and the evaluation)."""
    r = motion.rotations
    return quat.angle_between(r[:-1], r[1:])


def angular_velocity(rotations: np.ndarray, fps: float) -> np.ndarray:
    """Angular velocity ``(F, J, 3)`` in rad/s of local rotations ``(F, J, 4)`` at ``fps``."""
    F = rotations.shape[0]
    out = np.zeros(rotations.shape[:-1] + (3,))
    if F < 2:
        return out
    q = quat.make_continuous(rotations, axis=0)
    fwd = quat.to_rotvec(quat.mul(quat.conj(q[:-1]), q[1:])) * fps  # (F-1, J, 3)
    out[0] = fwd[0]
    out[-1] = fwd[-1]
    if F > 2:
        out[1:-1] = 0.5 * (fwd[:-1] + fwd[1:])
    return out


def concatenate(motions: Sequence[Motion]) -> Motion:
    """Join motions end to end (same skeleton topology and fps); the first one's skeleton wins.

    No blending and no root alignment: this is plain frame concatenation.
    """
    if not motions:
        raise KinesicsError("nothing to concatenate")
    first = motions[0]
    for m in motions[1:]:
        first.skeleton.check_same_topology(m.skeleton, "motions to concatenate")
        if abs(m.fps - first.fps) > 1e-9 * first.fps:
            raise KinesicsError(f"cannot concatenate motions at {first.fps} and {m.fps} fps")
    parts = [m if m.skeleton is first.skeleton else m.with_skeleton(first.skeleton)
             for m in motions]
    return Motion(first.skeleton, np.concatenate([m.translations for m in parts]),
                  np.concatenate([m.rotations for m in parts]), first.fps)
