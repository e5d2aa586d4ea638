"""Arm inverse kinematics for Fetch: damped least squares on SAPIEN's Pinocchio model.

Solves for the 7 arm joints only (base, torso, head and fingers stay where they are) so that
the ``gripper_link`` origin reaches a world position and, optionally, a world orientation.
The finger centre (the point the magic grasp measures from) is the ``gripper_link`` origin;
the fingertip pads reach :data:`~workbench.scenes.home_env.FINGERTIP_OFFSET` further along the
gripper's x axis, so a physical grasp puts the origin that much short of the object centre.

Gotchas handled here (each measured on Fetch in SAPIEN when the IK was written):

* the three roll joints are continuous and the simulator reports them wrapped to [-pi, pi):
  joint errors are wrapped, and the solution is kept within +-(2 pi - 0.5) so the wrist never
  needs a full turn mid-motion;
* the limited joints are clamped to their URDF limits (shrunk by a small margin) every
  iteration, which keeps the controller's targets reachable;
* Pinocchio's local link Jacobian is expressed in the link frame: it is rotated to the world
  frame before use.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.action_spec import ARM_JOINTS, wrap_angle

CONTINUOUS_LIMIT = 2 * np.pi - 0.5
LIMIT_MARGIN = 0.02


def wrap_error(goal: np.ndarray, q: np.ndarray, continuous: np.ndarray) -> np.ndarray:
    d = goal - q
    return np.where(continuous, wrap_angle(d), d)


def rotation_log(r: np.ndarray) -> np.ndarray:
    """Axis-angle vector of a rotation matrix (world-frame error ``R_goal @ R.T``)."""
    cos = np.clip((np.trace(r) - 1) / 2, -1.0, 1.0)
    angle = np.arccos(cos)
    if angle < 1e-6:
        return np.zeros(3)
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    s = np.linalg.norm(axis)
    if s < 1e-9:  # angle ~ pi: take the axis from the symmetric part
        w, v = np.linalg.eigh((r + r.T) / 2)
        return v[:, np.argmax(w)] * angle
    return axis / s * angle


def top_down_rotation(closing_yaw: float) -> np.ndarray:
    """Gripper pointing straight down (its x axis = -z), fingers closing along ``closing_yaw``."""
    x = np.array([0.0, 0.0, -1.0])
    y = np.array([np.cos(closing_yaw), np.sin(closing_yaw), 0.0])
    return np.stack([x, y, np.cross(x, y)], axis=1)


def forward_rotation(heading: float, pitch_down: float = 0.0) -> np.ndarray:
    """Gripper pointing along ``heading`` (world yaw), pitched down by ``pitch_down`` rad,
    fingers closing horizontally (the grasp for a vertical bar handle)."""
    x = np.array([np.cos(heading) * np.cos(pitch_down), np.sin(heading) * np.cos(pitch_down), -np.sin(pitch_down)])
    y = np.array([-np.sin(heading), np.cos(heading), 0.0])
    return np.stack([x, y, np.cross(x, y)], axis=1)


@dataclass
class IKResult:
    arm_qpos: np.ndarray  # (7,)
    position_error: float  # m
    rotation_error: float  # rad
    converged: bool


class ArmIK:
    """Damped-least-squares IK of the ``gripper_link`` over Fetch's 7 arm joints."""

    def __init__(self, robot, ee_link: str = "gripper_link", damping: float = 0.05):
        self.model = robot.create_pinocchio_model()
        links = [link.name for link in robot.get_links()]
        joints = [j.name for j in robot.get_active_joints()]
        self.ee_index = links.index(ee_link)
        self.arm_index = np.array([joints.index(n) for n in ARM_JOINTS])
        limits = robot.get_qlimits()[0].cpu().numpy().astype(np.float64)[self.arm_index]
        self.continuous = ~np.isfinite(limits).all(axis=1)
        lo = np.where(self.continuous, -CONTINUOUS_LIMIT, limits[:, 0] + LIMIT_MARGIN)
        hi = np.where(self.continuous, CONTINUOUS_LIMIT, limits[:, 1] - LIMIT_MARGIN)
        self.lower, self.upper = lo, hi
        self.damping = damping

    def ee_pose(self, full_qpos: np.ndarray) -> np.ndarray:
        """4x4 world pose of the end-effector link at ``full_qpos`` (all active joints)."""
        self.model.compute_forward_kinematics(np.asarray(full_qpos, np.float64))
        return self.model.get_link_pose(self.ee_index).to_transformation_matrix()

    def solve(
        self,
        full_qpos: np.ndarray,
        position: np.ndarray,
        rotation: np.ndarray | None = None,
        rotation_weight: float = 0.5,
        iterations: int = 150,
        position_tol: float = 0.003,
        rotation_tol: float = 0.03,
        max_step: float = 0.3,
        rest: np.ndarray | None = None,
        rest_gain: float = 0.1,
    ) -> IKResult:
        """Arm joints that bring the ``gripper_link`` origin to ``position`` (world) and its
        orientation to ``rotation`` (3x3 world, optional), starting from ``full_qpos``.

        ``rest`` (7,): a posture the redundant freedom is pulled towards (null-space term), so
        the solution keeps the roll joints near it instead of drifting."""
        q = np.asarray(full_qpos, np.float64).copy()
        start = q[self.arm_index].copy()
        pos_err = rot_err = np.inf
        for _ in range(iterations):
            self.model.compute_forward_kinematics(q)
            t = self.model.get_link_pose(self.ee_index).to_transformation_matrix()
            e_pos = np.asarray(position) - t[:3, 3]
            pos_err = float(np.linalg.norm(e_pos))
            if rotation is not None:
                e_rot = rotation_log(np.asarray(rotation) @ t[:3, :3].T)
                rot_err = float(np.linalg.norm(e_rot))
            else:
                e_rot, rot_err = np.zeros(3), 0.0
            if pos_err < position_tol and rot_err < rotation_tol:
                break
            self.model.compute_full_jacobian(q)
            j_local = self.model.get_link_jacobian(self.ee_index, local=True)[:, self.arm_index]
            r = t[:3, :3]
            j = np.vstack([r @ j_local[:3], r @ j_local[3:]])
            if rotation is None:
                j, e = j[:3], e_pos
            else:
                j = np.vstack([j[:3], rotation_weight * j[3:]])
                e = np.concatenate([e_pos, rotation_weight * e_rot])
            jjt = j @ j.T + (self.damping**2) * np.eye(len(j))
            j_pinv = j.T @ np.linalg.inv(jjt)
            dq = j_pinv @ e
            if rest is not None:
                bias = rest_gain * wrap_error(np.asarray(rest), q[self.arm_index], self.continuous)
                dq += (np.eye(7) - j_pinv @ j) @ bias
            norm = np.linalg.norm(dq)
            if norm > max_step:
                dq *= max_step / norm
            arm = np.clip(q[self.arm_index] + dq, self.lower, self.upper)
            q[self.arm_index] = arm
        arm = q[self.arm_index]
        # report continuous joints as the nearest equivalent to the start (wrapped motion)
        arm = np.where(self.continuous, start + wrap_angle(arm - start), arm)
        converged = pos_err < position_tol * 3 and rot_err < rotation_tol * 3
        return IKResult(arm, pos_err, rot_err, bool(converged))
