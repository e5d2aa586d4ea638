"""The critic Q(s, a) of the method, trained by in-sample planning (``workbench.models.planning``,
``workbench.models.train_critic``), and the decision-time candidate selection."""

from workbench.models.critic.config import AGGREGATIONS, CriticConfig
from workbench.models.critic.model import Critic
from workbench.models.planning import SELECTORS, CandidateSampler, select_candidate

__all__ = ["AGGREGATIONS", "SELECTORS", "CandidateSampler", "Critic", "CriticConfig", "select_candidate"]
