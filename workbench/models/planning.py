"""In-sample planning: the return targets of the critic, and candidate scoring.

Return targets (the paper's critic equation, adapted to context-chunk samples):

    R_n^(i) = r_n + g_n * max(R_{n+}^(i), V_{n+}^(i-1))

* ``r_n`` is the chunk reward and ``done_n`` whether the task reward arrives inside the chunk
  (:func:`workbench.data.samples.chunk_reward_and_done`); a done sample has nothing to
  bootstrap: ``R_n = r_n``.
* ``n+`` is ``next_sample[n]`` of :mod:`workbench.data.samples`: the sample whose context ends
  where chunk n ends (``next_t = min(t + H, T)``), same episode. ``stride`` must divide ``H``
  so that it exists everywhere except after the last chunk of an episode.
* ``g_n = gamma ** (next_t - t)`` with ``gamma`` the discount of one control step
  (``CriticConfig.step_gamma``: the config's gamma once per chunk by default, as the paper's
  recursion, so a full chunk is discounted by the config's gamma and the shorter last chunk by
  less); together with the chunk reward this makes ``R_n`` the discounted return of the
  stitched trajectory.
* ``V_{n+}`` is the value of the next context ``s_{n+}`` (which also exists after the last
  chunk: the episode's final observations, where another demonstration may begin), from K
  policy candidates scored by the critic of the previous iteration:

  - ``uncertainty`` (the paper): ``w_i = (1/sigma_i^2) / sum_j (1/sigma_j^2)`` with
    ``sigma_i^2`` the variance of Q(s_{n+}, a_i) over M Monte-Carlo-dropout passes;
  - ``softmax`` (SfBC): ``w = softmax(Q / (temperature * return_std))``;
  - ``none``: no V at all, ``R_n = r_n + g_n R_{n+}`` (0 past the episode's end): the plain
    discounted return.

  ``V = sum_i w_i Q(s_{n+}, a_i)`` with the deterministic (dropout off) Q.
* Where the last chunk of an episode does not solve the task, there is no ``R_{n+}`` and the
  bootstrap is ``V_{n+}`` alone: that is the stitching step from one demonstration to the next.

Within one iteration the recursion runs backwards along each episode (``R_{n+}^(i)`` is of the
same iteration); :func:`plan_returns` does this level by level, each level one vectorised step
over all samples whose chain to the episode end has the same length, so the Python loop is over
chunk depths (about T/H), never over samples.

Candidates: sampled from the policy once per planning iteration at every distinct next context
and cached on disk for that iteration (see ``train_critic.py``); everything here takes them as
an array ``(U, K, H, 10)``.

Decision time (:func:`select_candidate`): the method executes the candidate with the highest
deterministic Q, "the chunk with the highest predicted value is selected". The scoring used by
planning and by selection is the same call, :meth:`Critic.scores`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, Protocol, Sequence

import numpy as np
import torch

from workbench.data.episodes import ACTION_DIM, GRIPPER_INDEX, Episode
from workbench.data.samples import SampleIndex
from workbench.vocabulary import SELECTORS

if TYPE_CHECKING:  # the critic imports nothing from here; avoid a cycle at import time
    from workbench.models.critic.model import Critic

Selector = Literal[SELECTORS]


class CandidateSampler(Protocol):
    """Anything that proposes K action chunks per observation context (the flow-matching policy
    does): obs ``{key: (B, C, ...)}`` raw -> ``(B, K, H, 10)`` raw actions."""

    def sample(
        self, obs: dict[str, torch.Tensor], num_samples: int, generator: torch.Generator | None = None
    ) -> torch.Tensor: ...


# --------------------------------------------------------------------------------------------
# Return recursion
# --------------------------------------------------------------------------------------------
def bootstrap_discounts(index: SampleIndex, gamma: float) -> np.ndarray:
    """``g_n = gamma ** (next_t - t)``: the discount from sample n's decision time to its next context."""
    return np.power(np.float64(gamma), (index.next_t - index.t).astype(np.float64)).astype(np.float32)


def planning_levels(index: SampleIndex) -> list[np.ndarray]:
    """Samples grouped by the number of n+ links to the end of their chain (done samples and
    samples without n+ end a chain). Level k only needs returns of level k-1."""
    nxt = np.where(index.done, -1, index.next_sample)
    depth = np.zeros(len(nxt), np.int64)
    cur = nxt.copy()
    active = cur >= 0
    while active.any():
        depth[active] += 1
        cur[active] = nxt[cur[active]]
        active = cur >= 0
    order = np.argsort(depth, kind="stable")
    counts = np.bincount(depth) if len(depth) else np.zeros(0, np.int64)
    return [lvl for lvl in np.split(order, np.cumsum(counts)[:-1])] if len(depth) else []


