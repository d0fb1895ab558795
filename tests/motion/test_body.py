"""Body roles of a skeleton (torso, neck, head, arms) and its facing direction."""

from __future__ import annotations

import numpy as np
import pytest

from kinesics.errors import KinesicsError
from kinesics.motion import Motion, Skeleton, quat
from kinesics.motion import body as B
from kinesics.synth import figure as P

DEG = np.pi / 180.0


def test_body_map_of_builtin_and_reactidle_like_names():
    bm = B.find_body_map(P.standing_skeleton())
    names = bm.names(P.standing_skeleton())
    assert names["torso"] == ("spine", "chest") and names["neck"] == ("neck",)
    assert names["head"] == "head"
    assert names["forearm_l"] == "left_forearm" and names["hand_r"] == "right_hand"
    # A hand-made skeleton named like the ReActIdle files (shoulders at the neck's midline).
    rows = [("pelvis", -1, (0, 0.72, 0)), ("spine", 0, (0, 0, 0)),
            ("spine.001", 1, (0, 0.23, 0.01)), ("neck", 2, (0, 0.23, -0.03)),
            ("face", 3, (0, 0.18, 0)), ("shoulder.L", 2, (0, 0.23, -0.03)),
            ("upper_arm.L", 5, (0.16, 0, 0)), ("forearm.L", 6, (0.25, 0, 0)),
            ("shoulder.R", 2, (0, 0.23, -0.03)), ("upper_arm.R", 8, (-0.16, 0, 0)),
            ("forearm.R", 9, (-0.25, 0, 0)), ("thigh.L", 0, (0.1, 0, 0)),
            ("shin.L", 11, (0, -0.33, 0)), ("foot.L", 12, (0, -0.32, 0)),
            ("thigh.R", 0, (-0.1, 0, 0)), ("shin.R", 14, (0, -0.33, 0)),
            ("foot.R", 15, (0, -0.32, 0))]
    sk = Skeleton([r[0] for r in rows], [r[1] for r in rows], [r[2] for r in rows],
                  [("Xrotation", "Yrotation", "Zrotation")] * len(rows),
                  [4, 7, 10, 13, 16], [(0, 0, 0.03), (0.22, 0, 0), (-0.22, 0, 0),
                                       (0.01, -0.06, 0.15), (-0.01, -0.06, 0.15)])
    np.testing.assert_allclose(B.facing_direction(sk), [0, 0, 1], atol=1e-12)
    names = B.find_body_map(sk).names(sk)
    assert names["torso"] == ("spine", "spine.001") and names["head"] == "face"
    assert names["shoulder_l"] == "shoulder.L" and names["shoulder_r"] == "shoulder.R"
    assert names["forearm_l"] == "forearm.L" and names["upper_arm_r"] == "upper_arm.R"
    # joint_map overrides; unknown roles and joints are refused.
    over = B.find_body_map(sk, {"torso": ["spine.001"], "head": "neck"}).names(sk)
    assert over["torso"] == ("spine.001",) and over["head"] == "neck"
    with pytest.raises(KinesicsError, match="unknown role"):
        B.find_body_map(sk, {"chest": "spine"})
    with pytest.raises(KinesicsError, match="no joint named"):
        B.find_body_map(sk, {"head": "skull"})


def test_body_map_errors_name_the_problem():
    ch = [("Xrotation", "Yrotation", "Zrotation")] * 3
    no_head = Skeleton(["root", "a", "b"], [-1, 0, 1], np.eye(3), ch)
    with pytest.raises(KinesicsError, match="no head joint"):
        B.find_body_map(no_head)
    head_on_root = Skeleton(["root", "head", "x"], [-1, 0, 1], np.eye(3), ch)
    with pytest.raises(KinesicsError, match="no spine joint"):
        B.find_body_map(head_on_root)
    m = Motion.from_root(no_head, np.zeros((3, 3)), quat.identity((3, 3)), 30.0)
    with pytest.raises(KinesicsError, match="no head joint"):
        P.realise(P.BehaviourSchedule.neutral(3, 30.0), m)
