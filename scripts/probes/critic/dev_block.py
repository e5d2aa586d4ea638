"""The critic variants of issue "the critic earns its pick", measured on a development block.

    .venv/bin/workbench restore --archive results/cpu/tables-cpu3-so-far --run-dir runs/verify
    .venv/bin/workbench collect --run-dir runs/verify --scale cpu --resume
    .venv/bin/python scripts/probes/critic/dev_block.py [--episodes 20]

Needs the committed agent restored into ``runs/verify`` with its demos collected again (above).
Trains, beside the committed critic (per-step discount), a per-chunk critic (``runs/chunk``) and
a per-chunk critic with graded negatives (``runs/chunk-neg``, adopting the first one's K policy
candidates), both with one sample a chunk (``STRIDE``), writes the critic report of each, then
evaluates ``single`` and ``ours`` with each critic on Nav-Open-Pick-Nav-Place episodes of the
development block (episode seeds 200,000,000 + j, training layouts j % 47), never the tables'
episodes. Every step resumes (trained critics and finished episodes are kept). Prints one line
per step and a summary table at the end.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from workbench.reporting.rates import mcnemar_exact
from workbench.stages import critic_done as stage_critic_done
from workbench.vocabulary import DEV_EPISODE_SEED_START

WB = str(Path(sys.executable).with_name("workbench"))
TASK, MAX_STEPS, LAYOUTS, SEED_START = "nav-open-pick-nav-place", 2700, 47, DEV_EPISODE_SEED_START
#: One critic sample a chunk (the cpu preset's stride is 4): half the next contexts whose K = 16
#: candidates are sampled (their cost: results/cpu/critic/README.md).
STRIDE = ("--stride", "8")


def sh(*args: str) -> None:
    print("+", " ".join(args), flush=True)
    subprocess.run(args, check=True)


def agent_folder(src: Path, dst: Path) -> None:
    """``dst`` with ``src``'s policy (hard links) and demos (a symlink): a second critic beside it."""
    if not (dst / "policy").exists():
        shutil.copytree(src / "policy", dst / "policy", copy_function=os.link)
    if not (dst / "demos").exists():
        (dst / "demos").symlink_to((src / "demos").resolve())


def adopt_candidates(src: Path, dst: Path) -> None:
    """The K candidates of ``src``'s critic for ``dst``'s (same policy, demos and sampling)."""
    cache = src / "critic-uncertainty" / "candidates"
    out = dst / "critic-uncertainty" / "candidates"
    if cache.is_dir() and not out.exists():
        out.mkdir(parents=True)
        for f in cache.iterdir():
            os.link(f, out / f.name)


def critic_done(run: Path) -> bool:
    return stage_critic_done(run, "uncertainty")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--base", type=Path, default=Path("runs/verify"))
    ap.add_argument("--cells", type=int, default=6, help="evaluate only the first N cells (single first)")
    args = ap.parse_args()
    base, chunk, neg = args.base, Path("runs/chunk"), Path("runs/chunk-neg")
    if not (base / "policy" / "LATEST").is_file() or not (base / "demos").is_dir():
        sys.exit(f"{base}: restore the committed agent and collect its demos first (see the docstring)")
    t0 = time.time()
    agent_folder(base, chunk)
    if not critic_done(chunk):
        sh(WB, "train-critic", "--run-dir", str(chunk), "--scale", "cpu", "--resume", "--no-progress", *STRIDE)
    agent_folder(base, neg)
    adopt_candidates(chunk, neg)
    if not critic_done(neg):
        sh(
            WB,
            "train-critic",
            "--run-dir",
            str(neg),
            "--scale",
            "cpu",
            "--resume",
            "--no-progress",
            *STRIDE,
            "--negatives",
            "noise",
            "gripper",
            "truncate",
        )
    print(f"[{(time.time() - t0) / 60:.1f} min] critics trained", flush=True)
    heldout = base / "critic-report" / "heldout"
    for run in (base, chunk, neg):
        sh(
            WB,
            "critic-report",
            "--run-dir",
            str(run),
            "--heldout",
            str(heldout),
            "--no-progress",
            "--out",
            f"results/cpu/critic/report-{run.name}",
        )
    print(f"[{(time.time() - t0) / 60:.1f} min] reports written", flush=True)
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
        (chunk, "ours", 1.0),
        (neg, "ours", 1.0),
        (base, "ours", 1.0),
        (neg, "ours", 0.0),
        (chunk, "ours", 0.0),
    ][: args.cells]
    for run, method, pessimism in cells:
        extra = [] if pessimism is None else ["--pessimism", str(pessimism), "--name", f"ours-p{pessimism:g}"]
        sh(WB, "eval", "--run-dir", str(run), "--method", method, *common, *extra)
        print(f"[{(time.time() - t0) / 60:.1f} min] {run.name} {method} p={pessimism} done", flush=True)
    summary(cells)


def summary(cells) -> None:
    """Each cell's successes and its paired comparison with ``single`` (exact McNemar)."""

    def outcomes(run: Path, label: str) -> list[bool]:
        (path,) = (run / "eval").glob(f"{TASK}_{label}_t1_seen_max{MAX_STEPS}_s{SEED_START}/results.json")
        return [bool(r["success"]) for r in json.loads(path.read_text())["episodes"]]

    single = outcomes(cells[0][0], "single")
    print("| critic | rule | successes | - single (points) | discordant (b / c) | McNemar p |")
    print("|---|---|---|---|---|---|")
    for run, method, pessimism in cells:
        label = method if pessimism is None else f"ours-p{pessimism:g}"
        got = outcomes(run, label)
        b = sum(x and not y for x, y in zip(got, single))
        c = sum(y and not x for x, y in zip(got, single))
        rule = "policy alone" if pessimism is None else ("argmax Q" if pessimism == 0 else f"gate {pessimism:g} std")
        print(
            f"| {run.name} | {rule} | {sum(got)}/{len(got)} | {100 * (sum(got) - sum(single)) / len(got):+.0f} | "
            f"{b} / {c} | {mcnemar_exact(b, c):.3f} |"
        )


if __name__ == "__main__":
    main()
