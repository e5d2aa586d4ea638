"""The committed skills table's run: per-cell successes, failure reasons and wall time, and the
time of every stage, from what the run folder holds.

    .venv/bin/python scripts/probes/skills/final_summary.py --run-dir runs/skills-pfdaxis
    .venv/bin/python scripts/probes/skills/final_summary.py --run-dir results/skills/final   # the cells alone

Needs a run folder of ``workbench experiment skills`` (its ``eval/<cell>/results.json``; the BC
skills' lines need its ``baselines/oracle-bc/<mode>``). ``results/skills/final`` holds the committed
table's cells, so the cell part runs from a fresh checkout. Made results/skills/final/summary.txt
(results/skills/README.md).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

from workbench.experiments.skills import SKILL_METHODS, SPLITS, cell_summary
from workbench.models.policy_run import policy_checkpoint_meta
from workbench.vocabulary import MODES, RunPaths


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--run-dir",
        type=Path,
        required=True,
        help="run folder of `workbench experiment skills` (or results/skills/final)",
    )
    run = ap.parse_args().run_dir
    if not (run / "eval").is_dir():
        sys.exit(
            f"{run}/eval: no eval cells (needs the run folder of `workbench experiment skills --scale cpu "
            f"--run-dir {run}`, or results/skills/final)"
        )
    wall = Counter()
    for split in SPLITS:
        print(f"{split}: " + " ".join(f"{m:>14s}" for m in SKILL_METHODS))
        for mode in MODES:
            row = []
            for method in SKILL_METHODS:
                f = run / "eval" / f"{mode}_{method}_t1_{split}_max1200_s100000000" / "results.json"
                if not f.exists():
                    row.append("--")
                    continue
                r = json.loads(f.read_text())
                c = cell_summary(r)
                wall[method] += float(r.get("wall_s") or 0.0)
                row.append(f"{c['successes']}/{c['episodes']}")
            print(f"  {mode:18s}" + " ".join(f"{x:>14s}" for x in row))
    print(
        "eval wall time per method (min, both splits):",
        {m: round(s / 60, 1) for m, s in wall.items()},
        "total",
        round(sum(wall.values()) / 60, 1),
    )
    for mode in MODES:  # the BC skills: steps, epochs and validation loss from their newest checkpoint
        meta = policy_checkpoint_meta(RunPaths(run).oracle_bc(mode))
        if meta is not None:
            ex = meta["extra"]
            tc = ex["train_config"]
            print(
                f"BC {mode}: {tc['steps']} steps of {tc['batch_size']}, {ex['num_train_samples']} samples, "
                f"{tc['steps'] * tc['batch_size'] / ex['num_train_samples']:.1f} epochs, "
                f"val loss {ex.get('val_loss'):.4f}"
            )


if __name__ == "__main__":
    main()
