"""At the final context of 100 nav_to_place demos and the first next context of 100 place demos, the
critic's Q with each side's own cached policy candidates and with the other side's: tells whether the
value lost at the nav_to_place -> place hop is in the states or in the candidates (a diagnostic: it
reads the demos' hidden labels). Also the candidates' mean |base| and |arm| commands, and the
observation keys whose means differ by more than 0.5 std between the two sets.

    .venv/bin/python results/skills/eval-eleventh/probes/hop_cross.py RUN
"""
import sys
from pathlib import Path
import numpy as np, torch
from workbench.data.demos import find_trajectory, load_behavior_labels, load_episodes
from workbench.data.samples import build_sample_index
from workbench.models.critic.model import Critic
from workbench.models.planning import gather_contexts, to_device, unique_next_contexts
torch.set_num_threads(2)
run = Path(sys.argv[1]); cdir = run / "critic-uncertainty"
critic = Critic.from_checkpoint(cdir / "checkpoints", "cpu").eval(); cfg = critic.config
traj = find_trajectory(run); eps = load_episodes(traj); lab = load_behavior_labels(traj)
index = build_sample_index(eps, context=cfg.context, horizon=cfg.horizon, stride=cfg.stride, gamma=cfg.gamma)
ctx = unique_next_contexts(index); cands = np.load(cdir / "candidates" / "iter_1.npy", mmap_mode="r")
keys = tuple(cfg.state_keys)
navend, plfirst = {}, {}
for u, (e, t) in enumerate(zip(ctx.episode, ctx.t_end)):
    m = lab[eps[e].episode_id]
    if m == "nav_to_place" and t >= len(eps[e].actions): navend[e] = u
    if m == "place" and (e not in plfirst or t < ctx.t_end[plfirst[e]]): plfirst[e] = u
a = np.array(list(navend.values()))[:100]; b = np.array(list(plfirst.values()))[:100]
n = min(len(a), len(b)); a, b = a[:n], b[:n]
oa = to_device(gather_contexts(eps, ctx.episode[a], ctx.t_end[a], cfg.context, keys), "cpu")
ob = to_device(gather_contexts(eps, ctx.episode[b], ctx.t_end[b], cfg.context, keys), "cpu")
ca = torch.as_tensor(np.asarray(cands[a], np.float32)); cb = torch.as_tensor(np.asarray(cands[b], np.float32))
with torch.no_grad():
    print("Q(nav-end obs, nav-end cands) %.3f" % critic(oa, ca).mean())
    print("Q(nav-end obs, place cands)   %.3f" % critic(oa, cb).mean())
    print("Q(place obs, nav-end cands)   %.3f" % critic(ob, ca).mean())
    print("Q(place obs, place cands)     %.3f" % critic(ob, cb).mean())
print("t_end place first ctx", np.unique(ctx.t_end[b])[:5])
# the candidates themselves: base v, omega and arm motion per chunk
for name, c in (("nav-end", ca), ("place", cb)):
    print(name, "cands |v| %.3f |omega| %.3f |arm| %.3f grip %.2f" % (c[..., 0].abs().mean(), c[..., 1].abs().mean(), c[..., 2:9].abs().mean(), c[..., 9].mean()))
for k in keys:
    x = oa[k].reshape(n, -1).numpy(); y = ob[k].reshape(n, -1).numpy()
    sd = np.concatenate([x, y]).std(0) + 1e-6
    d = np.abs(x.mean(0) - y.mean(0)) / sd
    if d.max() > 0.5: print("obs differ:", k, d.round(2)[:8])
