"""`workbench scene`: render a layout top-down and the two depth views to PNGs."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from workbench.vocabulary import Task


@dataclass
class SceneArgs:
    """Render a home layout top-down (with the free-space map) and the robot's two depth views."""

    task: Task = "nav-pick-nav-place"
    """Task whose start state is shown."""
    layout_seed: int = 0
    """Layout seed (>= 0; seeds >= 1,000,000 are the unseen-layout split)."""
    episode_seed: int = 0
    """Episode seed: object, target and robot placement inside the layout."""
    resolution: int = 64
    """Depth camera resolution (pixels per side)."""
    out: Path = Path("runs/scene.png")
    """Output PNG of the top-down view; the depth views go beside it as *_depth.png."""


def run(args: SceneArgs) -> None:
    if args.layout_seed < 0:
        raise ValueError(f"--layout-seed must be >= 0, got {args.layout_seed}")
    if args.episode_seed < 0:
        raise ValueError(f"--episode-seed must be >= 0, got {args.episode_seed}")
    if args.resolution < 1:
        raise ValueError(f"--resolution must be >= 1, got {args.resolution}")
    from workbench.scenes.render import render_scene_pngs

    paths = render_scene_pngs(args.task, args.layout_seed, args.episode_seed, args.resolution, args.out)
    for p in paths:
        print(f"wrote {p}")
