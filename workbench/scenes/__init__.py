"""Task side: procedural homes, the workbench ManiSkill envs (registered on import), experts."""
from workbench.scenes import fast_render  # noqa: F401  (registers the fetch_lowpoly agent)
from workbench.scenes import tasks  # noqa: F401  (registers the envs with ManiSkill)
from workbench.scenes import experts  # noqa: F401  (registers workbench/AnyEpisode-v0, the replay env of mixed demos)
from workbench.scenes.tasks import BEHAVIOR_MODES, SUBTASK_ENV_IDS, TASK_ENV_IDS, TASK_MODES, env_id_for  # noqa: F401
