"""`workbench replay`: ManiSkill's trajectory replay tool with the workbench envs registered."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional


@dataclass
class ReplayArgs:
    """Replay a workbench trajectory file with mani_skill.trajectory.replay_trajectory (e.g. to
    check it, convert observation modes or save videos)."""

    traj_path: Path
    """Trajectory .h5 (its .json must sit beside it)."""
    obs_mode: Optional[str] = None
    """Observation mode to record (default: the file's)."""
    save_traj: bool = False
    """Write the replayed trajectory beside the input (never over it)."""
    save_video: bool = False
    """Save videos of the replays."""
    count: Optional[int] = None
    """Replay only the first COUNT episodes."""
    use_env_states: bool = False
    """Replay by recorded env states instead of actions (needs env_states in the file)."""
    num_envs: int = 1
    """Parallel replay processes."""


def run(args: ReplayArgs) -> None:
    if not args.traj_path.exists():
        raise FileNotFoundError(f"{args.traj_path}: no such trajectory file")
    if not args.traj_path.with_suffix(".json").exists():
        raise FileNotFoundError(f"{args.traj_path.with_suffix('.json')}: missing (the replay tool needs it)")
    from mani_skill.trajectory import replay_trajectory as tool

    import workbench.scenes.experts  # noqa: F401  (registers workbench/AnyEpisode-v0 and the task envs)

    tool_args = tool.Args(
        traj_path=str(args.traj_path),
        obs_mode=args.obs_mode,
        save_traj=args.save_traj,
        save_video=args.save_video,
        count=args.count,
        use_env_states=args.use_env_states,
        num_envs=args.num_envs,
    )
    tool.main(tool_args)
