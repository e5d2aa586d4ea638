"""How much the critic can tell K candidates apart, per behaviour mode (a diagnostic: it reads the
demos' hidden labels). At next contexts of each mode's demos, the K policy candidates the critic
was trained with (its cached ``candidates/iter_1.npy``) are scored: the deterministic Q's mean,
its spread over the K candidates (std), the MC-dropout std of each candidate (mean over K), and
their ratio (spread / dropout std: under ~1 the pick is mostly dropout noise).

    .venv/bin/python scripts/probes/critic/critic_signal.py --run-dir RUN [--critic-dir DIR] [--per-mode 300]

Needs what critic_run.py says (demos and an uncertainty critic with its candidates cached). Made
results/skills/superseded/eval-eleventh/probes/critic_signal_*.txt (results/skills/README.md,
eleventh run: ``--run-dir runs/skills-pfdaxis``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from workbench.vocabulary import MODES

sys.path.insert(0, str(Path(__file__).parent))  # the sibling critic_run.py
from critic_run import load_critic_run  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, required=True)
    ap.add_argument("--critic-dir", type=Path, default=None, help="critic folder (default: RUN/critic-uncertainty)")
    ap.add_argument("--per-mode", type=int, default=300)
    ap.add_argument("--pessimism", type=float, default=1.0)
    a = ap.parse_args()
    r = load_critic_run(a.run_dir, a.critic_dir)
    critic, cfg, cdir = r.critic, r.critic.config, r.critic_dir
    mode_of = r.mode_of_context()
    rng = np.random.default_rng(0)
    print(
        f"critic {cdir} (gamma {cfg.gamma}, iterations {cfg.iterations}); return mean {float(critic.return_mean):.4f}, "
        f"std {float(critic.return_std):.4f}"
    )
    print(
        f"{'mode':18s} {'ctx':>5s} {'mean Q':>9s} {'Q spread':>9s} {'MC std':>9s} {'spread/MC':>9s} {'pick=argmaxQ':>12s}"
    )
    for mode in MODES:
        idx = np.flatnonzero(mode_of == mode)
        idx = np.sort(rng.choice(idx, size=min(a.per_mode, len(idx)), replace=False))
        rows = []
        for s in range(0, len(idx), 64):
            u = idx[s : s + 64]
            with torch.no_grad():
                q, qm = critic.scores(r.obs(u), r.cands(u), cfg.mc_passes)
            bound = qm.mean(0) - a.pessimism * qm.std(0)
            rows.append(
                np.stack(
                    [
                        q.mean(1).numpy(),
                        q.std(1).numpy(),
                        qm.std(0).mean(1).numpy(),
                        (bound.argmax(1) == q.argmax(1)).float().numpy(),
                    ],
                    1,
                )
            )
        x = np.concatenate(rows)
        print(
            f"{mode:18s} {len(x):5d} {x[:, 0].mean():9.4f} {x[:, 1].mean():9.4f} {x[:, 2].mean():9.4f} "
            f"{(x[:, 1] / np.maximum(x[:, 2], 1e-9)).mean():9.2f} {x[:, 3].mean():12.2f}"
        )


if __name__ == "__main__":
    main()
