"""VMC (Virtual Motion Capture protocol) output: pose frames as OSC over UDP.

A VMC receiver (VSeeFace, VMC4U/EVMC4U in Unity, VNyan, Warudo, ...) drives a Unity humanoid
avatar from ``/VMC/Ext/Root/Pos``, one ``/VMC/Ext/Bone/Pos`` per humanoid bone, ``/VMC/Ext/OK``
and ``/VMC/Ext/T`` (https://protocol.vmc.info). This module maps the capture skeleton's joints
to Unity's ``HumanBodyBones`` names (:func:`vmc_bone_map`), turns each frame into those bones'
local rotations on a T-pose avatar in Unity's axes (:class:`VmcRetarget`), and sends them
(:class:`VmcSender`, python-osc).

Bone map (documented default, overridable)
------------------------------------------
``Hips`` is the root joint. :func:`kinesics.motion.body.find_body_map` finds the torso chain,
neck, head and arms by joint names and rest geometry: the torso joints become ``Spine``,
``Chest``, ``UpperChest`` (one joint: Spine; two: Spine, Chest; three or more: the first,
the second-last and the last), the first neck joint ``Neck``, the head ``Head``, and the arm
roles ``Left/RightShoulder``, ``...UpperArm``, ``...LowerArm``, ``...Hand``. Legs are found by
name among the joints below the root that are not in the upper body: ``thigh``, ``upleg``,
``upperleg``, ``femur`` -> ``...UpperLeg``; ``shin``, ``calf``, ``knee``, ``lowerleg``,
``leg`` -> ``...LowerLeg``; ``foot``, ``ankle`` -> ``...Foot``; ``toe``, ``toes``,
``toebase`` -> ``...Toes``; the side from ``left``/``l``/``right``/``r`` name tokens (``thigh.L``,
``LeftUpLeg``, ``r_foot``), else from which side of the body the joint lies on. On the shared
ReActIdle rig this gives Hips=pelvis, Spine=spine, Chest=spine.001, Neck=neck, Head=face,
shoulder/upper_arm/forearm.L/R, thigh/shin/foot.L/R (no hands: the rig has none). Overrides
are ``{"UnityBone": "joint name" | null}`` (null drops a bone).

Conventions
-----------
kinesics (like BVH) is right-handed, Y up; Unity is left-handed, Y up, an avatar facing +Z with
its left hand at -X. Before the change of handedness every pose is turned about Y so that the
capture's rest-pose facing direction (:func:`kinesics.motion.body.facing_direction`) becomes
+Z. The change of handedness mirrors X: a position ``(x, y, z)`` becomes ``(-x, y, z)`` and a
rotation quaternion ``(w, x, y, z)`` becomes ``(w, x, -y, -z)`` (sent as ``x, y, z, w``).

VMC bone rotations are *local* rotations of a T-pose avatar whose bones have identity rest
rotations (what VRM-normalised avatars are). A capture whose rest pose is not a T-pose (the
built-in figure's arms hang down) is corrected per bone: a rest correction ``R_b`` turns the
T-pose direction of the bone (up for the spine, neck; sideways for shoulders and arms; down
for legs) onto the capture's rest direction of that bone (towards the joint of its mapped
child), and the avatar's local rotation is ``R_p^-1 G_p^-1 G_b R_b`` for the capture's global
rotations ``G`` of the bone and its mapped parent. Hips, head, hands, feet and toes take the
correction of their parent (their rest direction is ambiguous: a head whose End Site points
forward). Bone positions are the rest offsets from the mapped parent in that frame (receivers
mostly use rotations only); ``Hips`` carries the root's current position. Lengths are sent in
the capture's unit times ``scale`` (VMC expects metres; the shared data is in metres).
``/VMC/Ext/Root/Pos`` is the avatar's root at the origin with no rotation (the motion is in
``Hips``). ``/VMC/Ext/OK`` is sent as ``1, 3, 0`` (loaded, calibrated, normal mode) and
``/VMC/Ext/T`` with the frame's time in seconds; each frame goes out as OSC bundles of at most
about 1400 bytes (several when needed, so that none is fragmented on a common network).
"""

from __future__ import annotations

