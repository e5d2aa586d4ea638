"""What the critic probes beside this file load, and a summary of it: a run's uncertainty critic
(``<run>/critic-uncertainty`` or a given folder), its demos with their hidden behaviour labels
(diagnostics only), the sample index of the critic's config, the distinct next contexts, and the
cached policy candidates at them (``candidates/iter_1.npy``).

    .venv/bin/python scripts/probes/critic/critic_run.py --run-dir RUN [--critic-dir DIR]

Needs a run folder with its demos (``workbench collect``) and an uncertainty critic whose K
candidates are still cached (``workbench train-critic --aggregation uncertainty`` writes them; the
archive of ``workbench archive`` does not hold them, so after ``workbench restore`` the critic is
trained again). Prints the critic's discount and iterations, and the next contexts of each mode.
Used by critic_signal.py, hop_values.py, hop_cross.py and end_context.py (results/skills/README.md,
eleventh run).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from workbench.data.demos import find_trajectory, load_behavior_labels, load_episodes
from workbench.data.samples import build_sample_index
from workbench.models.critic.model import Critic
from workbench.models.planning import NextContexts, gather_contexts, to_device, unique_next_contexts
from workbench.vocabulary import MODES, RunPaths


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
        return to_device(
            gather_contexts(self.episodes, c.episode[rows], c.t_end[rows], self.critic.config.context, self.obs_keys),
            "cpu",
        )

    def cands(self, rows: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(np.asarray(self.candidates[rows], np.float32))

    def final_contexts(self) -> dict[int, int]:
        """episode index -> the row of its final next context (after its last chunk)."""
        c = self.contexts
        return {int(e): u for u, (e, t) in enumerate(zip(c.episode, c.t_end)) if t >= len(self.episodes[e].actions)}


def load_critic_run(run: str | Path, critic_dir: str | Path | None = None, threads: int = 1) -> CriticRun:
    """The critic run of ``run``; exits with a one-line message when a part is missing."""
    torch.set_num_threads(threads)
    torch.manual_seed(0)  # the MC-dropout masks: same numbers every run
    run = Path(run)
    cdir = Path(critic_dir) if critic_dir else RunPaths(run).critic("uncertainty")
    cache = cdir / "candidates" / "iter_1.npy"
    if not (cdir / "checkpoints").is_dir():
        sys.exit(
            f"{cdir}: no critic checkpoints (train one: `workbench train-critic --run-dir {run} --scale cpu "
            f"--aggregation uncertainty`)"
        )
    if not cache.is_file():
        sys.exit(
            f"{cache}: no cached candidates (the probes read the K candidates the critic was trained with; "
            f"train the critic in this folder)"
        )
    try:
        traj = find_trajectory(run)
    except FileNotFoundError as exc:
        sys.exit(str(exc))
    critic = Critic.from_checkpoint(cdir / "checkpoints", "cpu").eval()
    cfg = critic.config
    episodes = load_episodes(traj)
    index = build_sample_index(episodes, context=cfg.context, horizon=cfg.horizon, stride=cfg.stride, gamma=cfg.gamma)
    contexts = unique_next_contexts(index)
    cands = np.load(cache, mmap_mode="r")
    if len(cands) != len(contexts):
        sys.exit(f"{cache}: {len(cands)} rows, the demos have {len(contexts)} next contexts")
    return CriticRun(critic, cdir, episodes, load_behavior_labels(traj), contexts, cands)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, required=True, help="run folder with demos and an uncertainty critic")
    ap.add_argument("--critic-dir", type=Path, default=None, help="critic folder (default: RUN/critic-uncertainty)")
    a = ap.parse_args()
    r = load_critic_run(a.run_dir, a.critic_dir)
    cfg = r.critic.config
    print(
        f"critic {r.critic_dir} (gamma {cfg.gamma}, iterations {cfg.iterations}, context {cfg.context}, "
        f"horizon {cfg.horizon}, stride {cfg.stride}); {len(r.episodes)} demos, {len(r.contexts.episode)} next "
        f"contexts, candidates {tuple(r.candidates.shape)}"
    )
    mode_of = r.mode_of_context()
    for mode in MODES:
        print(f"  {mode:17s} {int((mode_of == mode).sum()):7d} next contexts")


if __name__ == "__main__":
    main()
