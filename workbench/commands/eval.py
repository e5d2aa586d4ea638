"""`workbench eval`: headless evaluation of one method on one task, resumable, results.json.

Exit status 0 whenever the evaluation ran, whatever the success rate. Finished episodes are
kept under ``<run>/eval/<name>/episodes/`` and are not re-run after a kill; see
:mod:`workbench.runners.evaluation` for the episode split and the results schema.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

from workbench.commands.flags import field_to_flag
from workbench.presets import NUM_CANDIDATES
from workbench.vocabulary import EVAL_EPISODE_SEED_START, Method, RunPaths, Scale, TaskOrMode


@dataclass
class EvalArgs:
    """Evaluate a method on a task over seeds x episodes (same episodes for every method)."""

    run_dir: Path
    """Run folder holding the checkpoints (policy/, critic-<aggregation>/, baselines/)."""
    task: TaskOrMode = "nav-pick-nav-place"
    """Task to evaluate, or one behaviour mode (run in its sub-task env from that sub-task's start
    distribution; success is the sub-task's own check, the step limit 1200, twice the experts')."""
    method: Method = "ours"
    """ours: K candidates + uncertainty critic; single: 1 candidate, no critic; random: K, random pick;
    softmax: K + softmax-trained critic; oracle-expert / oracle-bc: privileged plan + experts / BC skills;
    skill-transformer: the skill-labeled full-task imitation baseline."""
    seeds: Optional[int] = None
    """Number of evaluation seeds (0 .. seeds-1); each runs all episodes (default from --scale: smoke 2,
    cpu 1, paper 3)."""
    episodes: Optional[int] = None
    """Episodes per seed (default from --scale: smoke 1, cpu 50, paper 100, as a table cell has)."""
    num_targets: int = 1
    """Chained targets per episode (1..5); success is reported up to each target."""
    episode_seed_start: int = EVAL_EPISODE_SEED_START
    """Episode seed of the first evaluation episode (episode j uses start + j)."""
    unseen_layouts: bool = False
    """Evaluate in layouts never trained on (layout seeds >= 1,000,000) instead of the training layouts."""
    video: bool = False
    """Write an mp4 per episode (head depth + top-down view) under <run>/eval/<name>/videos/."""
    out: Optional[Path] = None
    """Also write the results JSON here (it always lands in <run>/eval/<name>/results.json)."""
    max_steps: Optional[int] = None
    """Episode step limit in control steps (default from --scale, as a table cell has: smoke and cpu 900 /
    1800 / 2700 for the three tasks and 5000 for chained targets, paper 5000 = the paper's; a behaviour
    mode 1200)."""
    scale: Scale = "cpu"
    """Preset for --seeds, --episodes and --max-steps (workbench.presets.EXPERIMENT_PRESETS: a cell of
    `workbench eval` at a scale is the table cell of `workbench experiment` at that scale)."""
    num_layouts: Optional[int] = None
    """Training layouts the episodes cycle through (default: those of the run's demos, else 4)."""
    num_candidates: int = NUM_CANDIDATES
    """K: candidates per decision for ours/random/softmax."""
    execute_horizon: Optional[int] = None
    """Actions of each chosen chunk executed before the next decision (default: H, the whole chunk)."""
    pessimism: Optional[float] = None
    """The critic ranks the K candidates by mean - PESSIMISM x std of its MC-dropout Q and replaces
    the policy's own sample (candidate 0) only where that bound clears the sample's mean + PESSIMISM
    x std (default 3; 0: the paper's argmax of the deterministic Q). Use --name to keep the cells apart."""
    critic_step: Optional[int] = None
    """Checkpoint step of the critic to decide with (default: its newest; after `train-critic --refit`
    the last planning iteration's step is the offline critic). Use --name to keep the cells apart."""
    workers: int = 1
    """Processes running episodes in parallel (one torch thread each); all seeds of an episode
    index go to the same worker, so deterministic methods still copy seed 0's record."""
    grasp_mode: Literal["magic", "physical"] = "magic"
    """Grasping in the eval env (use the mode the demos were collected in)."""
    device: str = "cpu"
    """Torch device of the models (cpu or cuda)."""
    name: Optional[str] = None
    """Label replacing the method in the eval folder name (e.g. a task-specific agent's run)."""
    progress: bool = True
    """Show the progress bar."""


def run(args: EvalArgs) -> None:
    from workbench.presets import EXPERIMENT_PRESETS
    from workbench.runners.evaluation import EvalSpec, evaluate_method, layouts_of_run
    from workbench.system.checks import check_output_file, check_positive, check_run_dir

    for flag, value in (
        ("--seeds", args.seeds),
        ("--workers", args.workers),
        ("--episodes", args.episodes),
        ("--max-steps", args.max_steps),
        ("--num-layouts", args.num_layouts),
        ("--num-candidates", args.num_candidates),
        ("--execute-horizon", args.execute_horizon),
    ):
        check_positive(flag, value)
    check_positive("--episode-seed-start", args.episode_seed_start, 0)
    check_positive("--critic-step", args.critic_step, 0)
    if args.pessimism is not None and not args.pessimism >= 0:
        raise ValueError(f"--pessimism must be >= 0 (standard deviations), got {args.pessimism}")
    check_run_dir(args.run_dir)
    if args.out is not None:
        check_output_file(args.out, "--out")
    preset = EXPERIMENT_PRESETS[args.scale]  # a flag given wins over its preset
    seeds = preset.seeds if args.seeds is None else args.seeds
    episodes = preset.episodes if args.episodes is None else args.episodes
    max_steps = preset.step_limit(args.task, args.num_targets) if args.max_steps is None else args.max_steps
    try:
        spec = EvalSpec(
            task=args.task,
            method=args.method,
            seeds=list(range(seeds)),
            episodes=episodes,
            num_targets=args.num_targets,
            episode_seed_start=args.episode_seed_start,
            unseen_layouts=args.unseen_layouts,
            num_layouts=args.num_layouts or layouts_of_run(args.run_dir) or 4,
            max_steps=max_steps,
            scale=args.scale,
            label=args.name,
        )
    except ValueError as exc:  # the library names its fields; the user typed flags
        raise ValueError(field_to_flag(str(exc), "EvalSpec")) from None
    results = evaluate_method(
        spec,
        args.run_dir,
        out=args.out,
        video=args.video,
        device=args.device,
        num_candidates=args.num_candidates,
        execute_horizon=args.execute_horizon,
        grasp_mode=args.grasp_mode,
        progress=args.progress,
        workers=args.workers,
        pessimism=args.pessimism,
        critic_step=args.critic_step,
    )
    print(
        f"{spec.name}: success {results['success_rate_mean']:.1f} ± {results['success_rate_std']:.1f} % "
        f"over {len(spec.seeds)} seeds x {spec.episodes} episodes -> "
        f"{args.out or RunPaths(args.run_dir).eval_cell(spec.name) / 'results.json'}"
    )
