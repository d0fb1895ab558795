"""VMC output: the bone map (default and overrides), Unity's axes, the T-pose rest correction,
and the OSC messages."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from kinesics.errors import KinesicsError
from kinesics.motion import quat
from kinesics.motion.motion import forward_kinematics
from kinesics.motion.skeleton import Skeleton
from kinesics.serve.vmc import (
    UNITY_PARENT,
    VmcRetarget,
    VmcSender,
    parse_target,
    to_unity,
    vmc_bone_map,
)
from kinesics.synth.figure import standing_skeleton

pytest.importorskip("pythonosc")


def _names(sk, m):
    return {b: sk.names[j] for b, j in m.items()}


def test_default_map_of_the_built_in_figure():
    sk = standing_skeleton()
    assert _names(sk, vmc_bone_map(sk)) == {
        "Hips": "hips", "Spine": "spine", "Chest": "chest", "Neck": "neck", "Head": "head",
        "LeftShoulder": "left_shoulder", "LeftUpperArm": "left_arm",
        "LeftLowerArm": "left_forearm", "LeftHand": "left_hand",
        "RightShoulder": "right_shoulder", "RightUpperArm": "right_arm",
        "RightLowerArm": "right_forearm", "RightHand": "right_hand",
        "LeftUpperLeg": "left_upleg", "LeftLowerLeg": "left_leg", "LeftFoot": "left_foot",
        "RightUpperLeg": "right_upleg", "RightLowerLeg": "right_leg", "RightFoot": "right_foot"}


def test_default_map_of_the_reactidle_rig(reactidle):
    from kinesics.motion.bvh import read_bvh

    sk = read_bvh(reactidle[0]).skeleton
    m = _names(sk, vmc_bone_map(sk))
    assert m == {"Hips": "pelvis", "Spine": "spine", "Chest": "spine.001", "Neck": "neck",
                 "Head": "face", "LeftShoulder": "shoulder.L", "LeftUpperArm": "upper_arm.L",
                 "LeftLowerArm": "forearm.L", "RightShoulder": "shoulder.R",
                 "RightUpperArm": "upper_arm.R", "RightLowerArm": "forearm.R",
                 "LeftUpperLeg": "thigh.L", "LeftLowerLeg": "shin.L", "LeftFoot": "foot.L",
                 "RightUpperLeg": "thigh.R", "RightLowerLeg": "shin.R", "RightFoot": "foot.R"}


def _mixamo() -> Skeleton:
    """A Mixamo-named rig (T-pose, metres, facing +Z)."""
    rows = [("mixamorig:Hips", -1, (0, 1.0, 0)), ("mixamorig:Spine", 0, (0, 0.1, 0)),
            ("mixamorig:Spine1", 1, (0, 0.12, 0)), ("mixamorig:Spine2", 2, (0, 0.14, 0)),
            ("mixamorig:Neck", 3, (0, 0.15, 0)), ("mixamorig:Head", 4, (0, 0.1, 0))]
    for s, side in ((1, "Left"), (-1, "Right")):
        k = len(rows)
        rows += [(f"mixamorig:{side}Shoulder", 3, (s * 0.05, 0.12, 0)),
                 (f"mixamorig:{side}Arm", k, (s * 0.12, 0, 0)),
                 (f"mixamorig:{side}ForeArm", k + 1, (s * 0.27, 0, 0)),
                 (f"mixamorig:{side}Hand", k + 2, (s * 0.25, 0, 0))]
    for s, side in ((1, "Left"), (-1, "Right")):
        k = len(rows)
        rows += [(f"mixamorig:{side}UpLeg", 0, (s * 0.09, -0.05, 0)),
                 (f"mixamorig:{side}Leg", k, (0, -0.42, 0)),
                 (f"mixamorig:{side}Foot", k + 1, (0, -0.42, 0)),
                 (f"mixamorig:{side}ToeBase", k + 2, (0, -0.05, 0.12))]
    return Skeleton(names=[r[0] for r in rows], parents=[r[1] for r in rows],
                    offsets=[r[2] for r in rows],
                    channels=[("Zrotation", "Xrotation", "Yrotation")] * len(rows),
                    end_site_parents=[len(rows) - 1, len(rows) - 5],
                    end_site_offsets=[(0, 0, 0.05), (0, 0, 0.05)])


def test_default_map_of_mixamo_names():
    sk = _mixamo()
    m = _names(sk, vmc_bone_map(sk))
    assert m["Spine"] == "mixamorig:Spine" and m["Chest"] == "mixamorig:Spine1"
    assert m["UpperChest"] == "mixamorig:Spine2" and m["Head"] == "mixamorig:Head"
    assert m["LeftUpperArm"] == "mixamorig:LeftArm" and m["RightHand"] == "mixamorig:RightHand"
    assert m["LeftUpperLeg"] == "mixamorig:LeftUpLeg" and m["LeftLowerLeg"] == "mixamorig:LeftLeg"
    assert m["RightToes"] == "mixamorig:RightToeBase" and len(m) == len(UNITY_PARENT)


def test_overrides_set_drop_and_are_checked():
    sk = standing_skeleton()
    m = vmc_bone_map(sk, {"LeftHand": None, "UpperChest": "chest", "Chest": "spine",
                          "Spine": None})
    assert "LeftHand" not in m and "Spine" not in m
    assert sk.names[m["UpperChest"]] == "chest" and sk.names[m["Chest"]] == "spine"
    with pytest.raises(KinesicsError, match="not a Unity humanoid bone"):
        vmc_bone_map(sk, {"Tail": "spine"})
    with pytest.raises(KinesicsError, match="no such joint"):
        vmc_bone_map(sk, {"Head": "skull"})
    with pytest.raises(KinesicsError, match="both map to joint"):
        vmc_bone_map(sk, {"Neck": "head"})
    with pytest.raises(KinesicsError, match="does not hang below"):
        vmc_bone_map(sk, {"LeftHand": "right_hand"})
    with pytest.raises(KinesicsError, match="cannot be dropped"):
        vmc_bone_map(sk, {"Hips": None})


def test_unity_axes_mirror_x():
    """(-x, y, z) and (x, -y, -z, w) describe the same motion with X mirrored."""
    rng = np.random.default_rng(0)
    q = quat.normalize(rng.standard_normal((20, 4)))
    v = rng.standard_normal((20, 3))
    p, u = to_unity(v, q)
    assert np.allclose(p, v * [-1, 1, 1])
    M = np.diag([-1.0, 1.0, 1.0])
    mirrored = M @ quat.to_matrix(q) @ M
    uw = np.concatenate([u[:, 3:], u[:, :3]], axis=1)  # back to (w, x, y, z) storage
    assert np.allclose(quat.to_matrix(uw), mirrored)


def _turned(sk: Skeleton, deg: float) -> Skeleton:
    """The skeleton's rest pose turned about Y (it then faces another way)."""
    q = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.array(np.radians(deg)))
    return replace(sk, offsets=quat.rotate(q, sk.offsets),
                   end_site_offsets=quat.rotate(q, sk.end_site_offsets))


