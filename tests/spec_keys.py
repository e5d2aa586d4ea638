"""Test helper: complete a synthetic observation dict with the observation spec's other state keys.

Synthetic datasets in the tests set the keys a test is about (``object_pos`` ...); the models
read every key of :data:`workbench.obs_spec.STATE_KEYS`, so the rest are filled with zeros
(constant in the data: normalised to zero, no information, no effect on what the test checks).
"""

from __future__ import annotations

import numpy as np
import torch

from workbench.obs_spec import STATE_DIMS


def with_spec_keys(obs: dict) -> dict:
    ref = obs["object_pos"]
    lead = tuple(ref.shape[:-1])
    for key, dim in STATE_DIMS.items():
        if key not in obs:
            obs[key] = (
                torch.zeros(*lead, dim, dtype=ref.dtype)
                if isinstance(ref, torch.Tensor)
                else np.zeros(lead + (dim,), np.asarray(ref).dtype)
            )
    return obs