def plan_returns(
    index: SampleIndex, gamma: float, next_value: np.ndarray | None = None, levels: Sequence[np.ndarray] | None = None
) -> np.ndarray:
    """Return targets ``R`` (N,) float32 by the recursion in the module docstring.
    ``next_value`` (N,): V_{n+} per sample; ``None`` gives the plain discounted returns."""
    n = len(index)
    if next_value is not None and np.shape(next_value) != (n,):
        raise ValueError(f"next_value must have shape ({n},), got {np.shape(next_value)}")
    levels = planning_levels(index) if levels is None else levels
    g = bootstrap_discounts(index, gamma).astype(np.float64)
    r = index.reward.astype(np.float64)
    v = None if next_value is None else np.asarray(next_value, np.float64)
    R = np.zeros(n, np.float64)
    for lvl in levels:
        nxt = index.next_sample[lvl]
        has_next = nxt >= 0
        r_next = np.where(has_next, R[np.maximum(nxt, 0)], 0.0)
        if v is None:
            boot = r_next
        else:
            boot = np.where(has_next, np.maximum(r_next, v[lvl]), v[lvl])
        R[lvl] = r[lvl] + np.where(index.done[lvl], 0.0, g[lvl] * boot)
    return R.astype(np.float32)


# --------------------------------------------------------------------------------------------
# Aggregation of candidate values
# --------------------------------------------------------------------------------------------
def candidate_weights(
    q: torch.Tensor,
    q_mc: torch.Tensor | None,
    aggregation: str,
    temperature: float = 1.0,
    return_std: float = 1.0,
    variance_eps: float = 1e-8,
) -> torch.Tensor:
    """Weights (B, K), summing to 1 over K, of the candidates' deterministic Q ``q`` (B, K).

    ``uncertainty``: ``w_i ∝ 1 / (var_m q_mc[m, :, i] + eps)`` (``q_mc`` (M, B, K), unbiased
    variance); ``softmax``: ``w = softmax(q / (temperature * return_std))``."""
    if aggregation == "uncertainty":
        if q_mc is None or q_mc.shape[0] < 2:
            raise ValueError("uncertainty weights need q_mc with at least 2 MC-dropout passes")
        var = q_mc.var(dim=0, unbiased=True)
        # softmax of -log(var) is exactly (1/var)/sum(1/var), without overflow for tiny variances
        return torch.softmax(-torch.log(var + variance_eps), dim=-1)
    if aggregation == "softmax":
        return torch.softmax(q / (temperature * return_std), dim=-1)
    raise ValueError(f"no candidate weights for aggregation {aggregation!r} (expected 'uncertainty' or 'softmax')")


def aggregate_value(
    q: torch.Tensor,
    q_mc: torch.Tensor | None,
    aggregation: str,
    temperature: float = 1.0,
    return_std: float = 1.0,
    variance_eps: float = 1e-8,
) -> torch.Tensor:
    """``V = sum_i w_i q_i``: (B,) from (B, K) (weights: :func:`candidate_weights`)."""
    w = candidate_weights(q, q_mc, aggregation, temperature, return_std, variance_eps)
    return (w * q).sum(-1)


# --------------------------------------------------------------------------------------------
# Batched access to contexts and chunks (vectorised per episode, never per sample)
# --------------------------------------------------------------------------------------------
def _group_by_episode(episode_idx: np.ndarray):
    order = np.argsort(episode_idx, kind="stable")
    eps, starts = np.unique(episode_idx[order], return_index=True)
    for e, rows in zip(eps, np.split(order, starts[1:])):
        yield int(e), rows


def gather_contexts(
    episodes: Sequence[Episode], episode_idx: np.ndarray, t_end: np.ndarray, context: int, keys: Sequence[str]
) -> dict[str, np.ndarray]:
    """Contexts ending at ``t_end`` (same convention as :func:`workbench.data.samples.context_window`:
    start-padded by repeating observation 0): ``{key: (B, C, ...)}``."""
    episode_idx, t_end = np.asarray(episode_idx), np.asarray(t_end)
    first = episodes[0].obs
    out = {k: np.empty((len(t_end), context) + first[k].shape[1:], first[k].dtype) for k in keys}
    offsets = np.arange(1 - context, 1)
    for e, rows in _group_by_episode(episode_idx):
        idx = np.clip(t_end[rows, None] + offsets, 0, None)
        obs = episodes[e].obs
        for k in keys:
            out[k][rows] = obs[k][idx]
    return out