#: T-pose directions of the bones in Unity's axes (an avatar facing +Z, left hand at -X).
_UNITY_TPOSE = {"Spine": (0, 1, 0), "Chest": (0, 1, 0), "UpperChest": (0, 1, 0),
                "Neck": (0, 1, 0), "LeftShoulder": (-1, 0, 0), "LeftUpperArm": (-1, 0, 0),
                "LeftLowerArm": (-1, 0, 0), "RightShoulder": (1, 0, 0),
                "RightUpperArm": (1, 0, 0), "RightLowerArm": (1, 0, 0),
                "LeftUpperLeg": (0, -1, 0), "LeftLowerLeg": (0, -1, 0),
                "RightUpperLeg": (0, -1, 0), "RightLowerLeg": (0, -1, 0)}


@pytest.mark.parametrize("turn", [0.0, 90.0, -150.0])
@pytest.mark.parametrize("make", [standing_skeleton, _mixamo])
def test_every_avatar_bone_points_where_the_capture_bone_points(make, turn, rng):
    """On a T-pose avatar driven by the sent local rotations, each bone's direction equals the
    capture's bone direction, turned to face +Z and mirrored into Unity's axes; at the
    capture's rest pose the figure's hanging arms hang on the avatar too."""
    sk = _turned(make(), turn)
    rt = VmcRetarget(sk)
    F, J = 6, sk.n_joints
    rot = quat.normalize(quat.identity((F, J)) + 0.4 * rng.standard_normal((F, J, 4)))
    rot[0] = quat.identity((J,))  # frame 0: the rest pose
    trans = np.broadcast_to(sk.offsets, (F, J, 3)).copy()
    pos, u = rt.unity(trans, rot)
    uw = np.concatenate([u[..., 3:], u[..., :3]], axis=-1)
    gpos, _ = forward_kinematics(sk, trans, rot)
    h = rt.heading
    glob: dict[str, np.ndarray] = {}
    for i, bone in enumerate(rt.bones):
        p = rt.parent_index[i]
        glob[bone] = uw[:, i] if p < 0 else quat.mul(glob[rt.bones[p]], uw[:, i])
    children = {b: [c for c in rt.bones if rt.bones[rt.parent_index[rt.bones.index(c)]] == b
                    and rt.parent_index[rt.bones.index(c)] >= 0] for b in rt.bones}
    checked = 0
    for bone, d_t in _UNITY_TPOSE.items():
        if bone not in rt.map or not children[bone]:
            continue
        j, c = rt.map[bone], rt.map[children[bone][0]]
        want = quat.rotate(h, gpos[:, c] - gpos[:, j]) * [-1, 1, 1]
        want /= np.linalg.norm(want, axis=-1, keepdims=True)
        got = quat.rotate(glob[bone], np.array(d_t, dtype=float))
        assert np.allclose(got, want, atol=1e-9), bone
        checked += 1
    assert checked >= 10
    # hips: the root's position, turned and mirrored
    assert np.allclose(pos[:, 0], quat.rotate(h, trans[:, 0]) * [-1, 1, 1])
    if make is standing_skeleton:  # the figure's arms hang in its rest pose
        i = rt.bones.index("LeftUpperArm")
        d = quat.rotate(glob["LeftUpperArm"][0], np.array([-1.0, 0, 0]))
        assert np.allclose(d, [0, -1, 0], atol=1e-9)
        assert np.degrees(quat.angle(uw[0, i])) == pytest.approx(90.0)


