"""Fresh policy candidates (K = 16) at the end of each mode's demos (40 a mode), with the context as
recorded ([T-1, T]) and as a demonstration starting there would see it ([T, T], start-padded), scored
by the critic: the weighted V, max Q and the candidates' mean |arm| command (a diagnostic: it reads
the hidden labels).

    .venv/bin/python results/skills/eval-eleventh/probes/end_context.py RUN
"""
import sys

import numpy as np
import torch

from critic_run import load_critic_run
from workbench.models.planning import aggregate_value
from workbench.models.policy import FlowMatchingPolicy

r = load_critic_run(sys.argv[1], threads=2)
critic, cfg, eps, lab = r.critic, r.critic.config, r.episodes, r.labels
policy = FlowMatchingPolicy.from_checkpoint(r.critic_dir.parent / "policy", "cpu").eval()
keys = sorted(set(cfg.state_keys) | set(policy.config.state_keys))
gen = torch.Generator().manual_seed(0)
for mode in ["nav_to_pick", "pick", "open_drawer", "pick_from_drawer", "nav_to_place"]:
    es = [e for e in eps if lab[e.episode_id] == mode][:40]
    res = {}
    for name, offs in (("moving [T-1, T]", (-1, 0)), ("static [T, T]", (0, 0))):
        obs = {k: torch.as_tensor(np.stack([e.obs[k][[len(e.actions) + o for o in offs]] for e in es])) for k in keys}
        with torch.no_grad():
            c = policy.sample(obs, 16, generator=gen)
            q, qm = critic.scores({k: obs[k] for k in cfg.state_keys}, c, cfg.mc_passes)
        v = aggregate_value(q, qm, "uncertainty", variance_eps=cfg.variance_eps)
        res[name] = (float(v.mean()), float(q.max(1).values.mean()), float(c[..., 2:9].abs().mean()))
    print(f"{mode:17s} " + "  ".join(f"{n}: V {v:.3f} maxQ {m:.3f} |arm| {a:.3f}" for n, (v, m, a) in res.items()))
