"""The action spec: the 10 numbers every env, expert, dataset and model exchanges, and the joints
they move. Light (numpy only), like :mod:`workbench.obs_spec`, so the page's ghost kinematics and
the CLI read it without loading the simulator.

``[v, omega, 7 arm joint deltas, gripper]`` in [-1, 1], mapped onto ManiSkill's
``pd_joint_delta_pos`` of Fetch: v x :data:`V_SCALE` m/s, omega x :data:`OMEGA_SCALE` rad/s, arm
x :data:`ARM_SCALE` rad per 20 Hz step (the torso held up); the gripper is binary after
thresholding (>= 0 opens).
"""

from __future__ import annotations

import numpy as np

ACTION_DIM = 10
#: Index of the gripper command in an action.
GRIPPER_INDEX = 9
#: Indices of the base commands (v, omega) in an action.
BASE_ACTION_DIMS = (0, 1)
V_SCALE = 1.0  # m/s per unit linear action
OMEGA_SCALE = 3.14  # rad/s per unit angular action
ARM_SCALE = 0.1  # rad per unit arm action (pd_joint_delta_pos)
CONTROL_HZ = 20  # control steps per second (the sim runs at 100 Hz)

ARM_JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "upperarm_roll_joint",
    "elbow_flex_joint",
    "forearm_roll_joint",
    "wrist_flex_joint",
    "wrist_roll_joint",
)
#: The planar base's virtual joints (x, y, yaw) in Fetch's articulation.
BASE_JOINTS = ("root_x_axis_joint", "root_y_axis_joint", "root_z_rotation_joint")
GRIPPER_JOINTS = ("l_gripper_finger_joint", "r_gripper_finger_joint")


def wrap_angle(a):
    """Angles (scalar or array) wrapped into [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi if np.ndim(a) else float((a + np.pi) % (2 * np.pi) - np.pi)


__all__ = [
    "ACTION_DIM",
    "ARM_JOINTS",
    "BASE_ACTION_DIMS",
    "ARM_SCALE",
    "BASE_JOINTS",
    "CONTROL_HZ",
    "GRIPPER_INDEX",
    "GRIPPER_JOINTS",
    "OMEGA_SCALE",
    "V_SCALE",
    "wrap_angle",
]