import asyncio
import math
import re
from collections import deque
from collections.abc import Mapping

import numpy as np

from kinesics.errors import KinesicsError
from kinesics.motion import quat
from kinesics.motion.body import facing_direction, find_body_map
from kinesics.motion.motion import forward_kinematics
from kinesics.motion.skeleton import Skeleton

__all__ = ["DEFAULT_PORT", "UNITY_BONES", "UNITY_PARENT", "VmcRetarget", "VmcSender",
           "parse_target", "to_unity", "vmc_bone_map"]

DEFAULT_PORT = 39539

#: Unity HumanBodyBones this module sends, parents first, and each one's humanoid parent.
UNITY_PARENT: dict[str, str | None] = {
    "Hips": None, "Spine": "Hips", "Chest": "Spine", "UpperChest": "Chest",
    "Neck": "UpperChest", "Head": "Neck",
    "LeftShoulder": "UpperChest", "LeftUpperArm": "LeftShoulder",
    "LeftLowerArm": "LeftUpperArm", "LeftHand": "LeftLowerArm",
    "RightShoulder": "UpperChest", "RightUpperArm": "RightShoulder",
    "RightLowerArm": "RightUpperArm", "RightHand": "RightLowerArm",
    "LeftUpperLeg": "Hips", "LeftLowerLeg": "LeftUpperLeg", "LeftFoot": "LeftLowerLeg",
    "LeftToes": "LeftFoot",
    "RightUpperLeg": "Hips", "RightLowerLeg": "RightUpperLeg", "RightFoot": "RightLowerLeg",
    "RightToes": "RightFoot",
}
UNITY_BONES = tuple(UNITY_PARENT)

_ARM = {"shoulder": "Shoulder", "upper_arm": "UpperArm", "forearm": "LowerArm",
        "hand": "Hand"}
_LEG_WORDS = (("UpperLeg", ("thigh", "upleg", "upperleg", "femur", "upper_leg")),
              ("Toes", ("toe", "toes", "toebase")),
              ("Foot", ("foot", "ankle")),
              ("LowerLeg", ("shin", "calf", "knee", "lowerleg", "lower_leg", "leg")))
_TOKEN = re.compile(r"[A-Z]?[a-z]+|[A-Z]+(?![a-z])|\d+")
#: T-pose direction of each bone in body axes (left, up, forward); None: take the parent's
#: rest correction.
_TPOSE = {"Spine": (0, 1, 0), "Chest": (0, 1, 0), "UpperChest": (0, 1, 0), "Neck": (0, 1, 0),
          "LeftShoulder": (1, 0, 0), "LeftUpperArm": (1, 0, 0), "LeftLowerArm": (1, 0, 0),
          "RightShoulder": (-1, 0, 0), "RightUpperArm": (-1, 0, 0), "RightLowerArm": (-1, 0, 0),
          "LeftUpperLeg": (0, -1, 0), "LeftLowerLeg": (0, -1, 0),
          "RightUpperLeg": (0, -1, 0), "RightLowerLeg": (0, -1, 0)}


def _tokens(name: str) -> list[str]:
    return [t.lower() for t in _TOKEN.findall(name)]


def _side(name: str) -> int:
    t = set(_tokens(name))
    return int(bool(t & {"l", "left"})) - int(bool(t & {"r", "right"}))


def _leg_role(name: str) -> str | None:
    toks = [t for t in _tokens(name) if t not in ("l", "left", "r", "right", "mixamorig")]
    core = "".join(toks)
    joined = "_".join(toks)
    for role, words in _LEG_WORDS:
        for w in words:
            if w in toks or core == w or joined == w or (len(w) > 4 and w in core):
                return role
    return None


def _descendants(skeleton: Skeleton, j: int) -> set[int]:
    out = {j}
    for k in range(j + 1, skeleton.n_joints):
        if int(skeleton.parents[k]) in out:
            out.add(k)
    return out


