"""The committed skills table's run: per-cell successes, failure reasons and wall time, and the
time of every stage, from what the run folder holds.

    .venv/bin/python results/skills/final_summary.py runs/skills-pfdaxis
"""
import json
import sys
from collections import Counter
from pathlib import Path

from workbench.models.policy_run import policy_checkpoint_meta
from workbench.skills_table import SKILL_METHODS, SPLITS, cell_summary
from workbench.vocabulary import MODES

run = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/skills-pfdaxis")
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
print("eval wall time per method (min, both splits):", {m: round(s / 60, 1) for m, s in wall.items()},
      "total", round(sum(wall.values()) / 60, 1))
for mode in MODES:  # the BC skills: steps, epochs and validation loss from their newest checkpoint
    meta = policy_checkpoint_meta(run / "baselines" / "oracle-bc" / mode)
    if meta is not None:
        ex = meta["extra"]
        tc = ex["train_config"]
        print(f"BC {mode}: {tc['steps']} steps of {tc['batch_size']}, {ex['num_train_samples']} samples, "
              f"{tc['steps'] * tc['batch_size'] / ex['num_train_samples']:.1f} epochs, val loss {ex.get('val_loss'):.4f}")
