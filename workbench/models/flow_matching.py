"""Rectified-flow / conditional flow matching in a few tested lines.

Time convention (the one used everywhere in the workbench):

* ``t = 0`` is pure Gaussian noise ``x0 ~ N(0, I)``, ``t = 1`` is data ``a``.
* Training pairs: ``x_t = (1 - t) * x0 + t * a`` and target velocity ``v* = a - x0``
  (the paper's equations), with ``t ~ U(0, 1)``.
* Sampling integrates ``dx/dt = v(x, t)`` forward from ``t = 0`` (noise) to ``t = 1``
  (data) on a uniform grid of ``steps`` intervals.

The ``flow-matching`` package is not a dependency: what the method needs is this file.
"""

from __future__ import annotations

from typing import Callable, Literal

import torch

Integrator = Literal["euler", "midpoint"]
#: ``velocity_fn(x, t)``: ``x`` of any shape (N, ...), ``t`` a (N,) tensor of times in [0, 1].
VelocityFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def interpolate(x0: torch.Tensor, data: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """``x_t = (1 - t) x0 + t a``; ``t`` has shape (N,) and broadcasts over the trailing dims."""
    t = t.reshape(t.shape + (1,) * (data.ndim - t.ndim))
    return (1.0 - t) * x0 + t * data


def target_velocity(x0: torch.Tensor, data: torch.Tensor) -> torch.Tensor:
    """``v* = a - x0``: the constant velocity of the straight path from noise to data."""
    return data - x0


def sample_time(n: int, device: torch.device | str = "cpu", generator: torch.Generator | None = None) -> torch.Tensor:
    """``t ~ U(0, 1)``, shape (n,)."""
    return torch.rand(n, device=device, generator=generator)


def training_pair(
    data: torch.Tensor, generator: torch.Generator | None = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One flow-matching training example per row of ``data`` (N, ...): returns
    ``(x_t, t, v*)`` with fresh noise and time."""
    x0 = torch.randn(data.shape, device=data.device, dtype=data.dtype, generator=generator)
    t = sample_time(data.shape[0], data.device, generator).to(data.dtype)
    return interpolate(x0, data, t), t, target_velocity(x0, data)


def evaluation_times(steps: int, method: Integrator = "euler") -> list[float]:
    """The times at which :func:`integrate` evaluates the velocity field, in call order (lets a
    model precompute everything that depends on time alone)."""
    dt = 1.0 / steps
    if method == "euler":
        return [i * dt for i in range(steps)]
    return [t for i in range(steps) for t in (i * dt, i * dt + 0.5 * dt)]


def integrate(velocity_fn: VelocityFn, x0: torch.Tensor, steps: int, method: Integrator = "euler") -> torch.Tensor:
    """Integrate ``dx/dt = velocity_fn(x, t)`` from ``t = 0`` (``x0``, noise) to ``t = 1`` (data).

    ``steps`` uniform intervals; ``euler`` calls ``velocity_fn`` once per interval,
    ``midpoint`` (second order) twice, at :func:`evaluation_times` in that order.
    """
    if steps < 1:
        raise ValueError(f"integration steps must be >= 1, got {steps}")
    if method not in ("euler", "midpoint"):
        raise ValueError(f"integrator must be 'euler' or 'midpoint', got {method!r}")
    n = x0.shape[0]
    dt = 1.0 / steps
    x = x0
    for i in range(steps):
        t = torch.full((n,), i * dt, device=x0.device, dtype=x0.dtype)
        if method == "euler":
            x = x.add(velocity_fn(x, t), alpha=dt)
        else:
            x_mid = x + 0.5 * dt * velocity_fn(x, t)
            x = x.add(velocity_fn(x_mid, t + 0.5 * dt), alpha=dt)
    return x