def gather_chunks(episodes: Sequence[Episode], episode_idx: np.ndarray, t: np.ndarray, horizon: int) -> np.ndarray:
    """Action chunks ``t .. t+H-1`` (B, H, 10), padded like :func:`workbench.data.samples.action_chunk`."""
    episode_idx, t = np.asarray(episode_idx), np.asarray(t)
    out = np.zeros((len(t), horizon, ACTION_DIM), np.float32)
    steps = np.arange(horizon)
    for e, rows in _group_by_episode(episode_idx):
        acts = episodes[e].actions
        idx = t[rows, None] + steps
        real = idx < len(acts)
        chunk = acts[np.minimum(idx, len(acts) - 1)]
        chunk[~real] = 0.0
        chunk[..., GRIPPER_INDEX] = np.where(real, chunk[..., GRIPPER_INDEX], acts[-1, GRIPPER_INDEX])
        out[rows] = chunk
    return out


@dataclass
class NextContexts:
    """The distinct next contexts s_{n+} of a sample index: ``(episode[u], t_end[u])``;
    sample n's next context is ``inverse[n]``."""

    episode: np.ndarray  # (U,)
    t_end: np.ndarray  # (U,)
    inverse: np.ndarray  # (N,)

    def __len__(self) -> int:
        return len(self.t_end)


def unique_next_contexts(index: SampleIndex) -> NextContexts:
    """Distinct (episode, next_t) pairs: the last chunks of an episode share one next context."""
    if len(index) == 0:
        z = np.zeros(0, np.int64)
        return NextContexts(z, z, z)
    key = index.episode.astype(np.int64) * (int(index.next_t.max()) + 1) + index.next_t
    uniq, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    return NextContexts(
        index.episode[first].astype(np.int64), index.next_t[first].astype(np.int64), inverse.astype(np.int64)
    )


def to_device(obs: dict[str, np.ndarray], device: torch.device | str) -> dict[str, torch.Tensor]:
    return {k: torch.as_tensor(v, device=device) for k, v in obs.items()}


# --------------------------------------------------------------------------------------------
# V_{n+} and one planning iteration
# --------------------------------------------------------------------------------------------
@torch.no_grad()
def next_context_values(
    critic: "Critic",
    episodes: Sequence[Episode],
    contexts: NextContexts,
    candidates: np.ndarray,
    obs_keys: Sequence[str],
    device: torch.device | str = "cpu",
    batch_size: int | None = None,
) -> np.ndarray:
    """V (U,) float32 of every distinct next context from its cached candidates (U, K, H, 10)
    with the critic's aggregation (``critic.config``)."""
    cfg = critic.config
    if cfg.aggregation == "none":
        raise ValueError("aggregation 'none' has no next-context value")
    if len(candidates) != len(contexts):
        raise ValueError(f"{len(candidates)} candidate rows for {len(contexts)} next contexts")
    bs = batch_size or cfg.value_batch_size
    passes = cfg.mc_passes if cfg.aggregation == "uncertainty" else 0
    values = np.zeros(len(contexts), np.float32)
    std = float(critic.return_std)
    for s in range(0, len(contexts), bs):
        sl = slice(s, s + bs)
        obs = to_device(
            gather_contexts(episodes, contexts.episode[sl], contexts.t_end[sl], cfg.context, obs_keys), device
        )
        cand = torch.as_tensor(np.asarray(candidates[sl], np.float32), device=device)
        q, q_mc = critic.scores(obs, cand, passes)
        v = aggregate_value(
            q, q_mc if passes else None, cfg.aggregation, cfg.softmax_temperature, std, cfg.variance_eps
        )
        values[sl] = v.float().cpu().numpy()
    return values