def vmc_bone_map(skeleton: Skeleton, overrides: Mapping[str, str | None] | None = None
                 ) -> dict[str, int]:
    """Unity humanoid bone name -> joint index (module notes give the rule).

    Parameters
    ----------
    skeleton : Skeleton
    overrides : mapping, optional
        ``{"UnityBone": "joint name"}`` to set or change a bone, ``{"UnityBone": None}`` to
        drop it.

    Raises
    ------
    KinesicsError
        An override names an unknown Unity bone or joint, two bones share a joint, or a
        bone's mapped humanoid parent is not an ancestor of its joint in the skeleton.
    """
    names = skeleton.names
    out: dict[str, int] = {"Hips": 0}
    upper: set[int] = set()
    try:
        bm = find_body_map(skeleton)
    except KinesicsError:
        bm = None
    if bm is not None:
        t = list(bm.torso)
        chain = {1: ["Spine"], 2: ["Spine", "Chest"]}.get(len(t))
        if chain is None:
            t = [t[0], t[-2], t[-1]]
            chain = ["Spine", "Chest", "UpperChest"]
        out.update({b: j for b, j in zip(chain, t, strict=True) if j != 0})
        if bm.neck:
            out["Neck"] = bm.neck[0]
        out["Head"] = bm.head
        for role, j in bm.side.items():
            base, side = role.rsplit("_", 1)
            out[("Left" if side == "l" else "Right") + _ARM[base]] = j
        upper = _descendants(skeleton, bm.torso[0])
    rest = skeleton.rest_positions()
    fwd = facing_direction(skeleton)
    left = np.cross([0.0, 1.0, 0.0], fwd)
    cands: dict[str, list[int]] = {}
    for j in range(1, skeleton.n_joints):
        if j in upper:
            continue
        role = _leg_role(names[j])
        if role is None:
            continue
        s = _side(names[j])
        if s == 0:
            d = float(np.dot(rest[j] - rest[0], left))
            if abs(d) < 1e-6 * max(skeleton.size(), 1e-12):
                continue
            s = 1 if d > 0 else -1
        cands.setdefault(("Left" if s > 0 else "Right") + role, []).append(j)
    depth = np.zeros(skeleton.n_joints, dtype=int)
    for j in range(1, skeleton.n_joints):
        depth[j] = depth[skeleton.parents[j]] + 1
    for bone, js in cands.items():
        out.setdefault(bone, min(js, key=lambda k: (depth[k], k)))
    for bone, joint in dict(overrides or {}).items():
        if bone not in UNITY_PARENT:
            raise KinesicsError(f"VMC bone map: {bone!r} is not a Unity humanoid bone this "
                                f"server sends; bones are {', '.join(UNITY_BONES)}")
        if joint is None:
            out.pop(bone, None)
            continue
        try:
            out[bone] = skeleton.index(str(joint))
        except KinesicsError:
            raise KinesicsError(f"VMC bone map: {bone!r} -> {joint!r}: no such joint; joints "
                                f"are {', '.join(names)}") from None
    if "Hips" not in out:
        raise KinesicsError("VMC bone map: 'Hips' cannot be dropped (every other bone hangs "
                            "from it)")
    used: dict[int, str] = {}
    for bone in UNITY_BONES:
        if bone not in out:
            continue
        j = out[bone]
        if j in used:
            raise KinesicsError(f"VMC bone map: {used[j]!r} and {bone!r} both map to joint "
                                f"{names[j]!r}")
        used[j] = bone
        p = mapped_parent(bone, out)
        if p is not None and out[p] not in _ancestors(skeleton, j):
            raise KinesicsError(f"VMC bone map: {bone!r} -> {names[j]!r} does not hang below "
                                f"{p!r} -> {names[out[p]]!r} in the skeleton")
    return {b: out[b] for b in UNITY_BONES if b in out}


def _ancestors(skeleton: Skeleton, j: int) -> set[int]:
    out = set()
    p = int(skeleton.parents[j])
    while p >= 0:
        out.add(p)
        p = int(skeleton.parents[p])
    return out


def mapped_parent(bone: str, mapping: Mapping[str, int]) -> str | None:
    """The nearest humanoid ancestor of ``bone`` that is in ``mapping`` (None for Hips)."""
    p = UNITY_PARENT[bone]
    while p is not None and p not in mapping:
        p = UNITY_PARENT[p]
    return p


