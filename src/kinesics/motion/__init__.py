"""Skeletons, motion arrays, quaternion math, forward kinematics, BVH input/output."""

from kinesics.motion.bvh import BVHWarning, format_bvh, parse_bvh, read_bvh, write_bvh
from kinesics.motion.motion import (
    Motion,
    angular_velocity,
    concatenate,
    forward_kinematics,
    rotation_steps,
)
from kinesics.motion.skeleton import Skeleton

__all__ = ["BVHWarning", "Motion", "Skeleton", "angular_velocity", "concatenate",
           "format_bvh", "forward_kinematics", "parse_bvh", "read_bvh", "rotation_steps",
           "write_bvh"]
