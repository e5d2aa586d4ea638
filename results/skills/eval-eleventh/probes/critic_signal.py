"""How much the critic can tell K candidates apart, per behaviour mode (a diagnostic: it reads the
demos' hidden labels). At next contexts of each mode's demos, the K policy candidates the critic
was trained with (its cached ``candidates/iter_1.npy``) are scored: the deterministic Q's mean,
its spread over the K candidates (std), the MC-dropout std of each candidate (mean over K), and
their ratio (spread / dropout std: under ~1 the pick is mostly dropout noise).

    .venv/bin/python results/skills/eval-eleventh/probes/critic_signal.py RUN [CRITIC_DIR] [--per-mode 300]
"""
import argparse
from pathlib import Path

import numpy as np
import torch

from workbench.data.demos import find_trajectory, load_behavior_labels, load_episodes
from workbench.data.samples import build_sample_index
from workbench.evaluation import MODES
from workbench.models.critic.model import Critic
from workbench.models.planning import gather_contexts, to_device, unique_next_contexts

ap = argparse.ArgumentParser()
ap.add_argument("run")
ap.add_argument("critic_dir", nargs="?", default=None)
ap.add_argument("--per-mode", type=int, default=300)
ap.add_argument("--pessimism", type=float, default=1.0)
a = ap.parse_args()
torch.set_num_threads(1)
run = Path(a.run)
cdir = Path(a.critic_dir) if a.critic_dir else run / "critic-uncertainty"
critic = Critic.from_checkpoint(cdir / "checkpoints", "cpu").eval()
cfg = critic.config
traj = find_trajectory(run)
episodes = load_episodes(traj)
labels = load_behavior_labels(traj)
index = build_sample_index(episodes, context=cfg.context, horizon=cfg.horizon, stride=cfg.stride, gamma=cfg.gamma)
contexts = unique_next_contexts(index)
cands = np.load(cdir / "candidates" / "iter_1.npy", mmap_mode="r")
assert len(cands) == len(contexts), (cands.shape, len(contexts))
mode_of = np.array([labels[episodes[e].episode_id] for e in contexts.episode])
obs_keys = tuple(cfg.state_keys) + tuple(cfg.depth_keys)
rng = np.random.default_rng(0)
print(f"critic {cdir} (gamma {cfg.gamma}, iterations {cfg.iterations}); return mean {float(critic.return_mean):.4f}, "
      f"std {float(critic.return_std):.4f}")
print(f"{'mode':18s} {'ctx':>5s} {'mean Q':>9s} {'Q spread':>9s} {'MC std':>9s} {'spread/MC':>9s} {'pick=argmaxQ':>12s}")
for mode in MODES:
    idx = np.flatnonzero(mode_of == mode)
    idx = np.sort(rng.choice(idx, size=min(a.per_mode, len(idx)), replace=False))
    rows = []
    for s in range(0, len(idx), 64):
        u = idx[s:s + 64]
        obs = to_device(gather_contexts(episodes, contexts.episode[u], contexts.t_end[u], cfg.context, obs_keys), "cpu")
        act = torch.as_tensor(np.asarray(cands[u], np.float32))
        with torch.no_grad():
            q, qm = critic.scores(obs, act, cfg.mc_passes)
        bound = qm.mean(0) - a.pessimism * qm.std(0)
        rows.append(np.stack([q.mean(1).numpy(), q.std(1).numpy(), qm.std(0).mean(1).numpy(),
                              (bound.argmax(1) == q.argmax(1)).float().numpy()], 1))
    r = np.concatenate(rows)
    print(f"{mode:18s} {len(r):5d} {r[:, 0].mean():9.4f} {r[:, 1].mean():9.4f} {r[:, 2].mean():9.4f} "
          f"{(r[:, 1] / np.maximum(r[:, 2], 1e-9)).mean():9.2f} {r[:, 3].mean():12.2f}")