def to_unity(positions: np.ndarray | None, rotations: np.ndarray | None
             ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Right-handed Y-up -> Unity's left-handed Y-up: ``(x, y, z) -> (-x, y, z)`` and
    quaternions ``(w, x, y, z) -> (x, -y, -z, w)`` (Unity's component order)."""
    p = None if positions is None else np.asarray(positions) * np.array([-1.0, 1.0, 1.0])
    r = None
    if rotations is not None:
        q = np.asarray(rotations)
        r = np.stack((q[..., 1], -q[..., 2], -q[..., 3], q[..., 0]), axis=-1)
    return p, r


def _arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Shortest rotation taking unit vector ``a`` onto unit vector ``b``."""
    c = float(np.dot(a, b))
    if c < -1 + 1e-9:  # opposite: half a turn about any perpendicular axis
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 0.0, 1.0])
        axis /= np.linalg.norm(axis)
        return np.array([0.0, *axis])
    return quat.normalize(np.array([1.0 + c, *np.cross(a, b)]))


class VmcRetarget:
    """Frames of a skeleton -> local rotations and positions of Unity humanoid bones.

    Parameters
    ----------
    skeleton : Skeleton
    overrides : mapping, optional
        Bone map overrides (:func:`vmc_bone_map`).
    scale : float
        Length unit of the capture in metres (positions are multiplied by it).
    correct_rest : bool
        Apply the T-pose rest correction (module notes); False sends the capture's own local
        rotations between mapped joints.
    """

    def __init__(self, skeleton: Skeleton, overrides: Mapping[str, str | None] | None = None,
                 scale: float = 1.0, correct_rest: bool = True):
        if not (math.isfinite(scale) and scale > 0):
            raise KinesicsError(f"VMC scale must be a positive number, got {scale!r}")
        self.skeleton = skeleton
        self.map = vmc_bone_map(skeleton, overrides)
        self.bones = tuple(self.map)
        self.joints = np.array([self.map[b] for b in self.bones], dtype=np.int64)
        parents = [mapped_parent(b, self.map) for b in self.bones]
        self.parent_index = np.array([-1 if p is None else self.bones.index(p) for p in parents],
                                     dtype=np.int64)
        self.scale = float(scale)
        fwd = facing_direction(skeleton)
        yaw = math.atan2(fwd[0], fwd[2])  # turn the facing direction onto +Z
        self.heading = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.array(-yaw))
        up = np.array([0.0, 1.0, 0.0])
        left = np.cross(up, fwd)
        rest = skeleton.rest_positions()
        corr = np.tile(quat.identity(), (len(self.bones), 1))
        for i, bone in enumerate(self.bones):
            parent = self.parent_index[i]
            want = _TPOSE.get(bone) if correct_rest else None
            if want is None:
                corr[i] = corr[parent] if parent >= 0 else quat.identity()
                continue
            d_t = want[0] * left + want[1] * up + want[2] * fwd
            d_s = self._rest_direction(i, rest)
            corr[i] = _arc(d_t, d_s) if d_s is not None else (
                corr[parent] if parent >= 0 else quat.identity())
        self.correction = corr
        offs = np.zeros((len(self.bones), 3))
        for i, _ in enumerate(self.bones):
            p = self.parent_index[i]
            if p >= 0:
                d = rest[self.joints[i]] - rest[self.joints[p]]
                offs[i] = quat.rotate(quat.mul(self.heading, quat.conj(corr[p])), d)
        self.rest_offsets = offs * self.scale

    def _rest_direction(self, i: int, rest: np.ndarray) -> np.ndarray | None:
        """Rest direction of bone ``i``: towards its mapped child's joint, else the joint's
        bone direction (children and End Sites); None when degenerate."""
        j = self.joints[i]
        kids = [k for k in range(len(self.bones)) if self.parent_index[k] == i]
        sk = self.skeleton
        v = None
        if kids:
            v = rest[self.joints[kids[0]]] - rest[j]
        else:
            acc = np.zeros(3)
            for k in range(sk.n_joints):
                if int(sk.parents[k]) == j:
                    acc += sk.offsets[k]
            for p, o in zip(sk.end_site_parents, sk.end_site_offsets, strict=True):
                if int(p) == j:
                    acc += o
            v = acc
        n = float(np.linalg.norm(v))
        if n < 1e-9 * max(sk.size(), 1e-12):
            return None
        return v / n

    def local(self, translations: np.ndarray, rotations: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
        """Per frame, the mapped bones' local positions ``(n, B, 3)`` and rotations ``(n, B,
        4)`` (w, x, y, z), right-handed, heading corrected (not yet in Unity's axes)."""
        _, g = forward_kinematics(self.skeleton, translations, rotations)
        gb = g[:, self.joints]  # (n, B, 4)
        c = self.correction
        t = quat.mul(gb, c)  # the avatar's global rotations (before heading)
        par = self.parent_index
        has = par >= 0
        loc = t.copy()
        loc[:, has] = quat.mul(quat.conj(t[:, par[has]]), t[:, has])
        h = self.heading
        loc[:, ~has] = quat.mul(h, quat.mul(t[:, ~has], quat.conj(h)))
        if np.any(has):
            loc[:, has] = quat.mul(h, quat.mul(loc[:, has], quat.conj(h)))
        pos = np.broadcast_to(self.rest_offsets, loc.shape[:2] + (3,)).copy()
        root = quat.rotate(h, translations[:, 0]) * self.scale
        pos[:, ~has] = root[:, None, :]
        return pos, quat.normalize(loc)

    def unity(self, translations: np.ndarray, rotations: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`local` in Unity's axes: positions ``(n, B, 3)``, quaternions ``(n, B, 4)``
        in Unity's ``(x, y, z, w)`` order."""
        p, r = self.local(translations, rotations)
        return to_unity(p, r)


def parse_target(text: str) -> tuple[str, int]:
    """``HOST[:PORT]`` -> ``(host, port)``; the port defaults to 39539 (VMC's)."""
    host, sep, port = str(text).rpartition(":")
    if not sep:
        host, port = str(text), str(DEFAULT_PORT)
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    try:
        p = int(port)
    except ValueError:
        raise KinesicsError(f"--vmc {text!r}: expected HOST:PORT, e.g. 127.0.0.1:39539") \
            from None
    if not host or not 0 < p < 65536:
        raise KinesicsError(f"--vmc {text!r}: expected HOST:PORT with a port in 1..65535")
    return host, p


def parse_targets(texts: list[str]) -> list[tuple[str, int]]:
    """Every ``--vmc`` given -> targets, in order: ``HOST[:PORT]`` one each, ``HOST:P1-P2`` a
    port range (one target per port, P1 to P2). An audience's character ``k`` goes to target
    ``k``."""
    out: list[tuple[str, int]] = []
    for text in texts:
        host, sep, ports = str(text).rpartition(":")
        lo, dash, hi = ports.partition("-")
        if sep and dash:
            try:
                a, b = int(lo), int(hi)
            except ValueError:
                raise KinesicsError(f"--vmc {text!r}: expected HOST:PORT or HOST:PORT-PORT, e.g. "
                                    "127.0.0.1:39539-39544") from None
            if not 0 < a <= b < 65536 or b - a >= 256:
                raise KinesicsError(f"--vmc {text!r}: a port range must be increasing, within "
                                    "1..65535 and at most 256 ports")
            out += [parse_target(f"{host}:{p}") for p in range(a, b + 1)]
        else:
            out.append(parse_target(text))
    return out


class VmcSender:
    """Sends the frames of one session to a VMC receiver at the model's frame rate.

    A :class:`~kinesics.serve.live.Subscriber` of the session it follows; frames wait in a
    bounded queue (the oldest are dropped when the receiver side cannot keep up: UDP has no
    back-pressure) and go out at their frame times. Frames that arrive in bursts (a client's
    100 ms audio blocks) are spread out with a ``delay_s`` jitter buffer.

    Parameters
    ----------
    retarget : VmcRetarget
    host, port : str, int
    fps : float
        Frame rate of the frames.
    speed : float
        Playback speed (frames go out at ``fps * speed``).
    delay_s : float
        Jitter buffer: a frame goes out ``delay_s`` after the schedule set by the first one.
    max_bundle_bytes : int
        Largest OSC bundle sent.
    """

    def __init__(self, retarget: VmcRetarget, host: str, port: int, fps: float,
                 speed: float = 1.0, delay_s: float = 0.0, max_bundle_bytes: int = 1400):
        from pythonosc.udp_client import UDPClient

        self.retarget = retarget
        self.client = UDPClient(host, port)
        self.target = (host, port)
        self.fps = float(fps)
        self.speed = float(speed)
        self.delay_s = float(delay_s)
        self.max_bundle_bytes = int(max_bundle_bytes)
        self.queue: deque = deque(maxlen=max(8, int(4 * fps)))
        self.sent = 0
        self.dropped = 0
        self._wake = asyncio.Event()
        self._anchor: tuple[float, int] | None = None
        self._task: asyncio.Task | None = None
        self.ended = False

    # ---------------------------------------------------------------- Subscriber
    def deliver(self, block, events, t_recv) -> None:
        pos, rot = self.retarget.unity(block.translations, block.rotations)
        for i in range(len(block)):
            if len(self.queue) == self.queue.maxlen:
                self.dropped += 1
            self.queue.append((block.start + i, pos[i], rot[i]))
        self._wake.set()

    def event(self, event: dict) -> None:
        pass

    def end(self, reason: str, code: int = 1000) -> None:
        self._anchor = None

    # ---------------------------------------------------------------- sending
    def messages(self, index: int, pos: np.ndarray, rot: np.ndarray) -> list:
        """The OSC messages of one frame (Root, bones, OK, T)."""
        from pythonosc.osc_message_builder import OscMessageBuilder

        def msg(address: str, *args) -> object:
            b = OscMessageBuilder(address=address)
            for a in args:
                b.add_arg(a)
            return b.build()

        out = [msg("/VMC/Ext/Root/Pos", "root", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)]
        p = pos.astype(float).tolist()
        r = rot.astype(float).tolist()
        for b, name in enumerate(self.retarget.bones):
            out.append(msg("/VMC/Ext/Bone/Pos", name, *p[b], *r[b]))
        out.append(msg("/VMC/Ext/OK", 1, 3, 0))
        out.append(msg("/VMC/Ext/T", float(index / self.fps)))
        return out

    def bundles(self, messages: list) -> list:
        """Pack messages into OSC bundles of at most ``max_bundle_bytes``."""
        from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder

        out, cur, size = [], [], 16
        for m in messages:
            n = 4 + m.size
            if cur and size + n > self.max_bundle_bytes:
                out.append(cur)
                cur, size = [], 16
            cur.append(m)
            size += n
        if cur:
            out.append(cur)
        built = []
        for group in out:
            b = OscBundleBuilder(IMMEDIATELY)
            for m in group:
                b.add_content(m)
            built.append(b.build())
        return built

    def send_frame(self, index: int, pos: np.ndarray, rot: np.ndarray) -> None:
        """Send one frame now."""
        for b in self.bundles(self.messages(index, pos, rot)):
            try:
                self.client.send(b)
            except OSError:  # receiver absent (ICMP port unreachable): UDP goes on
                pass
        self.sent += 1

    def start(self) -> asyncio.Task:
        """Start the sending task (on the running loop)."""
        self._task = asyncio.create_task(self._run(), name="kinesics-vmc")
        return self._task

    async def stop(self) -> None:
        """Send what is due, then stop."""
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass
            self._task = None
        sock = getattr(self.client, "_sock", None)  # python-osc has no close()
        if sock is not None:
            sock.close()

    async def _run(self) -> None:
        period = 1.0 / (self.fps * self.speed)
        loop = asyncio.get_running_loop()
        while True:
            if not self.queue:
                self._wake.clear()
                await self._wake.wait()
                continue
            index, pos, rot = self.queue[0]
            now = loop.time()
            if self._anchor is None or index < self._anchor[1]:
                self._anchor = (now + self.delay_s, index)
            due = self._anchor[0] + (index - self._anchor[1]) * period
            if due < now - period:  # fell behind (a pause in the input): restart the schedule
                self._anchor = (now, index)
                due = now
            if due > now:
                await asyncio.sleep(due - now)
                continue
            self.queue.popleft()
            self.send_frame(index, pos, rot)
