"""Task side: procedural homes, the workbench ManiSkill envs (registered on import), experts."""

from workbench.scenes import (
    experts,  # noqa: F401
    fast_render,  # noqa: F401  (registers the fetch_lowpoly agent)
    subtasks,  # noqa: F401  (registers the sub-task envs and workbench/AnyEpisode-v0)
    tasks,  # noqa: F401  (registers the task envs with ManiSkill)
)
from workbench.scenes.tasks import BEHAVIOR_MODES, SUBTASK_ENV_IDS, TASK_ENV_IDS, TASK_MODES, env_id_for  # noqa: F401
