"""Graded negatives for the critic: corrupted copies of a demo's chunk that must score below it.

Why: trained on successful demos alone, the critic's targets within one behaviour mode differ
only in time-to-go, so its ranking of a mode's K samples is extrapolation (docs/findings.md,
"Critic report"). Every published case where re-ranking generated actions helps gives the critic
chunks worse than the demo's (V-GPS, VGAS, Cal-QL); VGAS grades them by their distance to the demo
chunk. Built here from the demos alone, no new data:

* ``noise``: the arm and base commands with Gaussian noise (std :data:`NOISE_STD` in action units),
  the gripper kept: the same behaviour, executed off the demo's path (a release off target);
* ``gripper``: the chunk's gripper command flipped: a release where the demo holds (early), a
  hold where it releases (late), a grasp closed short of the object;
* ``truncate``: the motion stops halfway through the chunk (zero deltas for its second half).

The target of a negative is the demo chunk's target scaled down by its distance,
``R * max(0, 1 - beta * d)``, with ``d`` the root-mean-square difference of the two chunks in
half action units (so ``d`` is in [0, 1]; the gripper counts as one of the 10 dimensions).
"""

from __future__ import annotations

import torch

from workbench.action_spec import GRIPPER_INDEX

#: The kinds :func:`corrupt` makes.
NEGATIVE_KINDS = ("noise", "gripper", "truncate")
#: std of the ``noise`` kind, in action units ([-1, 1] a dimension).
NOISE_STD = 0.3


def corrupt(chunks: torch.Tensor, kinds: tuple[str, ...], generator: torch.Generator | None = None) -> torch.Tensor:
    """One corrupted copy of every chunk (B, H, 10), each of a kind drawn uniformly from ``kinds``."""
    unknown = set(kinds) - set(NEGATIVE_KINDS)
    if not kinds or unknown:
        raise ValueError(f"negative kinds must be some of {NEGATIVE_KINDS}, got {kinds!r}")
    b, h, _ = chunks.shape
    device = chunks.device
    pick = torch.randint(len(kinds), (b,), generator=generator, device="cpu").to(device)
    out = chunks.clone()
    for i, kind in enumerate(kinds):
        rows = pick == i
        if not rows.any():
            continue
        part = out[rows]
        if kind == "noise":
            noise = torch.randn(part.shape, generator=generator, device="cpu").to(device) * NOISE_STD
            noise[..., GRIPPER_INDEX] = 0.0
            part = (part + noise).clamp(-1.0, 1.0)
        elif kind == "gripper":
            part[..., GRIPPER_INDEX] = -part[..., GRIPPER_INDEX]
        else:  # truncate: the second half of the motion does not happen
            keep = part[..., GRIPPER_INDEX].clone()
            part[:, h // 2 :] = 0.0
            part[..., GRIPPER_INDEX] = keep
        out[rows] = part
    return out


def chunk_distance(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(B,) root-mean-square difference of two chunk batches (B, H, 10) in half action units, in [0, 1]."""
    return ((a - b) / 2.0).pow(2).mean(dim=(-1, -2)).sqrt()


def graded_targets(returns: torch.Tensor, demo: torch.Tensor, negative: torch.Tensor, beta: float) -> torch.Tensor:
    """``R * max(0, 1 - beta * d(negative, demo))`` (B,) in return units."""
    return returns * (1.0 - beta * chunk_distance(negative, demo)).clamp(min=0.0)


__all__ = ["NEGATIVE_KINDS", "NOISE_STD", "chunk_distance", "corrupt", "graded_targets"]
