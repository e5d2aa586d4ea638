"""Summarise the rows first_close.py --targets prints: at the first executed close of each traced
open-drawer episode, the hand's lateral offset (base frame) from the handle and from the object
behind the drawer front, the object's bearing and the base's yaw off the drawer axis.

    .venv/bin/python scripts/probes/skills/close_summary.py [ROWS] [--misses 2,3,9,11,24,13,16]

Needs only the rows file (default: the committed one of the ninth run's policy), so it runs from a
fresh checkout. Made results/skills/superseded/eval-tenth/probes/close_summary_ninth_run.txt
(results/skills/README.md, tenth run).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import numpy as np

ROWS = Path("results/skills/superseded/eval-tenth/probes/close_targets_ninth_run.txt")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("rows", type=Path, nargs="?", default=ROWS, help="output of first_close.py --targets")
    ap.add_argument("--misses", default="2,3,9,11,24,13,16", help="the starts that failed (comma-separated)")
    a = ap.parse_args()
    if not a.rows.is_file():
        sys.exit(f"{a.rows}: no such rows file (run from the repository root, or give first_close.py's output)")
    misses = {int(j) for j in a.misses.split(",") if j}
    for line in a.rows.read_text().splitlines():
        if "CLOSE" not in line or line.startswith("#"):
            continue
        j = int(line.split()[0])
        nums = [float(x) for x in re.findall(r"-?\d+\.\d+", line)]
        h, o, t, yaw = np.array(nums[0:3]), np.array(nums[3:6]), np.array(nums[6:9]), nums[9]
        print(
            j,
            "miss" if j in misses else "ok  ",
            "tcp-handle y %+.3f  tcp-object y %+.3f  object bearing %+.3f  yaw off axis %+.3f"
            % (t[1] - h[1], t[1] - o[1], np.arctan2(o[1], o[0]), yaw),
        )


if __name__ == "__main__":
    main()
