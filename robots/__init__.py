"""Robot descriptions: the MJCF files and the one joint/leg ordering used everywhere."""

from robots.hound import (
    FOOT_SHAPE_NAMES,
    JOINT_KINDS,
    JOINT_NAMES,
    LEGS,
    MJCF_PATH,
    NUM_JOINTS,
    NUM_LEGS,
    RobotSpec,
    load_robot_spec,
)

__all__ = [
    "FOOT_SHAPE_NAMES",
    "JOINT_KINDS",
    "JOINT_NAMES",
    "LEGS",
    "MJCF_PATH",
    "NUM_JOINTS",
    "NUM_LEGS",
    "RobotSpec",
    "load_robot_spec",
]
