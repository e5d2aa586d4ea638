"""Where the value is lost between two modes: at the final context of each mode's demos (where the
next mode's demos start), the critic's Q of the K cached policy candidates, their MC-dropout
std, and the next-context value V the planning computes (the 1/variance-weighted mean), beside
the plain mean and the max over K (a diagnostic: it reads the demos' hidden labels).

    .venv/bin/python scripts/probes/critic/hop_values.py --run-dir RUN [--critic-dir DIR]

Needs what critic_run.py says (demos and an uncertainty critic with its candidates cached). Made
results/skills/superseded/eval-eleventh/probes/hop_values_*.txt (results/skills/README.md, eleventh
run).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from workbench.models.planning import candidate_weights
from workbench.vocabulary import MODES

sys.path.insert(0, str(Path(__file__).parent))  # the sibling critic_run.py
from critic_run import load_critic_run  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, required=True)
    ap.add_argument("--critic-dir", type=Path, default=None, help="critic folder (default: RUN/critic-uncertainty)")
    a = ap.parse_args()
    r = load_critic_run(a.run_dir, a.critic_dir)
    critic, cfg, cdir, episodes, labels = r.critic, r.critic.config, r.critic_dir, r.episodes, r.labels
    last = r.final_contexts()
    print(f"critic {cdir}: at each mode's final context, over its demos (mean)")
    print(
        f"{'mode':17s} {'V weighted':>10s} {'mean Q':>8s} {'max Q':>8s} {'MC std':>8s} {'corr(Q, std)':>12s} "
        f"{'top-weight Q':>12s}"
    )
    for mode in MODES:
        us = np.array([u for e, u in last.items() if labels[episodes[e].episode_id] == mode])
        with torch.no_grad():
            q, qm = critic.scores(r.obs(us), r.cands(us), cfg.mc_passes)
        w = candidate_weights(q, qm, "uncertainty", variance_eps=cfg.variance_eps)  # what planning_iteration weighs by
        v = (w * q).sum(1)
        corr = np.mean([np.corrcoef(q[i], qm.std(0)[i])[0, 1] for i in range(len(us))])
        top = q[torch.arange(len(us)), w.argmax(1)]
        print(
            f"{mode:17s} {v.mean():10.3f} {q.mean():8.3f} {q.max(1).values.mean():8.3f} {qm.std(0).mean():8.4f} "
            f"{corr:12.2f} {top.mean():12.3f}"
        )


if __name__ == "__main__":
    main()
