"""The eleventh run's skills table (workbench.experiments.skills' format) from its committed eval
records and the tenth run's `single` cells: `ours` and `single` on training and unseen layouts and
the scripted `oracle-expert` on training layouts, 50 held-out starts a cell, 95 % Wilson intervals.
`oracle-bc` was not run on these demos (--). The column of a record is the label in its file name:
`ours-gated` (open_drawer and place, the probe of the rule now committed, identical picks) counts as
`ours`; the bound-argmax cells (`ours-lcbargmax*`) are left out.

    .venv/bin/python scripts/probes/skills/eleventh_run_table.py   # writes OUT/tables/skills.md / .csv / .json

Needs only committed files (the defaults: results/skills/superseded/eval-eleventh and eval-tenth),
so it runs from a fresh checkout. Made results/skills/superseded/eval-eleventh/tables/skills.md
(results/skills/README.md, eleventh run); superseded by results/skills/final/.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from workbench.experiments.skills import cell_summary, write_skills_table
from workbench.vocabulary import MODES

SUPERSEDED = Path("results/skills/superseded")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--records",
        type=Path,
        default=SUPERSEDED / "eval-eleventh",
        help="the eleventh run's *_<label>_<split>50.json records",
    )
    ap.add_argument(
        "--tenth", type=Path, default=SUPERSEDED / "eval-tenth", help="the tenth run's records (their `single` cells)"
    )
    ap.add_argument("--out", type=Path, default=None, help="write OUT/tables/skills.* (default: --records)")
    a = ap.parse_args()
    for folder in (a.tenth, a.records):
        if not folder.is_dir():
            sys.exit(f"{folder}: no such folder of eval records (run from the repository root)")
    cells = {}
    for folder in (a.tenth, a.records):  # the eleventh's own records win
        for f in sorted(folder.glob("*_*_*50.json")):
            d = json.loads(f.read_text())
            label = f.name[len(d["task"]) + 1 :].rsplit("_", 1)[0]
            label = {"ours-gated": "ours"}.get(label, label)
            if label not in ("ours", "single", "oracle-expert"):
                continue
            cells[(d["task"], label, "unseen" if d["unseen_layouts"] else "seen")] = cell_summary(d)
    order = {m: i for i, m in enumerate(MODES)}
    cells = dict(sorted(cells.items(), key=lambda kv: (kv[0][2], order[kv[0][0]], kv[0][1])))
    md = write_skills_table(
        a.out or a.records,
        cells,
        "cpu",
        {
            "episodes_per_cell": 50,
            "policy": "tenth run (runs/skills-pfdaxis)",
            "critic": "uncertainty, cpu preset; pick gated over candidate 0",
        },
    )
    print(md.read_text())


if __name__ == "__main__":
    main()
