"""Task side: procedural homes, the workbench ManiSkill envs (registered on import), experts."""
from workbench.scenes import tasks  # noqa: F401  (registers the envs with ManiSkill)
from workbench.scenes.tasks import BEHAVIOR_MODES, SUBTASK_ENV_IDS, TASK_ENV_IDS, TASK_MODES, env_id_for  # noqa: F401
