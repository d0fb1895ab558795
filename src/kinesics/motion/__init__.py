"""Skeletons, motion arrays, quaternion math, forward kinematics, BVH input/output."""

from kinesics.motion.motion import Motion, angular_velocity, concatenate, forward_kinematics
from kinesics.motion.skeleton import Skeleton

__all__ = ["Motion", "Skeleton", "angular_velocity", "concatenate", "forward_kinematics"]
