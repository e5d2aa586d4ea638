"""The return map: every demonstration's path through its house, coloured by its return target at
one planning iteration (the page's Returns tab draws it in the 3D scene; ``workbench export --what
return-map`` writes it as PNG, SVG, PDF and an HTML page with an iteration slider).

The point it makes visible is the paper's: the targets of the place demos are high from the start
(they end in the reward), and with every in-sample planning iteration high values spread backwards
into the navigation and pick demos, across mode boundaries no label marks. Each step of a path
takes the target of the latest decision time at or before it (the critic's samples are decision
times, ``stride`` steps apart). The colour scale is fixed over every iteration of the critic, so a
colour means the same value on every slider position.

Inputs: ``<run>/critic-<aggregation>/returns/iter_<i>.npz`` (train-critic) and the demos' world
poses (:mod:`workbench.data.world_poses`). The behaviour label filters and captions only: a
diagnostic, never an input of a learner.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from workbench.vocabulary import RunPaths

#: colour map of the return targets (page and figures)
CMAP = "viridis"
#: colour scales: discounted returns of a long task are small far from the reward (a navigation demo's
#: targets are ~0.01-0.05 where a place demo's reach 1), so the default is logarithmic
COLOR_SCALES = ("log", "linear")
#: the log scale's floor as a fraction of the largest target (smaller targets take the floor's colour)
LOG_FLOOR = 1e-3


@dataclass
class ReturnMap:
    aggregation: str
    iterations: list[int]
    paths: list  # [workbench.data.world_poses.DemoPath]
    values: dict[int, dict[int, np.ndarray]] = field(default_factory=dict)  # iteration -> episode -> (T+1,)
    vmin: float = 0.0
    vmax: float = 1.0
    layout_seed: int | None = None  # the one layout drawn, or None: every layout in its own frame
    label: str | None = None  # the hidden-label filter (diagnostic), None: every demo
    scale: str = "log"  # one of COLOR_SCALES

    def norm(self):
        """The matplotlib normalisation of the colour scale (the same for every iteration)."""
        from matplotlib.colors import LogNorm, Normalize

        if self.scale not in COLOR_SCALES:
            raise ValueError(f"colour scale must be one of {COLOR_SCALES}, got {self.scale!r}")
        if self.scale == "log" and self.vmax > 0:
            return LogNorm(max(self.vmax * LOG_FLOOR, 1e-12), self.vmax, clip=True)
        return Normalize(self.vmin, self.vmax, clip=True)

    def colors(self, iteration: int, episode_id: int) -> np.ndarray:
        """(T+1, 3) RGB in [0, 1] of one path at ``iteration`` (grey where a step has no target)."""
        from matplotlib import colormaps

        v = self.values[iteration][episode_id]
        norm = self.norm()
        lo = norm.vmin if self.scale == "log" else -np.inf
        rgb = colormaps[CMAP](np.asarray(norm(np.where(np.isfinite(v), np.maximum(v, lo), lo)), float))[:, :3]
        rgb[~np.isfinite(v)] = 0.6
        return rgb


def step_values(t: np.ndarray, returns: np.ndarray, num_steps: int) -> np.ndarray:
    """Per step 0..num_steps-1: the return target of the latest decision time <= the step (NaN
    before the first one)."""
    t = np.asarray(t, np.int64)
    order = np.argsort(t)
    t, returns = t[order], np.asarray(returns, np.float32)[order]
    idx = np.searchsorted(t, np.arange(num_steps), side="right") - 1
    out = np.where(idx >= 0, returns[np.clip(idx, 0, None)], np.nan).astype(np.float32)
    return out


def build_return_map(
    run_dir: Path | str,
    aggregation: str,
    layout_seed: int | None = None,
    label: str | None = None,
    iterations: list[int] | None = None,
    scale: str = "log",
) -> ReturnMap:
    """The map of ``run_dir``'s demos (one layout or all; optionally one hidden label) over the
    critic's planning iterations. A one-line error when the return files or the world poses are
    missing, naming the command that makes them."""
    from workbench.data.demos import find_trajectory
    from workbench.data.world_poses import load_demo_paths, missing_layouts
    from workbench.models.train_critic import read_returns, return_iterations, returns_path

    run_dir = Path(run_dir)
    critic_dir = RunPaths(run_dir).critic(aggregation)
    its = return_iterations(critic_dir)
    if iterations is not None:
        its = [i for i in its if i in set(iterations)]
    if not its:
        raise FileNotFoundError(
            f"{critic_dir}/returns: no iter_*.npz (run `workbench train-critic --run-dir {run_dir}`)"
        )
    traj = find_trajectory(run_dir)
    paths = [p for p in load_demo_paths(traj, layout_seed) if label is None or p.label == label]
    if not paths:
        missing = missing_layouts(traj)
        needed = missing if layout_seed is None else [lay for lay in missing if lay == int(layout_seed)]
        hint = (
            f"run `workbench data world-poses --run-dir {run_dir}`"
            if needed
            else "no demo of the run matches the filter"
        )
        where = f"layout {layout_seed}" if layout_seed is not None else "any layout"
        raise FileNotFoundError(f"{run_dir}: no demo paths for {where} ({hint})")
    if scale not in COLOR_SCALES:
        raise ValueError(f"colour scale must be one of {COLOR_SCALES}, got {scale!r}")
    rmap = ReturnMap(aggregation, its, paths, layout_seed=layout_seed, label=label, scale=scale)
    lo, hi = np.inf, -np.inf
    for it in its:
        _, eps = read_returns(returns_path(critic_dir, it))
        per_ep = {}
        for p in paths:
            er = eps.get(p.episode_id)
            v = (
                step_values(er.t, er.returns, len(p.base))
                if er is not None
                else np.full(len(p.base), np.nan, np.float32)
            )
            per_ep[p.episode_id] = v
            if np.isfinite(v).any():
                lo, hi = min(lo, float(np.nanmin(v))), max(hi, float(np.nanmax(v)))
        rmap.values[it] = per_ep
    if np.isfinite(lo):
        rmap.vmin, rmap.vmax = lo, hi if hi > lo else lo + 1.0
    return rmap


#: base motion per step (m) below which a step is the arm's (the end-effector path is drawn there)
STILL_BASE_M = 1e-3


def manipulation_steps(path) -> np.ndarray:
    """(T,) bool per path segment: the base moved less than :data:`STILL_BASE_M` (read from the
    motion, not from the hidden label)."""
    return np.linalg.norm(np.diff(path.base[:, :2], axis=0), axis=1) < STILL_BASE_M


def segments(points: np.ndarray, colors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Consecutive points as line segments (N-1, 2, D) and their colours (N-1, 2, 3)."""
    pts = np.asarray(points)
    return np.stack([pts[:-1], pts[1:]], 1), np.stack([colors[:-1], colors[1:]], 1)


__all__ = [
    "CMAP",
    "LOG_FLOOR",
    "COLOR_SCALES",
    "STILL_BASE_M",
    "ReturnMap",
    "build_return_map",
    "manipulation_steps",
    "segments",
    "step_values",
]
