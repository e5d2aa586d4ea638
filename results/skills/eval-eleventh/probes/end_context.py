"""Fresh policy candidates (K = 16) at the end of each mode's demos (40 a mode), with the context as
recorded ([T-1, T]) and as a demonstration starting there would see it ([T, T], start-padded), scored
by the critic: the weighted V, max Q and the candidates' mean |arm| command (a diagnostic: it reads
the hidden labels).

    .venv/bin/python results/skills/eval-eleventh/probes/end_context.py RUN
"""
import sys
from pathlib import Path
import numpy as np, torch
from workbench.data.demos import find_trajectory, load_behavior_labels, load_episodes
from workbench.models.critic.model import Critic
from workbench.models.policy import FlowMatchingPolicy
torch.set_num_threads(2)
run = Path(sys.argv[1]); critic = Critic.from_checkpoint(run / "critic-uncertainty" / "checkpoints", "cpu").eval(); cfg = critic.config
policy = FlowMatchingPolicy.from_checkpoint(run / "policy", "cpu").eval()
traj = find_trajectory(run); eps = load_episodes(traj); lab = load_behavior_labels(traj)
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
        var = qm.var(0) + 1e-8; w = (1 / var) / (1 / var).sum(1, keepdim=True)
        res[name] = (float((w * q).sum(1).mean()), float(q.max(1).values.mean()), float(c[..., 2:9].abs().mean()))
    print(f"{mode:17s} " + "  ".join(f"{n}: V {v:.3f} maxQ {m:.3f} |arm| {a:.3f}" for n, (v, m, a) in res.items()))
