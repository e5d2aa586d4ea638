"""`workbench serve`: the viser workbench page for one run folder."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal


@dataclass
class ServeArgs:
    """Serve the viser workbench (scene, candidates, depth, returns, jobs, export) for a run."""

    run_dir: Path = Path("runs/smoke")
    """Run folder (created if missing). The page opens without trained checkpoints too."""
    host: str = "127.0.0.1"
    """Interface to bind; the default keeps the page local (use `ssh -L 8080:localhost:8080`)."""
    port: int = 8080
    """TCP port of the page."""
    device: str = "cpu"
    """Torch device of policy and critic (cpu or cuda)."""
    num_candidates: int = 16
    """K: candidate chunks per decision."""
    selector: Literal["uncertainty", "softmax", "random", "single"] = "uncertainty"
    """Initial candidate selector (the page can switch it)."""
    task: Literal["nav-place", "nav-pick-nav-place", "nav-open-pick-nav-place"] = "nav-pick-nav-place"
    """Initial task."""
    layout_seed: int = 0
    """Initial layout seed."""
    episode_seed: int = 0
    """Initial episode seed."""


def run(args: ServeArgs) -> None:
    if not 0 < args.port < 65536:
        raise ValueError(f"--port must be in 1..65535, got {args.port}")
    if args.num_candidates < 1:
        raise ValueError(f"--num-candidates must be >= 1, got {args.num_candidates}")
    if args.layout_seed < 0 or args.episode_seed < 0:
        raise ValueError("--layout-seed and --episode-seed must be >= 0")
    from workbench.panels.scene import EpisodeSettings
    from workbench.panels.server import WorkbenchApp

    args.run_dir.mkdir(parents=True, exist_ok=True)
    app = WorkbenchApp(args.run_dir, host=args.host, port=args.port, device=args.device,
                       num_candidates=args.num_candidates, selector=args.selector,
                       settings=EpisodeSettings(args.task, args.layout_seed, args.episode_seed))
    app.start()
    app.serve_forever()
