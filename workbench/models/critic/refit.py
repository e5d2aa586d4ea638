"""Refit a trained critic on demos plus the agent's own rollouts, with Monte-Carlo returns.

The policy stays frozen; the critic of ``<run>/critic-<aggregation>`` is trained further on

* the demo samples with the return targets of its last planning iteration (and its graded
  negatives, when it was trained with them), so that what in-sample planning learned stays;
* every executed chunk of the rollouts (:mod:`workbench.runners.explore`) with its Monte-Carlo
  return from the real outcome: ``gamma^(T-1-t)`` where the episode earned the task reward at its
  last step T-1 (a task, or the place sub-task), ``gamma^(T-t) * V_T`` where a sub-task without
  the task reward succeeded (V_T: the critic's uncertainty-weighted value at its end, recorded
  with the episode), 0 where the episode failed (per control step, the critic's ``step_gamma``);
* every candidate of the branched release decisions (:mod:`workbench.runners.branches`) with the
  Monte-Carlo return of its own branches, and (``rank_weight``) a logistic ranking loss on pairs
  of one decision's candidates whose returns differ: the contrast within one decision, which the
  regression alone barely fits (its within-decision AUC on its own training branches stayed at
  0.63-0.65; docs/findings.md, "Branching from saved states");
* (``pushdown_weight`` > 0, the default; Cal-QL's conservative term) one chunk the decision did
  not execute, pushed down to no more than the decision's Monte-Carlo return: a candidate nobody
  tried is not worth more than what the agent got from there (not for branched decisions, whose
  other candidates were tried).

Each step draws ``batch_size`` samples, ``rollout_fraction`` of them rollout decisions. The result
is saved as one more checkpoint of the same critic folder (step = the last planning iteration + 1,
``extra.refit`` says from which rollouts), so the offline critic stays loadable at its own step
and every reader of the folder (eval, the page) takes the refit one as the newest.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch.nn import functional as F
from tqdm.auto import tqdm


@dataclass
class RefitConfig:
    epochs: int = 3
    """Passes over the rollout decisions."""
    rollout_fraction: float = 0.5
    """Share of every batch drawn from the rollout decisions (the rest: demo samples)."""
    pushdown_weight: float = 1.0
    """Weight of the push-down of one unexecuted candidate to the decision's Monte-Carlo return
    (0: none; 1 measured best, results/cpu/critic/README.md)."""
    rank_weight: float = 1.0
    """Weight of the pairwise ranking loss within branched decisions (a logistic loss on the Q
    difference of two candidates of one decision whose branches' returns differ; 0: none)."""
    rank_pairs: int = 64
    """Candidate pairs of the ranking loss a step."""
    lr: float = 1e-4
    batch_size: int = 256
    seed: int = 0

    def __post_init__(self) -> None:
        if self.epochs < 1:
            raise ValueError(f"--refit-epochs must be >= 1, got {self.epochs}")
        if not 0.0 < self.rollout_fraction < 1.0:
            raise ValueError(f"--rollout-fraction must be in (0, 1), got {self.rollout_fraction}")
        if self.pushdown_weight < 0:
            raise ValueError(f"--pushdown-weight must be >= 0, got {self.pushdown_weight}")
        if self.rank_weight < 0:
            raise ValueError(f"--rank-weight must be >= 0, got {self.rank_weight}")


def mc_returns(arrays: dict, steps: int, success: bool, rewarded: bool, step_gamma: float) -> np.ndarray:
    """(D,) Monte-Carlo return of every decision of one rollout episode (the module docstring);
    ``rewarded``: the episode's success is the task reward (a task, or the place sub-task)."""
    t = arrays["t"].astype(np.float64)
    if success and rewarded:
        return (step_gamma ** (steps - 1 - t)).astype(np.float32)
    if success and "terminal_value" in arrays:
        return (step_gamma ** (steps - t) * max(float(arrays["terminal_value"]), 0.0)).astype(np.float32)
    return np.zeros(len(t), np.float32)


@dataclass
class RolloutSamples:
    context: dict[str, np.ndarray]  # {key: (N, C, ...)}
    candidates: np.ndarray  # (N, K, H, 10) float16
    chosen: np.ndarray  # (N,)
    returns: np.ndarray  # (N,) Monte-Carlo return of the executed chunk
    env: np.ndarray  # (N,) env name of each decision
    episode: np.ndarray  # (N,) rollout episode number
    success: np.ndarray  # (N,) bool: the episode succeeded
    scores: np.ndarray  # (N, K) the exploring critic's Q at recording time
    overrode: np.ndarray  # (N,) bool: the critic's pick was executed over the policy's sample
    branch_decision: np.ndarray  # (N,) the branched release decision a row is a candidate of (-1: none)

    def __len__(self) -> int:
        return len(self.returns)

    @property
    def branched(self) -> np.ndarray:
        """(N,) bool: a candidate of a branched release decision (with its own return)."""
        return self.branch_decision >= 0

    @property
    def executed(self) -> np.ndarray:
        return self.candidates[np.arange(len(self)), self.chosen].astype(np.float32)


def rollout_samples(episodes: Sequence, keys: Sequence[str], step_gamma: float) -> RolloutSamples:
    """Every decision of ``episodes`` (:func:`workbench.runners.explore.read_rollouts`) as one set,
    then every candidate of their branched release decisions (:mod:`workbench.runners.branches`),
    each as a decision that executed it, with its branches' Monte-Carlo return."""
    eps = [ep for ep in episodes if len(ep.arrays.get("t", ())) > 0]
    if not eps:
        raise ValueError("rollouts: no recorded decision")
    missing = [k for k in keys if f"ctx__{k}" not in eps[0].arrays]
    if missing:
        raise ValueError(f"rollouts: the recorded contexts lack {missing} (recorded with another critic's keys)")
    cat = np.concatenate
    n = [len(ep.arrays["t"]) for ep in eps]
    parts = [
        dict(
            context={k: cat([ep.arrays[f"ctx__{k}"] for ep in eps]) for k in keys},
            candidates=cat([ep.arrays["candidates"] for ep in eps]),
            chosen=cat([ep.arrays["chosen"] for ep in eps]).astype(np.int64),
            returns=cat([mc_returns(ep.arrays, ep.steps, ep.success, ep.rewarded, step_gamma) for ep in eps]),
            env=np.repeat(np.array([ep.env for ep in eps]), n),
            episode=np.repeat(np.arange(len(eps)), n),
            success=np.repeat(np.array([ep.success for ep in eps]), n),
            scores=cat([ep.arrays["scores"] for ep in eps]),
            overrode=cat([ep.arrays["chosen"] != 0 for ep in eps]),
            branch_decision=np.full(sum(n), -1),
        )
    ]
    branched = 0  # decisions so far
    for e, ep in enumerate(eps):
        if "branch__t" in ep.arrays:
            parts.append(_branch_rows(ep, e, keys, step_gamma, first=branched))
            branched += len(ep.arrays["branch__t"])
    return RolloutSamples(
        **{f: cat([p[f] for p in parts]) if f != "context" else _cat_context(parts, keys) for f in parts[0]}
    )


def _cat_context(parts: list[dict], keys: Sequence[str]) -> dict[str, np.ndarray]:
    return {k: np.concatenate([p["context"][k] for p in parts]) for k in keys}


def _branch_rows(ep, e: int, keys: Sequence[str], step_gamma: float, first: int) -> dict:
    """The K candidates of each of an episode's B branched decisions as B x K rows."""
    from workbench.runners.branches import branch_returns

    a = ep.arrays
    b, k = a["branch__success"].shape[:2]
    rows = np.repeat(np.arange(b), k)
    returns = branch_returns(a["branch__success"], a["branch__steps"], step_gamma)  # (B, K)
    return dict(
        context={key: a[f"branch__ctx__{key}"][rows] for key in keys},
        candidates=a["branch__candidates"][rows],
        chosen=np.tile(np.arange(k), b).astype(np.int64),
        returns=returns.reshape(-1),
        env=np.full(b * k, ep.env),
        episode=np.full(b * k, e),
        success=(returns > 0).reshape(-1),
        scores=np.full((b * k, k), np.nan, np.float32),
        overrode=np.zeros(b * k, bool),
        branch_decision=first + rows,
    )


def _ranked_pairs(roll: RolloutSamples) -> np.ndarray | None:
    """(P, 2) row pairs (better, worse) of every branched decision: two of its candidates whose
    branches' returns differ; None without any."""
    out = []
    for d in np.unique(roll.branch_decision[roll.branch_decision >= 0]):
        rows = np.nonzero(roll.branch_decision == d)[0]
        r = roll.returns[rows]
        hi, lo = np.nonzero(r[:, None] > r[None, :])
        out.append(np.stack([rows[hi], rows[lo]], 1))
    out = [p for p in out if len(p)]
    return np.concatenate(out) if out else None


def _rank_loss(critic, roll: RolloutSamples, pairs: np.ndarray, rng, n: int, device) -> torch.Tensor:
    """Logistic (Bradley-Terry) loss that the better candidate of a pair scores above the worse, in
    normalised Q units (both candidates of a pair share their context)."""
    pick = pairs[rng.integers(len(pairs), size=n)]
    obs = {k: torch.as_tensor(v[pick[:, 0]], dtype=torch.float32, device=device) for k, v in roll.context.items()}
    chunks = torch.as_tensor(roll.candidates[pick, roll.chosen[pick]], dtype=torch.float32, device=device)
    q = critic.forward_normalised(obs, chunks)
    return F.softplus(q[:, 1] - q[:, 0]).mean()


def _demo_targets(critic_dir: Path, episodes, index) -> np.ndarray:
    """The last planning iteration's return target of every demo sample, in ``index`` order."""
    from workbench.models.train_critic import finished_iterations, read_returns, returns_path

    done = finished_iterations(critic_dir)
    if not done:
        raise ValueError(f"{critic_dir}: no finished planning iteration to refit from")
    _, per_episode = read_returns(returns_path(critic_dir, done[-1]))
    out = []
    for e, ep in enumerate(episodes):
        r = per_episode.get(ep.episode_id)
        t = index.t[index.episode == e]
        if r is None or len(r.t) != len(t) or not np.array_equal(r.t, t):
            raise ValueError(
                f"{returns_path(critic_dir, done[-1])}: its samples of demo {ep.episode_id} do not match "
                "the demos (collected again since the critic was trained?)"
            )
        out.append(r.returns)
    return np.concatenate(out)


def refit_critic(
    run_dir: Path | str,
    rollouts: Path | str,
    aggregation: str = "uncertainty",
    config: RefitConfig | None = None,
    device: str = "cpu",
    progress: bool = True,
):
    """Refit ``<run>/critic-<aggregation>`` on its demos and the rollouts in ``rollouts`` (module
    docstring); returns the refit critic (saved as the folder's newest checkpoint)."""
    from workbench.data.demos import find_trajectory, load_episodes
    from workbench.data.samples import build_sample_index
    from workbench.models.critic.model import Critic
    from workbench.models.train_critic import _seed, checkpoint_root, demo_loss, output_dir
    from workbench.runners.explore import check_same_policy, read_rollouts
    from workbench.system import numeric

    numeric.configure_torch("training")
    config = config or RefitConfig()
    run_dir, rollouts = Path(run_dir), Path(rollouts)
    manifest = check_same_policy(rollouts, run_dir)
    critic_dir = output_dir(run_dir, aggregation)
    base = Critic.from_checkpoint(critic_dir, device)
    if base.config.extra.get("refit"):
        raise ValueError(
            f"{critic_dir}: its newest checkpoint is already a refit (step {base.checkpoint_step}); "
            "refit from a folder whose newest checkpoint is the offline critic"
        )
    cfg = base.config
    keys = tuple(cfg.state_keys) + tuple(cfg.depth_keys)
    episodes = load_episodes(find_trajectory(run_dir), depth_shape=cfg.depth_shape if cfg.depth_keys else None)
    index = build_sample_index(
        episodes, context=cfg.context, horizon=cfg.horizon, stride=cfg.stride, gamma=cfg.step_gamma
    )
    demo_returns = _demo_targets(critic_dir, episodes, index)
    roll = rollout_samples(read_rollouts(rollouts), keys, cfg.step_gamma)

    critic = base
    rng = np.random.default_rng(_seed(config.seed, 11))
    torch.manual_seed(_seed(config.seed, 12))
    negatives = torch.Generator().manual_seed(_seed(config.seed, 13))
    opt = torch.optim.AdamW(critic.parameters(), lr=config.lr, weight_decay=cfg.weight_decay, foreach=True)
    mean, std = float(critic.return_mean), float(critic.return_std)
    n_roll = max(1, int(round(config.batch_size * config.rollout_fraction)))
    n_demo = config.batch_size - n_roll
    steps = config.epochs * -(-len(roll) // n_roll)
    roll_targets = torch.as_tensor((roll.returns - mean) / std)
    pairs = _ranked_pairs(roll)
    critic.train()
    losses = []
    for _ in tqdm(range(steps), desc="critic refit", disable=not progress):
        rows = rng.integers(len(index), size=n_demo)
        demo_r = torch.as_tensor(demo_returns[rows], device=device)
        loss_demo = demo_loss(
            critic, episodes, index, rows, demo_r, (demo_r - mean) / std, cfg, keys, device, negatives
        )
        r_rows = rng.integers(len(roll), size=n_roll)
        r_obs = {k: torch.as_tensor(v[r_rows], dtype=torch.float32, device=device) for k, v in roll.context.items()}
        executed = torch.as_tensor(roll.candidates[r_rows, roll.chosen[r_rows]], dtype=torch.float32, device=device)
        target = roll_targets[r_rows].to(device)
        if config.pushdown_weight > 0:
            k = roll.candidates.shape[1]
            other = (roll.chosen[r_rows] + rng.integers(1, k, size=n_roll)) % k  # any candidate but the executed one
            untried = torch.as_tensor(roll.candidates[r_rows, other], dtype=torch.float32, device=device)
            pred = critic.forward_normalised(r_obs, torch.stack([executed, untried], 1))
            # a branched row's other candidates have returns of their own: no push-down there
            push = torch.as_tensor(roll.branch_decision[r_rows] < 0, dtype=pred.dtype, device=device)
            loss_roll = (
                F.mse_loss(pred[:, 0], target) + config.pushdown_weight * (F.relu(pred[:, 1] - target) * push).mean()
            )
        else:
            loss_roll = F.mse_loss(critic.forward_normalised(r_obs, executed[:, None])[:, 0], target)
        loss = loss_demo + loss_roll
        if pairs is not None and config.rank_weight > 0:
            loss = loss + config.rank_weight * _rank_loss(critic, roll, pairs, rng, config.rank_pairs, device)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(critic.parameters(), 1.0)
        opt.step()
        losses.append(loss.item())
    critic.eval()
    refit = {
        "rollouts": str(rollouts),
        "rollout_critic": manifest.get("critic"),
        "decisions": len(roll),
        "episodes": int(roll.episode.max()) + 1,
        "base_step": base.checkpoint_step,
        "config": asdict(config),
    }
    critic.config.extra = {**cfg.extra, "refit": refit}
    step = base.checkpoint_step + 1
    critic.save(checkpoint_root(critic_dir), step, {"refit": refit, "last_loss": float(np.mean(losses[-20:]))})
    print(
        f"critic refit: {len(roll)} rollout decisions of {refit['episodes']} episodes "
        f"(mean Monte-Carlo return {roll.returns.mean():.3f}) and {len(index)} demo samples, {steps} steps; "
        f"saved as step {step} of {critic_dir} (the offline critic stays at step {base.checkpoint_step})"
    )
    return critic


__all__ = ["RefitConfig", "RolloutSamples", "mc_returns", "refit_critic", "rollout_samples"]
