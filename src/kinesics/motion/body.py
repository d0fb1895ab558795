"""Where a skeleton's torso, head and arms are, and which way it faces.

Behaviours (lean, nod, fidget) are defined on body *roles* (torso, neck, head, shoulders, arms)
in the body's own axes (forward, up, left), so that one definition drives the built-in figure
and any real skeleton. This module finds the roles from joint names and rest geometry
(:func:`find_body_map`, overridable with a ``joint_map``) and estimates the facing direction of
the rest pose (:func:`facing_direction`).

Assumptions (documented because they decide what "forward" means):

- Y is up (the BVH and kinesics convention).
- In the rest pose (all joint rotations zero) the character faces along the horizontal
  direction in which its toes point: the horizontal part of the End Site offsets of the
  lowest End Sites (the feet) gives it. Without foot End Sites, joints whose names say left or
  right give the left-right axis and forward = left x up. Failing both, +Z (the common BVH
  convention) is assumed.
- Every joint's local frame in the rest pose is the world frame (true of BVH by definition), so
  a rotation about a rest-pose world axis, applied after a joint's own local rotation, is a
  rotation about that axis *as the joint currently sits*: pitch about the body's left axis is
  a forward bend whatever the heading of the take.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from kinesics.errors import KinesicsError
from kinesics.motion.skeleton import Skeleton

UP = np.array([0.0, 1.0, 0.0])

ROLES = ("torso", "neck", "head", "shoulder_l", "shoulder_r", "upper_arm_l", "upper_arm_r",
         "forearm_l", "forearm_r", "hand_l", "hand_r")
SIDE_ROLES = ROLES[3:]

_TOKEN_RE = re.compile(r"[A-Z]?[a-z]+|[A-Z]+(?![a-z])|\d+")
_FINGER = ("thumb", "index", "middle", "ring", "pinky", "finger", "little")
_NOT_HEAD = ("end", "top", "nub", "site")


def _side_of_name(name: str) -> int:
    """+1 for a name that says left, -1 for right, 0 when it says neither (or both).

    Tokens are split at punctuation and camel case: ``shoulder.L``, ``LeftArm``, ``l_hand``.
    """
    tokens = {t.lower() for t in _TOKEN_RE.findall(name)}
    left = bool(tokens & {"l", "left"})
    right = bool(tokens & {"r", "right"})
    return int(left) - int(right)


def facing_direction(skeleton: Skeleton) -> np.ndarray:
    """Horizontal unit forward direction ``(3,)`` of the rest pose.

    From the feet's End Sites (toes point forward) when they give a clear direction, else from
    left/right joint names (forward = left x up), else ``+Z``. See the module notes.
    """
    size = skeleton.size()
    rest = skeleton.rest_positions()
    if len(skeleton.end_site_parents):
        ends = rest[skeleton.end_site_parents] + skeleton.end_site_offsets
        allpos = np.vstack((rest, ends))
        floor, top = allpos[:, 1].min(), allpos[:, 1].max()
        low = ends[:, 1] - floor < 0.15 * max(top - floor, 1e-12)
        if np.any(low):
            v = skeleton.end_site_offsets[low].sum(axis=0)
            v[1] = 0.0
            n = float(np.linalg.norm(v))
            if n > 0.02 * size * max(1, int(low.sum())) / 2:
                return v / n
    sides = np.array([_side_of_name(n) for n in skeleton.names])
    if np.any(sides > 0) and np.any(sides < 0):
        left = rest[sides > 0].mean(axis=0) - rest[sides < 0].mean(axis=0)
        f = np.cross(left, UP)
        f[1] = 0.0
        n = float(np.linalg.norm(f))
        if n > 1e-6 * size:
            return f / n
    return np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class BodyMap:
    """Joint indices of the body roles of one skeleton, and its rest-pose body axes.

    Attributes
    ----------
    torso : tuple of int
        Spine/chest joints from the hips up to (not including) the neck; at least one.
    neck : tuple of int
        Neck joints (possibly empty).
    head : int
        The head joint (its position is the base of the skull).
    side : dict
        Role name (``"shoulder_l"``, ``"upper_arm_r"``, ``"hand_l"``, ...) -> joint index, for
        the roles found.
    forward, up, left : ndarray, shape (3,)
        Unit rest-pose body axes in world coordinates (``left = up x forward``).
    bone_dir : ndarray, shape (J, 3)
        Unit rest direction of each joint's bone (towards its children / End Sites).
    """

    torso: tuple[int, ...]
    neck: tuple[int, ...]
    head: int
    side: dict[str, int] = field(default_factory=dict)
    forward: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    up: np.ndarray = field(default_factory=lambda: UP.copy())
    left: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    bone_dir: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def names(self, skeleton: Skeleton) -> dict[str, str | tuple[str, ...]]:
        """The map as joint names (same form a ``joint_map`` argument takes)."""
        out: dict[str, str | tuple[str, ...]] = {
            "torso": tuple(skeleton.names[j] for j in self.torso),
            "neck": tuple(skeleton.names[j] for j in self.neck),
            "head": skeleton.names[self.head],
        }
        out.update({k: skeleton.names[v] for k, v in self.side.items()})
        return out


def _bone_dirs(skeleton: Skeleton) -> np.ndarray:
    J = skeleton.n_joints
    acc = np.zeros((J, 3))
    np.add.at(acc, skeleton.parents[1:], skeleton.offsets[1:])
    if len(skeleton.end_site_parents):
        np.add.at(acc, skeleton.end_site_parents, skeleton.end_site_offsets)
    n = np.linalg.norm(acc, axis=1)
    own = skeleton.offsets
    own_n = np.linalg.norm(own, axis=1)
    out = np.where((n > 1e-9)[:, None], acc / np.maximum(n, 1e-300)[:, None],
                   own / np.maximum(own_n, 1e-300)[:, None])
    out[(n <= 1e-9) & (own_n <= 1e-9)] = UP
    return out


def _depths(skeleton: Skeleton) -> np.ndarray:
    d = np.zeros(skeleton.n_joints, dtype=np.int64)
    for j in range(1, skeleton.n_joints):
        d[j] = d[skeleton.parents[j]] + 1
    return d


def _ancestors(skeleton: Skeleton, j: int) -> list[int]:
    """Ancestors of ``j`` from the root down (``j`` excluded)."""
    out = []
    p = int(skeleton.parents[j])
    while p >= 0:
        out.append(p)
        p = int(skeleton.parents[p])
    return out[::-1]


def _find_head(skeleton: Skeleton, depth: np.ndarray) -> int | None:
    low = [n.lower() for n in skeleton.names]
    for test in (lambda s: "head" in s and not any(w in s for w in _NOT_HEAD),
                 lambda s: "face" in s, lambda s: "skull" in s):
        cands = [j for j, s in enumerate(low) if j > 0 and test(s)]
        if cands:
            return min(cands, key=lambda j: (depth[j], j))
    return None


def _arm_role(name: str) -> str | None:
    s = name.lower()
    if any(w in s for w in _FINGER):
        return None
    if "forearm" in s or "lowerarm" in s or "lower_arm" in s or "elbow" in s:
        return "forearm"
    if "hand" in s or "wrist" in s:
        return "hand"
    if "shoulder" in s or "clavicle" in s or "collar" in s:
        return "shoulder"
    if "arm" in s or "humerus" in s:
        return "upper_arm"
    return None


def _resolve(skeleton: Skeleton, role: str, value: str | Sequence[str]) -> tuple[int, ...]:
    if isinstance(value, str):
        value = (value,)
    return tuple(skeleton.index(str(v)) for v in value)


def find_body_map(skeleton: Skeleton,
                  joint_map: Mapping[str, str | Sequence[str]] | None = None) -> BodyMap:
    """Find the body roles of ``skeleton`` by joint names and rest geometry.

    Parameters
    ----------
    skeleton : Skeleton
        Any skeleton, Y up.
    joint_map : mapping, optional
        Overrides per role: ``{"torso": ["spine", "chest"], "neck": "neck", "head": "head",
        "shoulder_l": ..., "upper_arm_l": ..., "forearm_l": ..., "hand_l": ..., (and _r)}``.
        Roles not given are found by the heuristics; an empty list/None disables a side role.

    Returns
    -------
    BodyMap

    Raises
    ------
    KinesicsError
        When no head joint or no spine joint between the root and the head can be found, or
        ``joint_map`` names an unknown role or joint.

    Notes
    -----
    Head: the shallowest joint named like ``head`` (not ``...end``/``top``), else ``face``, else
    ``skull``. Neck: the head's ancestors named ``neck`` (else the head's parent, when there is
    room). Torso: the remaining ancestors between the root and the neck. Arms: joints above the
    torso's first joint named shoulder/clavicle/collar, (upper) arm, forearm/lowerarm/elbow,
    hand/wrist (finger joints skipped); left or right by the side of the body they lie on in
    the rest pose.
    """
    joint_map = dict(joint_map or {})
    unknown = sorted(set(joint_map) - set(ROLES))
    if unknown:
        raise KinesicsError(f"joint_map has unknown role(s) {unknown}; roles are {list(ROLES)}")
    depth = _depths(skeleton)
    fwd = facing_direction(skeleton)
    left = np.cross(UP, fwd)
    left /= np.linalg.norm(left)
    names = skeleton.names
    hint = ("pass joint_map={'torso': [...], 'neck': [...], 'head': ...} to name them; joints "
            f"are: {', '.join(names)}")

    if "head" in joint_map:
        hv = _resolve(skeleton, "head", joint_map["head"])
        if len(hv) != 1:
            raise KinesicsError(f"joint_map['head'] must name one joint, got {hv}")
        head = hv[0]
    else:
        found = _find_head(skeleton, depth)
        if found is None:
            raise KinesicsError(f"no head joint found (a joint named head/face/skull); {hint}")
        head = found
    anc = [a for a in _ancestors(skeleton, head) if a != 0]
    if "neck" in joint_map:
        neck = _resolve(skeleton, "neck", joint_map["neck"] or ())
    else:
        neck = tuple(a for a in anc if "neck" in names[a].lower())
        if not neck and len(anc) >= 2:
            neck = (anc[-1],)
    if "torso" in joint_map:
        torso = _resolve(skeleton, "torso", joint_map["torso"] or ())
    else:
        first_neck = min((anc.index(n) for n in neck if n in anc), default=len(anc))
        torso = tuple(anc[:first_neck])
    if not torso:
        raise KinesicsError(
            f"no spine joint found between the root {names[0]!r} and the head {names[head]!r}; "
            + hint)

    side: dict[str, int] = {}
    rest = skeleton.rest_positions()
    centre = rest[torso[0]]
    above = set()
    for j in range(skeleton.n_joints):
        if torso[0] in _ancestors(skeleton, j):
            above.add(j)
    head_chain = set(anc) | {head}
    size = skeleton.size()
    bone = _bone_dirs(skeleton)
    cands: dict[str, list[int]] = {}
    for j in sorted(above - head_chain):
        role = _arm_role(names[j])
        if role is None:
            continue
        # The name decides when it says left or right; else the side of the body the joint
        # lies on; at the midline (a shoulder joint at the neck) the side its bone points to.
        s = float(_side_of_name(names[j]))
        if s == 0:
            s = float(np.dot(rest[j] - centre, left))
            if abs(s) < 0.01 * size:
                s = float(np.dot(bone[j], left))
                if abs(s) < 0.1:
                    continue
        cands.setdefault(f"{role}_{'l' if s > 0 else 'r'}", []).append(j)
    for role, js in cands.items():
        side[role] = min(js, key=lambda j: (depth[j], j))
    for role in SIDE_ROLES:
        if role in joint_map:
            v = joint_map[role]
            if v is None or (not isinstance(v, str) and len(v) == 0):
                side.pop(role, None)
            else:
                idx = _resolve(skeleton, role, v)
                if len(idx) != 1:
                    raise KinesicsError(f"joint_map[{role!r}] must name one joint, got {v!r}")
                side[role] = idx[0]
    return BodyMap(torso=tuple(int(t) for t in torso), neck=tuple(int(n) for n in neck),
                   head=int(head), side=side, forward=fwd, up=UP.copy(), left=left,
                   bone_dir=bone)


def head_angles(motion, joint_map: Mapping[str, str | Sequence[str]] | None = None
                ) -> np.ndarray:
    """Head direction relative to the upper torso per frame, radians, shape ``(F, 3)``.

    Columns, all from the rig's own forward kinematics (the head's rest forward and up
    directions, rotated by its global rotation, measured in the frame of the upper torso's
    rotated rest forward, up and left):

    - ``pitch``: positive when the face turns down (a down-nod), negative for a chin lift;
    - ``yaw``: positive when the face turns to the body's left (a shake swings both ways);
    - ``roll``: positive when the head tips towards the body's left shoulder (a tilt).

    Parameters
    ----------
    motion : Motion
    joint_map : mapping, optional
        Role overrides for :func:`find_body_map`.
    """
    from kinesics.motion import quat

    bm = find_body_map(motion.skeleton, joint_map)
    _, rot = motion.forward_kinematics()
    head = rot[:, bm.head]
    v = quat.rotate(head, bm.forward)
    w = quat.rotate(head, bm.up)
    top = rot[:, bm.torso[-1]]
    f = quat.rotate(top, bm.forward)
    u = quat.rotate(top, bm.up)
    left = quat.rotate(top, bm.left)
    vf, vu, vl = (np.sum(v * a, axis=1) for a in (f, u, left))
    pitch = np.arctan2(-vu, vf)
    yaw = np.arctan2(vl, vf)
    roll = np.arctan2(np.sum(w * left, axis=1), np.sum(w * u, axis=1))
    return np.stack([pitch, yaw, roll], axis=1)


def head_pitch(motion, joint_map: Mapping[str, str | Sequence[str]] | None = None,
               relative: bool = True) -> np.ndarray:
    """Head pitch per frame, radians, positive when looking down.

    The head's rest forward direction, rotated by the head's global rotation, measured in the
    sagittal frame of the upper torso (its rotated rest forward and up) when ``relative`` (the
    default: a nod is the head moving on the body, and a whole-torso lean is not a nod; the
    first column of :func:`head_angles`), else against the world horizontal.

    Parameters
    ----------
    motion : Motion
    joint_map : mapping, optional
        Role overrides for :func:`find_body_map`.

    Returns
    -------
    ndarray, shape (F,)
    """
    from kinesics.motion import quat

    if relative:
        return head_angles(motion, joint_map)[:, 0]
    bm = find_body_map(motion.skeleton, joint_map)
    _, rot = motion.forward_kinematics()
    v = quat.rotate(rot[:, bm.head], bm.forward)
    return -np.arcsin(np.clip(v @ bm.up, -1.0, 1.0))


def tophat(signal: np.ndarray, fps: float, window_s: float = 1.0) -> np.ndarray:
    """White top-hat of a 1-D signal: the signal minus its grey opening over ``window_s``.

    The opening follows monotone changes exactly (a slow drift or a posture change leaves
    nothing) and cuts off every peak narrower than the window, so a brief excursion (a nod)
    stands out at its full height even on a sloping background. Result >= 0, shape of
    ``signal``.
    """
    from scipy.ndimage import grey_opening

    if not (np.isfinite(window_s) and window_s > 0):
        raise KinesicsError(f"window_s must be a positive number, got {window_s!r}")
    p = np.asarray(signal, dtype=float)
    w = max(3, int(round(window_s * fps)) | 1)
    return p - grey_opening(p, size=w, mode="nearest")
