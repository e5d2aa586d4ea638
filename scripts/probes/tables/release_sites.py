"""Where did a cell's "released away from the target" episodes leave the object?

For every failed episode of an eval cell, the env is reset to the episode's (layout, seed) to read
the object's start and the place target, and the recorded end state is compared with them: near
the start (< 0.35 m) the pick (or pick_from_drawer) let it go again; near the target (< 0.6 m,
horizontal) the place missed; on the floor elsewhere (z < 0.1 m) it fell while driving; anything
else on a surface elsewhere. No episode is re-run: only resets.

    .venv/bin/python scripts/probes/tables/release_sites.py results/cpu/tables-cpu3-so-far/eval/<cell>

Needs an eval cell folder: a live one (``<run>/eval/<cell>/episodes/*.json``) or an archived one
(``<cell>/results.json`` with its episode records), so the committed cells of
results/cpu/tables-cpu3-so-far/eval/ run from a fresh checkout. Made
results/cpu/probes-tables/release_sites_unseen.txt (one run per unseen cell).
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path

import numpy as np

from workbench.runners.evaluation import load_results
from workbench.scenes.make import make_env


def records(cell: Path) -> list[dict]:
    """The cell's episode records: its per-episode files, else the ones its results.json holds."""
    files = sorted((cell / "episodes").glob("*.json"))
    if files:
        return [json.loads(p.read_text()) for p in files]
    if (cell / "results.json").is_file():
        try:
            return load_results(cell / "results.json")["episodes"]
        except ValueError as exc:
            sys.exit(str(exc))
    sys.exit(f"{cell}: no episodes/*.json and no results.json (give an eval cell folder)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("cell", type=Path, help="an eval cell folder")
    cell = ap.parse_args().cell
    env, kinds = None, collections.Counter()
    for r in records(cell):
        if r["success"]:
            continue
        if env is None:
            env = make_env(r["task"], layout_seed=r["layout_seed"], obs_mode="state_dict")
        env.reset(seed=int(r["episode_seed"]), options={"layout_seed": int(r["layout_seed"])})
        u = env.unwrapped
        start, target = u.object_world(), u.target_world()
        end = np.asarray(r["end_state"]["object"])
        d_start, d_target = np.linalg.norm(end[:2] - start[:2]), np.linalg.norm(end[:2] - target[:2])
        if "released" not in r["failure_reason"]:
            kind = r["failure_reason"].split(": ", 1)[-1]
        elif d_start < 0.35:
            kind = "released at the pick site"
        elif d_target < 0.6:
            kind = "released near the target (place missed)"
        elif end[2] < 0.1:
            kind = "dropped on the floor between sites"
        else:
            kind = "released on a surface elsewhere"
        kinds[kind] += 1
        print(
            f"ep {r['episode_index']:3d} {kind:42s} end {np.round(end, 2)} start {np.round(start, 2)} "
            f"target {np.round(target, 2)} d_start {d_start:.2f} d_target {d_target:.2f}"
        )
    if env is not None:
        env.close()
    print(dict(kinds))


if __name__ == "__main__":
    main()
