"""The critic refit on the agent's own rollouts (issue "the critic earns its pick", item 4), on a
development block.

    .venv/bin/python scripts/probes/critic/dev_block.py      # first: runs/verify, runs/chunk-neg
    .venv/bin/python scripts/probes/critic/rollouts_refit.py [--episodes 20]

1. ``workbench rollouts`` with the per-chunk + negatives agent of ``runs/chunk-neg`` in the
   training layouts (24 episodes in each of the six sub-task envs and the three tasks, seeds from
   300,000,000), and held-out rollouts of the development block (8 a env, seeds from 200,000,000);
2. the refit of that critic on demos + rollouts, once as is (``runs/ro``) and once with the
   Cal-QL-style push-down of unexecuted candidates (``runs/ro-push``); each folder holds the
   policy (hard links), the demos and rollouts (symlinks) and a copy of the offline critic;
3. the critic report of the offline critic and of both refits on the held-out rollouts;
4. ``ours`` with each refit critic on the 20 development episodes of Nav-Open-Pick-Nav-Place
   that ``dev_block.py`` measured ``single`` on (episode seeds 200,000,000 + j, layouts j % 47).

Every step resumes. Prints a line per step and the summary table of dev_block.py.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from pathlib import Path

from workbench.models.critic import Critic

sys.path.insert(0, str(Path(__file__).parent))
from dev_block import LAYOUTS, MAX_STEPS, SEED_START, TASK, WB, agent_folder, sh, summary  # noqa: E402


def refit_folder(src: Path, dst: Path) -> None:
    """``dst``: ``src``'s policy, demos and rollouts, and a copy of its offline critic (no candidates)."""
    agent_folder(src, dst)
    critic = dst / "critic-uncertainty"
    if not critic.exists():
        tmp = dst / ".critic.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.copytree(src / "critic-uncertainty", tmp, ignore=shutil.ignore_patterns("candidates", "tb"))
        os.replace(tmp, critic)
    if not (dst / "rollouts").exists():
        (dst / "rollouts").symlink_to((src / "rollouts").resolve())


def refit_done(run: Path) -> bool:
    return bool(Critic.from_checkpoint(run / "critic-uncertainty").config.extra.get("refit"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--cells", type=int, default=4, help="evaluate only the first N cells")
    args = ap.parse_args()
    base, agent = Path("runs/verify"), Path("runs/chunk-neg")
    if not (agent / "critic-uncertainty" / "state.json").exists():
        sys.exit(f"{agent}: run scripts/probes/critic/dev_block.py first")
    t0 = time.time()
    sh(WB, "rollouts", "--run-dir", str(agent), "--scale", "cpu", "--workers", "2", "--resume", "--no-progress")
    heldout = agent / "critic-report" / "rollouts-heldout"
    sh(
        WB,
        "rollouts",
        "--run-dir",
        str(agent),
        "--scale",
        "cpu",
        "--episodes",
        "8",
        "--episode-seed-start",
        str(SEED_START),
        "--out",
        str(heldout),
        "--workers",
        "2",
        "--resume",
        "--no-progress",
    )
    print(f"[{(time.time() - t0) / 60:.1f} min] rollouts recorded", flush=True)
    variants = {Path("runs/ro"): ["--pushdown-weight", "0"], Path("runs/ro-push"): ["--pushdown-weight", "1"]}
    for run, flags in variants.items():
        refit_folder(agent, run)
        if not refit_done(run):
            sh(WB, "train-critic", "--run-dir", str(run), "--refit", "--no-progress", *flags)
    print(f"[{(time.time() - t0) / 60:.1f} min] critics refit", flush=True)
    for run in (agent, *variants):
        sh(
            WB,
            "critic-report",
            "--run-dir",
            str(run),
            "--heldout",
            str(base / "critic-report" / "heldout"),
            "--rollouts",
            str(heldout),
            "--no-progress",
            "--out",
            f"results/cpu/critic/report-{run.name}",
        )
    common = [
        "--task",
        TASK,
        "--seeds",
        "1",
        "--episodes",
        str(args.episodes),
        "--episode-seed-start",
        str(SEED_START),
        "--max-steps",
        str(MAX_STEPS),
        "--num-layouts",
        str(LAYOUTS),
        "--workers",
        "2",
        "--no-progress",
    ]
    cells = [
        (base, "single", None),
        (Path("runs/ro"), "ours", 1.0),
        (Path("runs/ro"), "ours", 0.0),
        (Path("runs/ro-push"), "ours", 1.0),
    ][: args.cells]
    for run, method, pessimism in cells:
        extra = [] if pessimism is None else ["--pessimism", str(pessimism), "--name", f"ours-p{pessimism:g}"]
        sh(WB, "eval", "--run-dir", str(run), "--method", method, *common, *extra)
        print(f"[{(time.time() - t0) / 60:.1f} min] {run.name} {method} p={pessimism} done", flush=True)
    summary(cells)


if __name__ == "__main__":
    main()
