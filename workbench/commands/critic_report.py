"""`workbench critic-report`: does the critic's score stand clear of its own noise where it must rank?
(workbench.reporting.critic_report)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

from workbench.vocabulary import Scale


@dataclass
class CriticReportArgs:
    """Per behaviour mode: the first chunk's return target against the critic's MC-dropout std, and
    at held-out contexts the spread of Q over K policy samples against that std."""

    run_dir: Path
    """Run folder with demos/, policy/ and the critic."""
    critic: Optional[Path] = None
    """Critic folder (default <run-dir>/critic-uncertainty)."""
    heldout: Optional[Path] = None
    """Folder of the held-out demos (default <run-dir>/critic-report/heldout; collected there when
    missing, from episode seeds 200,000,000 and up)."""
    per_mode: int = 10
    """Held-out demos per behaviour mode."""
    scale: Scale = "cpu"
    """Collection preset of the held-out demos (the run's)."""
    rollouts: Optional[Path] = None
    """Held-out rollouts of the agent (`workbench rollouts --episode-seed-start 200000000 --out DIR`):
    adds per env the rollout AUC, the overrides and the release correlation."""
    out: Optional[Path] = None
    """Folder of critic_report.json / .md (default <run-dir>/critic-report/<critic folder name>)."""
    device: Literal["cpu", "cuda"] = "cpu"
    progress: bool = True


def run(args: CriticReportArgs) -> None:
    from workbench.reporting.critic_report import critic_report
    from workbench.system.checks import check_positive, check_run_dir

    check_run_dir(args.run_dir)
    check_positive("--per-mode", args.per_mode)
    if args.critic is not None and not args.critic.is_dir():
        raise FileNotFoundError(f"--critic {args.critic}: no critic folder")
    if args.rollouts is not None and not (args.rollouts / "episodes").is_dir():
        raise FileNotFoundError(f"--rollouts {args.rollouts}: no rollout folder (no episodes/)")
    report = critic_report(
        args.run_dir,
        args.critic,
        args.heldout,
        args.per_mode,
        args.scale,
        args.device,
        args.out,
        args.progress,
        args.rollouts,
    )
    print(report.markdown())
