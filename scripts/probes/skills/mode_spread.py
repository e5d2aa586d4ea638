"""How much one standardisation over six modes squeezes what one mode varies in: per state
dimension, std over all demos / std over one mode's demos, after the log map at three scales.

    .venv/bin/python scripts/probes/skills/mode_spread.py --run-dir runs/skills-hold

Needs a run folder with the six modes' demos and their behaviour labels (``workbench collect``;
after ``workbench restore`` the demos are collected again with ``workbench collect --resume``).
Made results/skills/superseded/eval-tenth/probes/mode_spread_ninth_run.txt (results/skills/README.md,
tenth run).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from workbench.data.demos import find_trajectory, load_behavior_labels, load_episodes
from workbench.models.normalization import fit_normalization
from workbench.obs_spec import INPUT_SETS, STATE_DIMS

WATCH = [
    "pick_goal[2]",
    "handle_pos[0]",
    "handle_pos[1]",
    "handle_rel_tcp[0]",
    "handle_rel_tcp[1]",
    "handle_rel_tcp[2]",
    "place_goal[2]",
    "place_goal[0]",
    "place_goal[1]",
    "target_rel_tcp[0]",
    "target_rel_tcp[1]",
    "object_rel_tcp[0]",
    "object_rel_tcp[1]",
    "target_pos[0]",
    "target_pos[1]",
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, required=True, help="run folder with the six modes' demos")
    a = ap.parse_args()
    try:
        p = find_trajectory(a.run_dir)
    except FileNotFoundError as exc:
        sys.exit(str(exc))
    eps = load_episodes(p, None)
    labels = load_behavior_labels(p)
    keys = INPUT_SETS["state+scan"][0]
    names = [f"{k}[{i}]" for k in keys for i in range(STATE_DIMS[k])]
    idx = [names.index(w) for w in WATCH]
    for s in [0.1, 0.03, 0.01]:
        kw = dict(depth_keys=(), state_keys=keys, position_log_m=s, log_angles=True)
        al = fit_normalization(eps, **kw)
        print("scale", s)
        for mode in ["open_drawer", "place", "pick"]:
            o = fit_normalization([e for e in eps if labels[e.episode_id] == mode], **kw)
            r = al.state_scale / o.state_scale
            print("  ", mode, " ".join(f"{w}:{r[j]:.1f}" for w, j in zip(WATCH, idx)))


if __name__ == "__main__":
    main()
