"""Fresh policy candidates (K = 16) at the end of each mode's demos (40 a mode), with the context as
recorded ([T-1, T]) and as a demonstration starting there would see it ([T, T], start-padded), scored
by the critic: the weighted V, max Q and the candidates' mean |arm| command (a diagnostic: it reads
the hidden labels).

    .venv/bin/python scripts/probes/critic/end_context.py --run-dir RUN

Needs what critic_run.py says (demos and an uncertainty critic with its candidates cached) and the
policy the critic's folder sits beside (``<critic dir>/../policy``). Made
results/skills/superseded/eval-eleventh/probes/end_context_gamma999_iter5.txt (results/skills/README.md,
eleventh run: ``--run-dir runs/skills-critic999``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from workbench.models.planning import aggregate_value
from workbench.models.policy import FlowMatchingPolicy

sys.path.insert(0, str(Path(__file__).parent))  # the sibling critic_run.py
from critic_run import load_critic_run  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, required=True)
    ap.add_argument("--critic-dir", type=Path, default=None, help="critic folder (default: RUN/critic-uncertainty)")
    args = ap.parse_args()
    r = load_critic_run(args.run_dir, args.critic_dir, threads=2)
    critic, cfg, eps, lab = r.critic, r.critic.config, r.episodes, r.labels
    policy_dir = r.critic_dir.parent / "policy"
    if not (policy_dir / "LATEST").is_file():
        sys.exit(f"{policy_dir}: no policy checkpoint beside the critic")
    policy = FlowMatchingPolicy.from_checkpoint(policy_dir, "cpu").eval()
    keys = sorted(set(cfg.state_keys) | set(policy.config.state_keys))
    gen = torch.Generator().manual_seed(0)
    for mode in ["nav_to_pick", "pick", "open_drawer", "pick_from_drawer", "nav_to_place"]:
        es = [e for e in eps if lab[e.episode_id] == mode][:40]
        res = {}
        for name, offs in (("moving [T-1, T]", (-1, 0)), ("static [T, T]", (0, 0))):
            obs = {
                k: torch.as_tensor(np.stack([e.obs[k][[len(e.actions) + o for o in offs]] for e in es])) for k in keys
            }
            with torch.no_grad():
                c = policy.sample(obs, 16, generator=gen)
                q, qm = critic.scores({k: obs[k] for k in cfg.state_keys}, c, cfg.mc_passes)
            v = aggregate_value(q, qm, "uncertainty", variance_eps=cfg.variance_eps)
            res[name] = (float(v.mean()), float(q.max(1).values.mean()), float(c[..., 2:9].abs().mean()))
        print(f"{mode:17s} " + "  ".join(f"{n}: V {v:.3f} maxQ {m:.3f} |arm| {a:.3f}" for n, (v, m, a) in res.items()))


if __name__ == "__main__":
    main()
