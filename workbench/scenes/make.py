"""One place that makes workbench envs with the project's CPU defaults."""

from __future__ import annotations

import gymnasium as gym

from workbench.scenes.fast_render import LOWPOLY_UID
from workbench.scenes.tasks import env_id_for


def make_env(
    task: str,
    layout_seed: int = 0,
    obs_mode: str = "depth",
    num_targets: int = 1,
    depth_resolution: int = 64,
    grasp_mode: str = "magic",
    fast_depth: bool = True,
    **kwargs,
):
    """A task (``nav-place`` ...) or sub-task (``pick`` ...) env; sim ``physx_cpu``, render ``sapien_cpu``.

    ``fast_depth`` (default) renders Fetch with decimated visual meshes (``fetch_lowpoly``:
    same links, joints, collision meshes and physics; depth within 1 cm of the stock meshes on
    99.8% of pixels, about 3x cheaper on lavapipe: benchmarks/env_step.py, depth_accuracy.py).
    """
    env_id = env_id_for(task)
    kwargs.setdefault("robot_uids", LOWPOLY_UID if fast_depth else "fetch")
    return gym.make(
        env_id,
        obs_mode=obs_mode,
        layout_seed=layout_seed,
        num_targets=num_targets,
        depth_resolution=depth_resolution,
        grasp_mode=grasp_mode,
        **kwargs,
    )