def test_osc_messages_of_one_frame():
    from pythonosc.osc_bundle import OscBundle

    sk = standing_skeleton()
    rt = VmcRetarget(sk)
    s = VmcSender(rt, "127.0.0.1", 9, fps=30.0)
    trans = sk.offsets[None].copy()
    rot = quat.identity((1, sk.n_joints))
    pos, q = rt.unity(trans, rot)
    msgs = s.messages(45, pos[0], q[0])
    assert msgs[0].address == "/VMC/Ext/Root/Pos" and msgs[0].params[0] == "root"
    bones = [m for m in msgs if m.address == "/VMC/Ext/Bone/Pos"]
    assert [m.params[0] for m in bones] == list(rt.bones)
    assert all(len(m.params) == 8 for m in bones)
    assert msgs[-2].address == "/VMC/Ext/OK" and msgs[-2].params == [1, 3, 0]
    assert msgs[-1].address == "/VMC/Ext/T" and msgs[-1].params[0] == pytest.approx(1.5)
    bundles = s.bundles(msgs)
    assert len(bundles) >= 2 and all(b.size <= 1400 for b in bundles)
    parsed = [OscBundle(b.dgram) for b in bundles]
    assert sum(b.num_contents for b in parsed) == len(msgs)
    s.client._sock.close()


def test_parse_target():
    assert parse_target("127.0.0.1") == ("127.0.0.1", 39539)
    assert parse_target("localhost:9000") == ("localhost", 9000)
    assert parse_target("[::1]:39540") == ("::1", 39540)
    for bad in ("host:x", ":9000", "h:70000"):
        with pytest.raises(KinesicsError, match="--vmc"):
            parse_target(bad)


def test_vmc_follows_the_oldest_live_session_at_the_frame_rate(make_live, speech_wav):
    """Without --play, VMC plays the oldest live session, its 100 ms bursts of frames spread
    out to one frame every 1/fps; when that session ends it follows the next one."""
    import asyncio

    import soundfile as sf

    from kinesics.serve.app import _VmcFollow
    from kinesics.serve.protocol import Start
    from tests.serve.osc import Receiver

    x, sr = sf.read(speech_wav, dtype="float64")
    rx = Receiver()

    async def main():
        live = make_live(feedback_log=None)
        await live.start()
        rt = VmcRetarget(live.runtime.skeleton)
        sender = VmcSender(rt, "127.0.0.1", rx.port, live.runtime.fps)
        sender.start()
        follow = _VmcFollow(live, sender, speed=1.0, delay_s=0.15)
        a = live.open_session(Start(sample_rate=sr, seed=1))
        b = live.open_session(Start(sample_rate=sr, seed=2))
        assert follow.current is a
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        for k in range(12):  # 1.2 s in real time
            await asyncio.sleep(max(0.0, t0 + (k + 1) * 0.1 - loop.time()))
            await a.push(x[k * 1600:(k + 1) * 1600])
            await b.push(x[k * 1600:(k + 1) * 1600])
        # the sender paces frames in real time: wait for a's last one (a loaded machine may
        # lag behind), then a little more, in which nothing else may come
        want = n_frames_for_12_blocks(live.runtime.fps)
        deadline = loop.time() + 10.0
        while sender.sent < want and loop.time() < deadline:
            await asyncio.sleep(0.02)
        await asyncio.sleep(0.1)
        n_a = sender.sent
        live.close_session(a)
        assert follow.current is b
        await b.push(x[12 * 1600:15 * 1600])
        await asyncio.sleep(0.4)
        await sender.stop()
        await live.close()
        return n_a, sender.sent, live.runtime.fps

    try:
        n_a, n_all, fps = asyncio.run(main())
    finally:
        rx.close()
    assert n_a == n_frames_for_12_blocks(fps) and n_all > n_a
    t = np.array([m[0] for m in rx.of("/VMC/Ext/T")])[:n_a]
    assert np.median(np.diff(t)) == pytest.approx(1 / fps, rel=0.25)
    assert np.percentile(np.diff(t), 90) < 2.5 / fps  # not 3 frames at once every 100 ms


def n_frames_for_12_blocks(fps: float) -> int:
    from kinesics.audio import n_frames_for

    return n_frames_for(12 * 1600, 16000, fps)
