"""`workbench data stats`: per-mode counts, lengths, expert success and the stitching diagnostic
of a run's demos (see :mod:`workbench.data.stats`). `workbench data world-poses`: replay the
demos to store where each went in its house (the return map's paths, :mod:`workbench.data.world_poses`)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal, Optional

import tyro


@dataclass
class DataArgs:
    """Inspect a run's demonstration dataset (a diagnostic: it reads the behaviour labels)."""

    action: tyro.conf.Positional[Literal["stats", "world-poses"]]
    """What to do: stats (per-mode figures), world-poses (replay the demos for the return map; resumable)."""
    run_dir: Path
    """Run folder with demos/ (from `workbench collect`)."""
    full_task: bool = False
    """The skill-labeled full-task demos (demos/full_task/) instead of the sub-task demos."""
    json_out: Optional[Path] = None
    """Also write the figures as JSON here (a new file; an existing one is not overwritten)."""
    progress: bool = True
    """Progress bar (world-poses)."""


def run(args: DataArgs) -> None:
    from workbench.data.collect import SEED_RECORD
    from workbench.data.demos import find_full_task_trajectory, find_trajectory
    from workbench.data.stats import dataset_stats, format_stats
    from workbench.system.atomic import atomic_write_json
    from workbench.system.checks import check_output_file, check_run_dir

    check_run_dir(args.run_dir)
    if args.json_out is not None:
        check_output_file(args.json_out, "--json-out")
    if args.json_out is not None and args.json_out.exists():
        raise FileExistsError(f"--json-out {args.json_out}: exists (choose a new path)")
    path = find_full_task_trajectory(args.run_dir) if args.full_task else find_trajectory(args.run_dir)
    if args.action == "world-poses":
        from workbench.data.world_poses import compute_world_poses, load_demo_paths

        out = compute_world_poses(path, progress=args.progress)
        paths = load_demo_paths(path)
        worst = max((p.replay_error_m for p in paths), default=float("nan"))
        print(f"{out}: {len(paths)} demos; largest replay error {worst:.2e} m (object - end-effector at the last step)")
        return
    record = path.parent / SEED_RECORD
    expert = json.loads(record.read_text()).get("expert_stats") if record.exists() else None
    modes, overlaps = dataset_stats(path, expert)
    print(f"{path}")
    print(format_stats(modes, overlaps))
    if args.json_out is not None:
        atomic_write_json(
            args.json_out,
            {
                "file": str(path),
                "modes": [asdict(m) for m in modes],
                "overlap": [dict(asdict(o), ratio=o.ratio) for o in overlaps],
            },
        )
