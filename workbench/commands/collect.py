"""`workbench collect`: scripted-expert demonstrations in ManiSkill's trajectory format."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

from workbench.vocabulary import Scale


@dataclass
class CollectArgs:
    """Run the scripted experts in the sub-task envs (state mode), keep the successful demos and
    render their depth by replay into <run>/demos/trajectory.depth.pd_joint_delta_pos.physx_cpu.h5."""

    run_dir: Path
    """Run folder; demos go to <run-dir>/demos/ (full-task demos to <run-dir>/demos/full_task/)."""
    scale: Scale = "smoke"
    """Preset: smoke = 2 demos per mode on 2 layouts; cpu = 100 per mode on 50 layouts; paper = 6,400 per mode on 1,000 layouts."""
    modes: Optional[tuple[str, ...]] = None
    """Behaviour modes to collect (default all six; with --full-task: the tasks, default all three)."""
    per_mode: Optional[int] = None
    """Demos kept per mode (overrides the preset)."""
    num_layouts: Optional[int] = None
    """Training layouts the demos are spread over (overrides the preset)."""
    workers: int = 2
    """Worker processes."""
    resume: bool = False
    """Continue an interrupted collection in the same run folder (finished shards are kept)."""
    full_task: bool = False
    """Collect complete-task demos from the oracle composition with a per-step skill label (traj_<i>/skill)."""
    grasp_mode: Literal["magic", "physical"] = "magic"
    """Grasp model of the env (magic = Habitat-style attach)."""
    depth_resolution: int = 64
    """Depth image side in pixels."""
    depth: Optional[bool] = None
    """Render both depth cameras into the dataset (default: the preset's; smoke and paper yes, cpu no:
    the cpu policies are state + range scan). Without depth the file is trajectory.state_dict.*.h5."""
    noise: bool = True
    """Bounded expert action noise for diverse demos."""
    perturb: Optional[float] = None
    """DART perturbation: std (normalised action units) of a correlated offset added to the executed
    actions while the labels stay the expert's clean commands, so the demos show corrections
    (default: the preset's; 0 turns it off)."""
    approach_offset: Optional[float] = None
    """Radius (m) of a per-episode offset of the manipulation experts' pre-poses across the approach
    axis, so the demos' final approaches start off-axis (default: the preset's, 0: no gain, see
    docs/findings.md, "Approach offsets off by default")."""
    hold_turn_scale: Optional[float] = None
    """Fraction of the DART burst on the turn rate while the open-drawer base holds its yaw under the
    moving arm (the pregrasp), so the demos turn the base back there (default: the preset's)."""
    carry_arm_scale: Optional[float] = None
    """Fraction of the DART burst on the arm while a navigation expert holds the tuck, so the demos
    show the arm pulled back into the tuck while driving (default: the preset's)."""
    hold_offset_std: Optional[float] = None
    """Std (m, each axis of the gripper frame) of the held object's offset from the finger centre
    in the nav_to_place and place starts, where a learned pick leaves it (default 0: snapped to
    the fingers; docs/findings.md, "The place's hand-over")."""
    open_drawer_share: Optional[float] = None
    """Share of the place starts with the drawer left open, as the longest task leaves it
    (default 0: shut)."""
    seed: int = 0
    """Expert noise seed."""
    episode_seed_offset: int = 0
    """Added to every episode seed: 0 for training demos; e.g. 200000000 for a held-out development
    block (disjoint from the training seeds and from the tables' episodes)."""


def run(args: CollectArgs) -> None:
    from workbench.commands.flags import FlagErrors
    from workbench.data.collect import collect, preset_config
    from workbench.system.checks import check_run_dir

    check_run_dir(args.run_dir, must_exist=False)
    with FlagErrors(CollectArgs, "CollectConfig"):
        cfg = preset_config(
            args.run_dir,
            args.scale,
            modes=tuple(args.modes) if args.modes else None,
            per_mode=args.per_mode,
            num_layouts=args.num_layouts,
            workers=args.workers,
            resume=args.resume,
            full_task=args.full_task,
            grasp_mode=args.grasp_mode,
            depth_resolution=args.depth_resolution,
            depth=args.depth,
            noise=args.noise,
            perturb=args.perturb,
            approach_offset=args.approach_offset,
            hold_turn_scale=args.hold_turn_scale,
            carry_arm_scale=args.carry_arm_scale,
            hold_offset_std=args.hold_offset_std,
            open_drawer_share=args.open_drawer_share,
            seed=args.seed,
            episode_seed_offset=args.episode_seed_offset,
        )
    path = collect(cfg)
    print(f"wrote {path}")
