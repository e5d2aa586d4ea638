"""The multi-modal flow-matching policy: ``FlowMatchingPolicy`` and its ``FlowPolicyConfig``."""

from workbench.models.policy.config import FlowPolicyConfig
from workbench.models.policy.model import FlowMatchingPolicy, obs_to_torch, save_policy_checkpoint

__all__ = ["FlowMatchingPolicy", "FlowPolicyConfig", "obs_to_torch", "save_policy_checkpoint"]
