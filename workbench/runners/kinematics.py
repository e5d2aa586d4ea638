"""Where a candidate chunk would take the robot: base and end-effector paths ("ghosts") for the UI.

Open-loop prediction from the commanded actions, no physics: the base integrates (v, omega) at
the control rate (20 Hz: v x 1 m/s, omega x 3.14 rad/s, dt 0.05 s, unicycle: Fetch cannot move
sideways); the arm follows ``arm_qpos + cumulative 0.1 * deltas`` (the pd_joint_delta_pos
targets); the end-effector (``gripper_link``) position is the forward kinematics of SAPIEN's
Pinocchio model of the Fetch articulation with the base's virtual joints set to the integrated
pose, so it is already in world coordinates.
"""

from __future__ import annotations

import numpy as np

from workbench.action_spec import ARM_JOINTS, ARM_SCALE, BASE_JOINTS, CONTROL_HZ, OMEGA_SCALE, V_SCALE

DT = 1.0 / CONTROL_HZ  # s per control step
_CACHE_ATTR = "_workbench_ghost_kinematics"


def integrate_base(base_pose: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """(K, H+1, 3) base (x, y, yaw) along each chunk, starting at ``base_pose`` (3,)."""
    cand = np.asarray(candidates, np.float64)
    k, h = cand.shape[:2]
    out = np.zeros((k, h + 1, 3))
    out[:, 0] = base_pose
    for t in range(h):
        x, y, yaw = out[:, t, 0], out[:, t, 1], out[:, t, 2]
        v, w = cand[:, t, 0] * V_SCALE, cand[:, t, 1] * OMEGA_SCALE
        out[:, t + 1, 0] = x + v * np.cos(yaw) * DT
        out[:, t + 1, 1] = y + v * np.sin(yaw) * DT
        out[:, t + 1, 2] = yaw + w * DT
    return out


def _kinematics(env_unwrapped):
    """(pinocchio model, ee link index, base joint indices, arm joint indices), cached on the env."""
    cached = getattr(env_unwrapped, _CACHE_ATTR, None)
    robot = env_unwrapped.agent.robot
    if cached is not None and cached[0] is robot:
        return cached[1:]
    model = robot.create_pinocchio_model()
    links = [link.name for link in robot.get_links()]
    joints = [j.name for j in robot.get_active_joints()]
    value = (
        model,
        links.index("gripper_link"),
        np.array([joints.index(n) for n in BASE_JOINTS]),
        np.array([joints.index(n) for n in ARM_JOINTS]),
    )
    setattr(env_unwrapped, _CACHE_ATTR, (robot,) + value)
    return value


def chunk_ghosts(
    base_pose: np.ndarray, arm_qpos: np.ndarray, candidates: np.ndarray, env_unwrapped
) -> tuple[np.ndarray, np.ndarray]:
    """``(base_paths (K, H+1, 3) world xyz at floor height, ee_paths (K, H+1, 3) world xyz)`` of
    the candidate chunks (K, H, 10) from the current ``base_pose`` (x, y, yaw) and ``arm_qpos`` (7,)."""
    cand = np.asarray(candidates, np.float64)
    if cand.ndim != 3 or cand.shape[2] != 10:
        raise ValueError(f"candidates must be (K, H, 10), got {cand.shape}")
    base = integrate_base(np.asarray(base_pose, np.float64), cand)
    arm = np.asarray(arm_qpos, np.float64)[None, None] + np.concatenate(
        [np.zeros((len(cand), 1, 7)), np.cumsum(cand[:, :, 2:9] * ARM_SCALE, axis=1)], axis=1
    )
    model, ee, base_idx, arm_idx = _kinematics(env_unwrapped)
    q = env_unwrapped.agent.robot.get_qpos()
    q = (q.detach().cpu().numpy() if hasattr(q, "detach") else np.asarray(q)).reshape(-1).astype(np.float64)
    ee_paths = np.zeros(base.shape)
    for i in range(base.shape[0]):
        for t in range(base.shape[1]):
            q[base_idx] = base[i, t]
            q[arm_idx] = arm[i, t]
            model.compute_forward_kinematics(q)
            ee_paths[i, t] = model.get_link_pose(ee).p
    base_paths = base.copy()
    base_paths[..., 2] = 0.0
    return base_paths, ee_paths
