"""place eval episodes: where the released object lies against the target in the final base frame
(x ahead, y left), the yaw off the target's heading and the distance to the target; then, over the
releases (object within 5 cm of the target's height), the line fits quoted in results/skills/README.md.

    .venv/bin/python scripts/probes/skills/place_geometry.py results/skills/superseded/eval-tenth/place_single_seen50.json

Needs only a place cell's results.json (its episodes' end states; each start is reset, no episode
is re-run), so it runs on the committed records from a fresh checkout. Made
results/skills/superseded/eval-hold/place_geometry_*.txt, eval-hold/long/place_geometry.txt and
eval-tenth/place_geometry.txt.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from workbench.action_spec import wrap_angle
from workbench.runners.evaluation import load_results
from workbench.scenes.make import make_env


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("results", type=Path, help="results.json of a `place` eval cell")
    args = ap.parse_args()
    try:
        d = load_results(args.results)
    except ValueError as exc:
        sys.exit(str(exc))
    if d["task"] != "place":
        sys.exit(f"{args.results}: a {d['task']} cell; this probe reads place cells")
    eps = d["episodes"]
    env = make_env("place", layout_seed=eps[0]["layout_seed"], obs_mode="state_dict")
    rows = []
    for e in eps:
        env.reset(seed=e["episode_seed"], options={"layout_seed": e["layout_seed"]})
        tgt = np.asarray(env.unwrapped.target_world(), float)
        b = np.array(e["end_state"]["base_pose"])
        o = np.array(e["end_state"]["object"])
        c, s = np.cos(b[2]), np.sin(b[2])
        off = np.array([[c, s], [-s, c]]) @ (o[:2] - tgt[:2])
        face = wrap_angle(np.arctan2(tgt[1] - b[1], tgt[0] - b[0]) - b[2])
        dist = float(np.linalg.norm(tgt[:2] - b[:2]))
        rows.append((int(e["success"]), *off, o[2] - tgt[2], face, dist))
        print(
            e["episode_index"],
            int(e["success"]),
            "obj-tgt base frame [%.3f %.3f] dz %.3f" % (*off, o[2] - tgt[2]),
            "face err %.3f" % face,
            "tgt dist %.2f" % dist,
        )
    env.close()
    a = np.array(rows)
    rel = np.abs(a[:, 3]) < 0.05
    x, y, face, dist = a[rel, 1], a[rel, 2], a[rel, 4], a[rel, 5]
    ok = a[:, 0] == 1
    print(
        "releases %d of %d: x = %.2f %+.2f x distance (r %.2f); y = %.2f x distance x yaw off (r %.2f)"
        % (
            rel.sum(),
            len(a),
            np.polyfit(dist, x, 1)[1],
            np.polyfit(dist, x, 1)[0],
            np.corrcoef(dist, x)[0, 1],
            np.polyfit(dist * face, y, 1)[0],
            np.corrcoef(dist * face, y)[0, 1],
        )
    )
    print(
        "mean |yaw off|: all %.3f, successes %.3f, misses %.3f"
        % (np.abs(a[:, 4]).mean(), np.abs(a[ok, 4]).mean(), np.abs(a[~ok, 4]).mean() if (~ok).any() else float("nan"))
    )


if __name__ == "__main__":
    main()