def planning_iteration(
    critic: "Critic",
    episodes: Sequence[Episode],
    index: SampleIndex,
    contexts: NextContexts,
    candidates: np.ndarray,
    obs_keys: Sequence[str],
    device: torch.device | str = "cpu",
    levels: Sequence[np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One in-sample planning update: ``(R (N,), V_{n+} per sample (N,))`` from the critic of the
    previous iteration and this iteration's candidates."""
    v_ctx = next_context_values(critic, episodes, contexts, candidates, obs_keys, device)
    v = v_ctx[contexts.inverse]
    return plan_returns(index, critic.config.step_gamma, v, levels), v


# --------------------------------------------------------------------------------------------
# Decision time
# --------------------------------------------------------------------------------------------
def pessimistic_q(
    critic: "Critic",
    obs: dict[str, torch.Tensor],
    candidates: torch.Tensor,
    pessimism: float,
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, K) each: the lower and upper confidence bounds mean -/+ ``pessimism`` x std of the
    critic's Q over its ``mc_passes`` MC-dropout masks. The masks are drawn under a seed taken
    from ``generator`` (the global RNG is left as it was), so a seeded agent decides the same way
    every run."""
    device = candidates.device
    seed = int(
        torch.randint(2**62, (1,), generator=generator, device=generator.device if generator is not None else "cpu")
    )
    with torch.random.fork_rng(devices=[device.index or 0] if device.type == "cuda" else []):
        torch.manual_seed(seed)
        _, q_mc = critic.scores(obs, candidates, passes=critic.config.mc_passes)
    mean, std = q_mc.mean(0), q_mc.std(0, unbiased=True)
    return mean - pessimism * std, mean + pessimism * std


@torch.no_grad()
def select_candidate(
    critic: "Critic | None",
    obs: dict[str, torch.Tensor],
    candidates: torch.Tensor,
    selector: Selector = "max",
    generator: torch.Generator | None = None,
    pessimism: float = 0.0,
    return_threshold: bool = False,
):
    """Pick one of K candidate chunks per context: ``(index (B,) long, scores (B, K))``, and with
    ``return_threshold`` a third tensor (B,): the score a candidate had to exceed to override the
    policy's own sample (candidate 0's upper bound when gated, its score otherwise; NaN for
    ``random`` and ``single``), so that a caller can show by what margin the critic overrode it.

    * ``max``, ``uncertainty``, ``softmax``: the argmax of the critic's value of each candidate
      (the paper executes "the chunk with the highest predicted value"); ``uncertainty`` and
      ``softmax`` name the ablation rows and check that ``critic`` was trained with that
      aggregation. The aggregation only shapes the critic's training targets, not this choice.
      The value is the deterministic Q with ``pessimism`` 0 (the paper's rule). With
      ``pessimism`` p > 0 the critic *overrides* the policy's own sample only where it is sure:
      candidate 0 (a plain policy sample, what ``single`` executes) is kept unless the best lower
      bound mean - p std of :func:`pessimistic_q` exceeds candidate 0's upper bound mean + p std;
      the scores returned are the lower bounds. Why: the critic cannot tell one mode's K samples
      apart (the spread of Q over them is a fraction of its MC-dropout std in every mode), so an
      argmax over them is dropout noise, which lost open_drawer episodes the policy alone solves;
      the gate keeps the policy's sample there and still lets the critic help where it can
      (evidence: docs/findings.md, "The critic overrides the policy only behind a gate").
    * ``random``: uniform over K (``generator`` seeds it); ``single``: candidate 0 (the policy
      alone, meant for K = 1). Both ignore the scores for the choice; the scores are still Q
      when a critic is given (for display), else zeros.
    """
    if selector not in SELECTORS:
        raise ValueError(f"selector must be one of {SELECTORS}, got {selector!r}")
    if candidates.ndim != 4:
        raise ValueError(f"candidates must be (B, K, H, {ACTION_DIM}), got {tuple(candidates.shape)}")
    b, k = candidates.shape[:2]
    gated = False
    if critic is None:
        if selector not in ("random", "single"):
            raise ValueError(f"selector {selector!r} needs a critic")
        scores = torch.zeros(b, k, device=candidates.device)
    else:
        if selector in ("uncertainty", "softmax") and critic.config.aggregation != selector:
            raise ValueError(
                f"selector {selector!r} given a critic trained with aggregation {critic.config.aggregation!r}"
            )
        gated = pessimism > 0 and selector not in ("random", "single") and critic.config.dropout > 0
        if gated:
            scores, upper = pessimistic_q(critic, obs, candidates, pessimism, generator)
        else:
            scores, _ = critic.scores(obs, candidates, passes=0)
    if selector == "random":
        gen_device = generator.device if generator is not None else "cpu"
        index = torch.randint(k, (b,), generator=generator, device=gen_device).to(candidates.device)
    elif selector == "single":
        index = torch.zeros(b, dtype=torch.long, device=candidates.device)
    else:
        best, index = scores.max(dim=-1)
        if gated:  # the policy's own sample stands unless a candidate's interval clears it
            index = torch.where(best > upper[:, 0], index, torch.zeros_like(index))
    if not return_threshold:
        return index, scores
    if selector in ("random", "single"):
        threshold = torch.full((b,), float("nan"), device=candidates.device)
    else:
        threshold = upper[:, 0] if gated else scores[:, 0]
    return index, scores, threshold
