"""Arm models: the :class:`ArmModel` interface and its validators, Pinocchio's :class:`Arm`,
the closed-form :class:`LagrangianArm`, frame kinematics and inverse kinematics,
example-robot-data arms, URDF checks and edits."""

from .arm import PACKAGED_URDF, Arm
from .base import ArmModel
from .kinematics import inverse_kinematics
from .lagrangian import LagrangianArm
from .robots import ROBOTS, RobotSpec, load_robot, robot_names

__all__ = [
    "PACKAGED_URDF",
    "ROBOTS",
    "Arm",
    "ArmModel",
    "LagrangianArm",
    "RobotSpec",
    "inverse_kinematics",
    "load_robot",
    "robot_names",
]
