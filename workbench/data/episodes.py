"""Demonstration episodes as the learning code sees them.

An :class:`Episode` holds what a learner may read: observations, actions and
the sparse task reward. The behaviour label of a demo lives only in the
trajectory JSON (``episodes[i]["behavior"]``, see :data:`LABEL_KEY`) and is
read by :func:`workbench.data.demos.load_behavior_labels`, which only
baselines and diagnostics call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The JSON key, inside ``episodes[i]`` of a trajectory file, that holds the hidden behaviour label.
LABEL_KEY = "behavior"

# The observation keys and their widths are defined once, in workbench.obs_spec.
# ... and the action's in workbench.action_spec.
from workbench.action_spec import ACTION_DIM, GRIPPER_INDEX  # noqa: E402,F401
from workbench.obs_spec import DEPTH_KEYS, STATE_DIMS, STATE_KEYS  # noqa: E402,F401


@dataclass
class Episode:
    """One demonstration: ``obs[k]`` has T+1 rows (the reset observation, then one per step),
    ``actions`` and ``rewards`` have T rows. ``rewards[t]`` is the sparse task reward
    received after ``actions[t]``. Under a DART perturbation (``collect --perturb``) the robot
    ran ``executed_actions`` and ``actions`` are the expert's labels for the same states."""

    obs: dict[str, np.ndarray]
    actions: np.ndarray  # the imitation targets: the expert's clean commands
    rewards: np.ndarray
    episode_id: int = 0
    executed_actions: np.ndarray | None = None  # what ran, where a perturbation made it differ

    def __post_init__(self) -> None:
        t = len(self.actions)
        if self.executed_actions is not None and self.executed_actions.shape != self.actions.shape:
            raise ValueError(
                f"episode {self.episode_id}: executed_actions must have shape {self.actions.shape}, "
                f"got {self.executed_actions.shape}"
            )
        if self.actions.ndim != 2 or self.actions.shape[1] != ACTION_DIM:
            raise ValueError(
                f"episode {self.episode_id}: actions must have shape (T, {ACTION_DIM}), got {self.actions.shape}"
            )
        if self.rewards.shape != (t,):
            raise ValueError(f"episode {self.episode_id}: rewards must have shape ({t},), got {self.rewards.shape}")
        for key, value in self.obs.items():
            if len(value) != t + 1:
                raise ValueError(
                    f"episode {self.episode_id}: obs key '{key}' has {len(value)} rows, expected T+1={t + 1}"
                )

    @property
    def length(self) -> int:
        return len(self.actions)


def validate_obs_keys(
    obs: dict[str, np.ndarray],
    depth_shape: tuple[int, int] | None,
    where: str,
    state_keys=STATE_KEYS,
    depth_keys=DEPTH_KEYS,
) -> None:
    """Raise a one-line ValueError naming the first missing or mis-shaped key (a dataset
    recorded before a key joined the observation spec fails here: collect it again)."""
    for key in state_keys:
        if key not in obs:
            raise ValueError(
                f"{where}: observation key '{key}' missing (the dataset predates the observation "
                f"spec's '{key}', or is not a workbench dataset: collect it again)"
            )
        if obs[key].shape[1:] != (STATE_DIMS[key],):
            raise ValueError(
                f"{where}: observation key '{key}' has shape {obs[key].shape[1:]}, expected ({STATE_DIMS[key]},)"
            )
    if depth_shape is not None:
        for key in depth_keys:
            if key not in obs:
                raise ValueError(f"{where}: observation key '{key}' missing (expected depth keys {tuple(depth_keys)})")
            if obs[key].shape[1:] != tuple(depth_shape):
                raise ValueError(
                    f"{where}: observation key '{key}' has shape {obs[key].shape[1:]}, expected {tuple(depth_shape)}"
                )
