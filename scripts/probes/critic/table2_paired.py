"""Table 2 on more paired episodes: every row on the same Nav-Open-Pick-Nav-Place episodes.

    .venv/bin/python scripts/probes/critic/table2_paired.py --run-dir runs/t2-100 --episodes 100 [--evaluate]

Needs a run folder holding the agent (``policy/``, and ``critic-uncertainty/`` with the offline
critic at its last planning step and the refit as the next one, as ``rollouts_refit.py`` leaves
``runs/ro-push``). With ``--evaluate`` it runs the missing episodes of each row (``workbench eval``,
resumable: a cell folder copied in with fewer episodes is extended, its episodes kept); without,
it only reads the cells. Episode j is the tables' own (training house ``j % 47``, start seed
``100,000,000 + j``): this is a table run, never a place to tune. Prints each row's successes with
its 95 % Wilson interval, then the exact McNemar p of each pair over the episodes both rows hold.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from workbench.reporting.rates import paired_comparison, wilson_interval
from workbench.runners.evaluation import episode_path, read_record

WB = str(Path(sys.executable).with_name("workbench"))
TASK, MAX_STEPS = "nav-open-pick-nav-place", 2700
#: row -> (eval flags, cell label); the offline critic is the refit's previous checkpoint step
ROWS = {
    "single": (["--method", "single"], "single"),
    "random": (["--method", "random"], "random"),
    "ours (refit + push-down, gate 3 std)": (["--method", "ours", "--pessimism", "3", "--name", "ours-p3"], "ours-p3"),
    "paper's rule (offline critic, argmax)": (
        ["--method", "ours", "--pessimism", "0", "--critic-step", "2", "--name", "ours-paper"],
        "ours-paper",
    ),
}
PAIRS = [
    ("ours (refit + push-down, gate 3 std)", "single"),
    ("paper's rule (offline critic, argmax)", "single"),
    ("ours (refit + push-down, gate 3 std)", "paper's rule (offline critic, argmax)"),
    ("random", "single"),
]


def cell(run_dir: Path, label: str, episodes: int) -> dict:
    """The finished episodes of one row's cell, as results.json holds them (a cell still running
    has no results.json yet): what :func:`workbench.reporting.rates.paired_comparison` pairs."""
    folder = run_dir / "eval" / f"{TASK}_{label}_t1_seen_max{MAX_STEPS}_s100000000"
    records = [read_record(episode_path(folder, 0, j)) for j in range(episodes)]
    return {"task": TASK, "max_steps": MAX_STEPS, "seeds": [0], "episodes": [r for r in records if r is not None]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run-dir", type=Path, required=True)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--evaluate", action="store_true", help="run the missing episodes of every row first")
    args = ap.parse_args()
    if not (args.run_dir / "policy").is_dir():
        sys.exit(f"--run-dir {args.run_dir}: no policy/ (see this script's docstring)")
    if args.evaluate:
        for flags, _ in ROWS.values():
            subprocess.run(
                [WB, "eval", "--run-dir", str(args.run_dir), "--task", TASK, "--seeds", "1", "--episodes",
                 str(args.episodes), "--max-steps", str(MAX_STEPS), "--workers", "2", "--no-progress", *flags],
                check=True,
            )  # fmt: skip
    got = {row: cell(args.run_dir, label, args.episodes) for row, (_, label) in ROWS.items()}
    print("| row | successes / episodes | % [95 % Wilson] |\n|---|---|---|")
    for row, res in got.items():
        if res["episodes"]:
            k, n = sum(bool(e["success"]) for e in res["episodes"]), len(res["episodes"])
            lo, hi = wilson_interval(k, n)
            print(f"| {row} | {k}/{n} | {100 * k / n:.0f} [{lo:.0f}, {hi:.0f}] |")
    print(
        "\n| pair | paired episodes | a only / b only | difference (points) | exact McNemar p |\n|---|---|---|---|---|"
    )
    for a, b in PAIRS:
        if got[a]["episodes"] and got[b]["episodes"]:
            c = paired_comparison(a, got[a], b, got[b])
            print(f"| {a} vs {b} | {c.episodes} | {c.only_a} / {c.only_b} | {c.difference:+.0f} | {c.p_value:.3f} |")


if __name__ == "__main__":
    main()
