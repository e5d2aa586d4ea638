"""What the critic probes here load: a run's critic (``<run>/critic-uncertainty`` or a given folder),
its demos with their hidden behaviour labels (diagnostics only), the sample index of the critic's
config, the distinct next contexts, and the cached policy candidates at them (``iter_1.npy``)."""
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from workbench.data.demos import find_trajectory, load_behavior_labels, load_episodes
from workbench.data.samples import build_sample_index
from workbench.models.critic.model import Critic
from workbench.models.planning import NextContexts, gather_contexts, to_device, unique_next_contexts


@dataclass
class CriticRun:
    critic: Critic
    critic_dir: Path
    episodes: list
    labels: dict
    contexts: NextContexts
    candidates: np.ndarray  # (U, K, H, 10) float16, memory-mapped

    @property
    def obs_keys(self) -> tuple:
        return tuple(self.critic.config.state_keys) + tuple(self.critic.config.depth_keys)

    def mode_of_context(self) -> np.ndarray:
        return np.array([self.labels[self.episodes[e].episode_id] for e in self.contexts.episode])

    def obs(self, rows: np.ndarray) -> dict:
        """The contexts ``rows`` as torch tensors, the critic's keys."""
        c = self.contexts
        return to_device(gather_contexts(self.episodes, c.episode[rows], c.t_end[rows], self.critic.config.context,
                                         self.obs_keys), "cpu")

    def cands(self, rows: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(np.asarray(self.candidates[rows], np.float32))

    def final_contexts(self) -> dict[int, int]:
        """episode index -> the row of its final next context (after its last chunk)."""
        c = self.contexts
        return {int(e): u for u, (e, t) in enumerate(zip(c.episode, c.t_end)) if t >= len(self.episodes[e].actions)}


def load_critic_run(run: str | Path, critic_dir: str | Path | None = None, threads: int = 1) -> CriticRun:
    torch.set_num_threads(threads)
    torch.manual_seed(0)  # the MC-dropout masks: same numbers every run
    run = Path(run)
    cdir = Path(critic_dir) if critic_dir else run / "critic-uncertainty"
    critic = Critic.from_checkpoint(cdir / "checkpoints", "cpu").eval()
    cfg = critic.config
    traj = find_trajectory(run)
    episodes = load_episodes(traj)
    index = build_sample_index(episodes, context=cfg.context, horizon=cfg.horizon, stride=cfg.stride, gamma=cfg.gamma)
    contexts = unique_next_contexts(index)
    cands = np.load(cdir / "candidates" / "iter_1.npy", mmap_mode="r")
    if len(cands) != len(contexts):
        raise SystemExit(f"{cdir}/candidates/iter_1.npy: {len(cands)} rows, the demos have {len(contexts)} next contexts")
    return CriticRun(critic, cdir, episodes, load_behavior_labels(traj), contexts, cands)
