"""Context-chunk samples (s_n, a_n) over a set of episodes.

Convention (documented once, tested in tests/test_samples.py):

* Sample n lives at decision time ``t`` of episode ``e``; ``t`` runs over
  ``0, stride, 2*stride, ... < T``.
* Its context ``s_n`` is the C observations ``t-C+1 .. t``; indices below 0 repeat
  observation 0 (padding at episode start).
* Its chunk ``a_n`` is the H actions ``t .. t+H-1``; indices past ``T-1`` are padded
  the way ManiSkill's diffusion-policy baseline does: zero deltas (base velocities and
  arm joint deltas) and the last gripper command of the episode.
* Chunk reward ``r_n = sum_k gamma^k * rewards[t+k]`` over the real steps of the chunk.
  ``done_n`` is true when the episode's reward arrives inside the chunk (task solved:
  nothing to bootstrap).
* The next context ``s_{n+}`` is the context ending at ``t' = min(t+H, T)``: the
  observation the chunk leads to. ``next_sample[n]`` is the sample at ``t'`` of the same
  episode when one exists (``t' < T`` and on the stride grid), else -1. For the last
  chunk of an episode ``s_{n+}`` still exists (it ends at the final observation), which
  is what lets the critic bootstrap across demonstrations that end where others begin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from workbench.data.episodes import ACTION_DIM, GRIPPER_INDEX, Episode


@dataclass
class SampleIndex:
    episode: np.ndarray  # (N,) index into the episode list
    t: np.ndarray  # (N,) decision time inside the episode
    next_t: np.ndarray  # (N,) time at which the next context ends: min(t+H, T)
    next_sample: np.ndarray  # (N,) index of the sample at next_t in the same episode, or -1
    reward: np.ndarray  # (N,) discounted chunk reward
    done: np.ndarray  # (N,) bool: the task reward arrives inside this chunk
    context: int
    horizon: int

    def __len__(self) -> int:
        return len(self.t)


def chunk_reward_and_done(rewards: np.ndarray, t: int, horizon: int, gamma: float) -> tuple[float, bool]:
    """Reward credited to the chunk starting at ``t``: the discounted sum of the rewards of the
    steps the chunk executes, and whether it reaches the (sparse, terminal) task reward."""
    r = rewards[t : t + horizon]
    return float(np.sum(r * gamma ** np.arange(len(r)))), bool(np.any(r > 0))


def build_sample_index(
    episodes: list[Episode],
    context: int = 2,
    horizon: int = 8,
    stride: int = 1,
    gamma: float = 0.99,
    full_chunks: bool = False,
) -> SampleIndex:
    """The samples of ``episodes`` (convention above); ``full_chunks``: only decision times whose
    H actions all happened (``t <= T - H``; an episode shorter than H keeps ``t = 0``), so no
    chunk is end-padded (what the policy trains on, see ``PolicyTrainConfig.full_chunks``)."""
    if context < 1 or horizon < 1 or stride < 1:
        raise ValueError(f"context, horizon and stride must be >= 1, got {context}, {horizon}, {stride}")
    ep_l, t_l, nt_l, ns_l, r_l, d_l = [], [], [], [], [], []
    offset = 0
    for e, ep in enumerate(episodes):
        ts = np.arange(0, max(ep.length - horizon + 1, 1) if full_chunks else ep.length, stride)
        nts = np.minimum(ts + horizon, ep.length)
        on_grid = (nts < ep.length) & (nts % stride == 0)
        ns = np.where(on_grid, offset + nts // stride, -1)
        for t in ts:
            r, d = chunk_reward_and_done(ep.rewards, int(t), horizon, gamma)
            r_l.append(r)
            d_l.append(d)
        ep_l.append(np.full(len(ts), e))
        t_l.append(ts)
        nt_l.append(nts)
        ns_l.append(ns)
        offset += len(ts)
    cat = lambda xs, dt: np.concatenate(xs).astype(dt) if xs else np.zeros(0, dt)  # noqa: E731
    return SampleIndex(
        cat(ep_l, np.int64),
        cat(t_l, np.int64),
        cat(nt_l, np.int64),
        cat(ns_l, np.int64),
        np.asarray(r_l, np.float32),
        np.asarray(d_l, bool),
        context,
        horizon,
    )


def context_window(ep: Episode, t_end: int, context: int) -> dict[str, np.ndarray]:
    """Observations ``t_end-C+1 .. t_end`` of one episode, start-padded by repeating obs 0."""
    idx = np.clip(np.arange(t_end - context + 1, t_end + 1), 0, None)
    return {k: v[idx] for k, v in ep.obs.items()}


def action_chunk(ep: Episode, t: int, horizon: int) -> np.ndarray:
    """Actions ``t .. t+H-1``, end-padded with zero deltas and the last gripper command."""
    chunk = np.zeros((horizon, ACTION_DIM), np.float32)
    real = ep.actions[t : t + horizon]
    chunk[: len(real)] = real
    chunk[len(real) :, GRIPPER_INDEX] = ep.actions[-1, GRIPPER_INDEX]
    return chunk


def gather(
    episodes: list[Episode], index: SampleIndex, rows: np.ndarray, next_context: bool = False
) -> dict[str, np.ndarray]:
    """Batch of samples ``rows``: ``obs`` dict of (B, C, ...) arrays and ``actions`` (B, H, 10).
    With ``next_context`` the contexts end at ``next_t`` (the s_{n+} of each row) and no actions
    are returned."""
    obs: dict[str, list] = {}
    acts = []
    for r in rows:
        ep = episodes[index.episode[r]]
        t_end = index.next_t[r] if next_context else index.t[r]
        for k, v in context_window(ep, int(t_end), index.context).items():
            obs.setdefault(k, []).append(v)
        if not next_context:
            acts.append(action_chunk(ep, int(index.t[r]), index.horizon))
    out = {"obs": {k: np.stack(v) for k, v in obs.items()}}
    if not next_context:
        out["actions"] = np.stack(acts) if acts else np.zeros((0, index.horizon, ACTION_DIM), np.float32)
    return out
