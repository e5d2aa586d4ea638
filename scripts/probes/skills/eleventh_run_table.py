"""The skills table (workbench.skills_table's format) of the eval records in this folder and the
tenth run's `single` cells: `ours` and `single` on training and unseen layouts and the scripted
`oracle-expert` on training layouts, 50 held-out starts a cell, 95 % Wilson intervals. `oracle-bc`
was not run on these demos (--). The
column of a record is the label in its file name: `ours-gated` (open_drawer and place, the probe of the
rule now committed, identical picks) counts as `ours`; the bound-argmax cells (`ours-lcbargmax*`) are
left out.

    .venv/bin/python results/skills/eval-eleventh/skills_table.py   # writes skills.md / .csv / .json here
"""
import json
from pathlib import Path

from workbench.skills_table import cell_summary, write_skills_table

here = Path(__file__).parent
cells = {}
for folder in (here.parent / "eval-tenth", here):  # the eleventh's own records win
    for f in sorted(folder.glob("*_*_*50.json")):
        d = json.loads(f.read_text())
        label = f.name[len(d["task"]) + 1:].rsplit("_", 1)[0]
        label = {"ours-gated": "ours"}.get(label, label)
        if label not in ("ours", "single", "oracle-expert"):
            continue
        cells[(d["task"], label, "unseen" if d["unseen_layouts"] else "seen")] = cell_summary(d)
order = {m: i for i, m in enumerate(("nav_to_pick", "pick", "open_drawer", "pick_from_drawer", "nav_to_place", "place"))}
cells = dict(sorted(cells.items(), key=lambda kv: (kv[0][2], order[kv[0][0]], kv[0][1])))
out = write_skills_table(here, cells, "cpu", {"episodes_per_cell": 50, "policy": "tenth run (runs/skills-pfdaxis)",
                                               "critic": "uncertainty, cpu preset; pick gated over candidate 0"})
print((here / "tables" / "skills.md").read_text())
