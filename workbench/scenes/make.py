"""One place that makes workbench envs with the project's CPU defaults."""
from __future__ import annotations

import gymnasium as gym

from workbench.scenes.tasks import env_id_for


def make_env(task: str, layout_seed: int = 0, obs_mode: str = "depth", num_targets: int = 1,
             depth_resolution: int = 64, grasp_mode: str = "magic", **kwargs):
    """A task (``nav-place`` ...) or sub-task (``pick`` ...) env; sim ``physx_cpu``, render ``sapien_cpu``."""
    env_id = env_id_for(task)
    return gym.make(env_id, obs_mode=obs_mode, layout_seed=layout_seed, num_targets=num_targets,
                    depth_resolution=depth_resolution, grasp_mode=grasp_mode, **kwargs)
