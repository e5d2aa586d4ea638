"""Collection throughput: demos/s and rendered steps/s with 1 and 2 workers (nav modes, smoke size).

python benchmarks/collect_speed.py --per-mode 2
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from workbench.data.collect import CollectConfig, collect
from workbench.data.demos import load_episodes
from workbench.system import environment


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--per-mode", type=int, default=2)
    p.add_argument("--modes", nargs="*", default=["nav_to_pick", "nav_to_place"])
    p.add_argument("--workers", nargs="*", type=int, default=[1, 2])
    a = p.parse_args()
    for w in a.workers:
        run = Path(tempfile.mkdtemp(prefix="collect_speed_"))
        t0 = time.time()
        path = collect(
            CollectConfig(
                run_dir=run, modes=tuple(a.modes), per_mode=a.per_mode, num_layouts=4, shard_size=1, workers=w
            ),
            progress=False,
        )
        secs = time.time() - t0
        eps = load_episodes(path)
        steps = sum(e.length for e in eps)
        print(
            f"workers={w}: {len(eps)} demos, {steps} rendered steps in {secs:.1f} s -> "
            f"{len(eps) / secs:.3f} demos/s, {steps / secs:.1f} rendered steps/s (incl. env creation)"
        )
        shutil.rmtree(run)


if __name__ == "__main__":
    environment.prepare()  # the verbs' thread defaults and numeric mode, before torch computes
    main()
