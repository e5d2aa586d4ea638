"""Privileged scripted experts, one per behaviour mode, and the oracle task plans.

``make_expert(mode)`` returns the expert of one of the six behaviour modes
(:data:`workbench.scenes.tasks.BEHAVIOR_MODES`); :mod:`.plans` composes them into full tasks.
``ANY_EPISODE_ENV_ID`` (the env the collected datasets name, so ManiSkill's replay tool can replay
every mode from one file) is re-exported from :mod:`workbench.scenes.subtasks`.
"""

from __future__ import annotations

from workbench.scenes.experts.base import Expert, ExpertBase, NoiseConfig
from workbench.scenes.experts.drawer import OpenDrawerExpert, PickFromDrawerExpert
from workbench.scenes.experts.manipulation import PickExpert, PlaceExpert
from workbench.scenes.experts.navigation import NavigationExpert

EXPERTS = {
    "nav_to_pick": lambda **kw: NavigationExpert("nav_to_pick", **kw),
    "pick": PickExpert,
    "open_drawer": OpenDrawerExpert,
    "pick_from_drawer": PickFromDrawerExpert,
    "nav_to_place": lambda **kw: NavigationExpert("nav_to_place", **kw),
    "place": PlaceExpert,
}


def make_expert(mode: str, noise: NoiseConfig | None = None, seed: int = 0) -> ExpertBase:
    """The scripted expert of behaviour ``mode``; one-line error for an unknown mode."""
    if mode not in EXPERTS:
        raise ValueError(f"unknown behaviour mode {mode!r}; expected one of {list(EXPERTS)}")
    return EXPERTS[mode](noise=noise, seed=seed)


from workbench.scenes.experts.plans import ANY_EPISODE_ENV_ID, TASK_PLANS, OracleComposition, TaskPlan, plan_for  # noqa: E402,F401

__all__ = [
    "Expert",
    "ExpertBase",
    "NoiseConfig",
    "make_expert",
    "EXPERTS",
    "TASK_PLANS",
    "TaskPlan",
    "OracleComposition",
    "plan_for",
    "ANY_EPISODE_ENV_ID",
    "NavigationExpert",
    "PickExpert",
    "PickFromDrawerExpert",
    "OpenDrawerExpert",
    "PlaceExpert",
]
