"""One eval cell in a line: successes / episodes and the failure reasons grouped (numbers kept to 2 digits).

    .venv/bin/python results/skills/eval-eleventh/probes/cell.py <eval dir or results.json> ...
"""
import collections
import json
import re
import sys
from pathlib import Path

for arg in sys.argv[1:]:
    p = Path(arg)
    d = json.loads((p / "results.json" if p.is_dir() else p).read_text())
    eps = d["episodes"]
    k = sum(bool(e["success"]) for e in eps)
    why = collections.Counter(re.sub(r"\(max joint error.*|, tolerance.*", "", e["failure_reason"] or "?")
                              .replace("step limit 1200: ", "") for e in eps if not e["success"])
    print(f"{d['task']:17s} {d['label']:12s} {'unseen' if d['unseen_layouts'] else 'seen':6s} {k}/{len(eps)}  "
          f"wall {d['wall_s']:.0f} s  " + "; ".join(f"{r} x{n}" for r, n in why.most_common()))
