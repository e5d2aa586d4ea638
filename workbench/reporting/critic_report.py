"""The critic report: does the critic's score stand clear of its own noise where it must rank?

Per behaviour mode (the demos' hidden labels, read here for this diagnosis only; no learner reads
them):

* **targets**: the mean return target at the first chunk of the mode's training demos, after
  the last planning iteration (and before planning, iteration 0), against the critic's median
  MC-dropout std of Q(s, a_demo) at those contexts. Where the target is not >= 2x that std, the
  reward has not reached the mode's start in any form the critic can tell from noise (the
  per-step discount's failure: 0.99 ** 1,000 = 4e-5).
* **spread**: at held-out contexts (expert demos of a development block of episode seeds,
  200,000,000 and up, disjoint from the training demos and from the tables' episodes), the std
  over the K policy samples of the critic's deterministic Q, against the median MC-dropout std of
  those candidates. A critic can rank a mode's samples only where the spread is >= 1x its noise.
  Beside it: how often the demo's own chunk scores above the median policy sample there.

With held-out rollouts of the agent (``workbench rollouts --episode-seed-start 200000000``,
workbench/runners/explore.py), per env (a sub-task env is one mode; the tasks are whole chains):

* **rollout AUC**: the probability that the critic scores an executed chunk followed by success
  above one followed by failure (decisions of successful against failed episodes, ties half);
* **overrides**: how often this critic's gated rule (``pessimism`` 1, the default ``ours``) would
  replace the policy's sample, and the mean Monte-Carlo return after the executed critic's pick
  against after the policy's own sample (the exploration coin chose between them at random, so
  the two are compared on the same contexts' distribution);
* **release correlation** (place and the tasks): Spearman's rank correlation, over episodes, of Q
  of the chunk executed at the release decision (the last decision still holding the object)
  with minus the release error it led to (the object's xy distance to the target);
* **branched release decisions** (rollouts with ``--branch-decisions``, workbench/runners/branches.py),
  where every candidate of one decision was run: the within-decision AUC of Q (candidates whose
  branches succeeded over those whose branches failed) and the within-decision rank correlation
  of Q with minus the release error, each averaged over the decisions where it is defined; and
  the branches' success rate of the candidate each rule picks: the policy's own sample, a uniform
  pick (the mean candidate), an oracle (the best), the critic's argmax, the gated rule.

The report is one JSON and one Markdown table (``<out>/critic_report.json|.md``); the command
prints the table. Why these figures and what they measured: docs/findings.md, "Critic report".
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from workbench.system.atomic import atomic_write_json, atomic_write_text
from workbench.vocabulary import DEV_EPISODE_SEED_START

#: Episode seeds of the held-out demos start here (a development block).
HELDOUT_SEED_OFFSET = DEV_EPISODE_SEED_START
#: Policy samples per held-out context (the decision's K).
REPORT_CANDIDATES = 16


@dataclass
class ModeFigures:
    mode: str
    demos: int = 0
    first_target: float = float("nan")  # mean return target at the first chunk, last iteration
    first_target_plain: float = float("nan")  # the same before planning (iteration 0)
    first_mc_std: float = float("nan")  # median MC-dropout std of Q(s, a_demo) there
    target_over_std: float = float("nan")
    heldout_contexts: int = 0
    q_mean: float = float("nan")  # mean deterministic Q of the policy samples at held-out contexts
    spread: float = float("nan")  # median over contexts of the std of Q over the K samples
    mc_std: float = float("nan")  # median MC-dropout std of the samples' Q
    spread_over_std: float = float("nan")  # median over contexts of spread / MC-dropout std
    demo_above_median: float = float("nan")  # fraction of contexts where the demo chunk beats the median sample


@dataclass
class RolloutFigures:
    env: str
    episodes: int = 0
    successes: int = 0
    decisions: int = 0
    auc: float = float("nan")  # executed chunks before success over those before failure
    gated_override_rate: float = float("nan")  # decisions where the gated rule replaces candidate 0
    return_after_pick: float = float("nan")  # mean MC return after an executed critic's pick (not candidate 0)
    return_after_sample: float = float("nan")  # mean MC return after the executed policy sample
    releases: int = 0
    release_spearman: float = float("nan")  # rank correlation of Q at the release with -(release error)
    branched: int = 0  # branched release decisions (workbench/runners/branches.py)
    branch_auc: float = float("nan")  # mean within-decision AUC of Q, succeeding over failing candidates
    branch_spearman: float = float("nan")  # mean within-decision rank correlation of Q with -(release error)
    branch_rate_sample: float = float("nan")  # branch success rate of candidate 0, the policy's own sample
    branch_rate_mean: float = float("nan")  # ... of the mean candidate (a uniform pick)
    branch_rate_best: float = float("nan")  # ... of the best candidate (an oracle's pick)
    branch_rate_argmax: float = float("nan")  # ... of the critic's argmax of Q
    branch_rate_gated: float = float("nan")  # ... of the gated rule's pick


@dataclass
class CriticReport:
    critic: str
    iteration: int
    discount: str
    gamma: float
    heldout: str
    modes: list[ModeFigures] = field(default_factory=list)
    rollouts: list[RolloutFigures] = field(default_factory=list)
    rollouts_dir: str | None = None

    def to_json(self) -> dict:
        return asdict(self)

    def rollout_markdown(self) -> str:
        rows = [
            f"Held-out rollouts `{self.rollouts_dir}`:",
            "",
            "| env | episodes | successes | decisions | rollout AUC | gated override rate | MC return after "
            "the critic's pick | after the policy's sample | releases | release Spearman |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in self.rollouts:
            rows.append(
                f"| {r.env} | {r.episodes} | {r.successes} | {r.decisions} | {r.auc:.2f} | "
                f"{r.gated_override_rate:.1%} | {r.return_after_pick:.3f} | {r.return_after_sample:.3f} | "
                f"{r.releases} | {r.release_spearman:.2f} |"
            )
        branched = [r for r in self.rollouts if r.branched]
        if branched:
            rows += [
                "",
                "Branched release decisions (every candidate run from the saved state); the success rate of the "
                "candidate each rule picks:",
                "",
                "| env | decisions | within-decision AUC | within-decision release Spearman | policy's sample | "
                "uniform pick | best of K | critic's argmax | gated rule |",
                "|---|---|---|---|---|---|---|---|---|",
            ]
            for r in branched:
                rows.append(
                    f"| {r.env} | {r.branched} | {r.branch_auc:.2f} | {r.branch_spearman:.2f} | "
                    f"{r.branch_rate_sample:.2f} | {r.branch_rate_mean:.2f} | {r.branch_rate_best:.2f} | "
                    f"{r.branch_rate_argmax:.2f} | {r.branch_rate_gated:.2f} |"
                )
        return "\n".join(rows) + "\n"

    def markdown(self) -> str:
        rows = [
            f"Critic `{self.critic}` (iteration {self.iteration}, discount {self.discount}, gamma {self.gamma}); "
            f"held-out contexts from `{self.heldout}`.",
            "",
            "| mode | first-chunk target (plain) | MC-dropout std | target / std | held-out contexts | Q | "
            "spread over K | MC std | spread / std | demo chunk above median sample |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for m in self.modes:
            rows.append(
                f"| {m.mode} | {m.first_target:.4f} ({m.first_target_plain:.4f}) | {m.first_mc_std:.4f} | "
                f"{m.target_over_std:.2f} | {m.heldout_contexts} | {m.q_mean:.4f} | {m.spread:.4f} | "
                f"{m.mc_std:.4f} | {m.spread_over_std:.2f} | {m.demo_above_median:.0%} |"
            )
        return "\n".join(rows) + "\n" + ("\n" + self.rollout_markdown() if self.rollouts else "")


def _mc_q(critic, obs: dict[str, torch.Tensor], chunks: torch.Tensor, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic Q (B, K) and MC-dropout std (B, K) of ``chunks`` (B, K, H, 10), with the
    dropout masks drawn under ``seed`` (the global RNG is left as it was)."""
    with torch.no_grad(), torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        q, q_mc = critic.scores(obs, chunks, passes=critic.config.mc_passes)
    return q.cpu().numpy(), q_mc.std(0, unbiased=True).cpu().numpy()


def _batches(n: int, size: int):
    for s in range(0, n, size):
        yield slice(s, min(n, s + size))


def first_chunk_figures(
    critic, episodes, labels: dict[int, str], returns_dir: Path, obs_keys: Sequence[str], device: str, batch: int = 128
) -> dict[str, dict]:
    """Per mode: the mean target at t = 0 after the last and the first iteration, and the median
    MC-dropout std of Q(s_0, a_demo)."""
    from workbench.models.planning import gather_chunks, gather_contexts, to_device
    from workbench.models.train_critic import read_returns, return_iterations

    its = return_iterations(returns_dir)
    if not its:
        raise FileNotFoundError(f"{returns_dir}/returns: no return targets (train the critic first)")
    _, last = read_returns(returns_dir / "returns" / f"iter_{its[-1]}.npz")
    _, plain = read_returns(returns_dir / "returns" / f"iter_{its[0]}.npz")
    cfg = critic.config
    ep_idx = np.arange(len(episodes))
    zeros = np.zeros(len(episodes), np.int64)
    stds = np.zeros(len(episodes), np.float32)
    for sl in _batches(len(episodes), batch):
        obs = to_device(gather_contexts(episodes, ep_idx[sl], zeros[sl], cfg.context, obs_keys), device)
        chunks = torch.as_tensor(gather_chunks(episodes, ep_idx[sl], zeros[sl], cfg.horizon), device=device)[:, None]
        stds[sl] = _mc_q(critic, obs, chunks, seed=sl.start)[1][:, 0]
    out: dict[str, dict] = {}
    for e, ep in enumerate(episodes):
        mode = labels.get(ep.episode_id, "?")
        d = out.setdefault(mode, {"targets": [], "plain": [], "stds": []})
        if ep.episode_id in last:
            d["targets"].append(float(last[ep.episode_id].returns[0]))
            d["plain"].append(float(plain[ep.episode_id].returns[0]))
        d["stds"].append(float(stds[e]))
    return out


def heldout_figures(
    critic,
    policy,
    episodes,
    labels: dict[int, str],
    obs_keys: Sequence[str],
    device: str,
    per_demo: int = 6,
    candidates: int = REPORT_CANDIDATES,
    seed: int = 0,
) -> dict[str, dict]:
    """Per mode, at ``per_demo`` evenly spaced decision times of each held-out demo: Q of K policy
    samples (its mean, its spread, the MC-dropout std) and whether the demo's own chunk beats the
    median sample."""
    from workbench.models.planning import gather_chunks, gather_contexts, to_device

    cfg = critic.config
    ep_rows, t_rows = [], []
    for e, ep in enumerate(episodes):
        for t in np.unique(np.linspace(0, max(ep.length - cfg.horizon, 0), per_demo).astype(np.int64)):
            ep_rows.append(e)
            t_rows.append(int(t))
    ep_rows, t_rows = np.asarray(ep_rows), np.asarray(t_rows)
    gen = torch.Generator(device=device).manual_seed(seed)
    out: dict[str, dict] = {}
    for sl in _batches(len(ep_rows), 32):
        obs = to_device(gather_contexts(episodes, ep_rows[sl], t_rows[sl], cfg.context, obs_keys), device)
        samples = policy.sample(obs, candidates, generator=gen)
        demo = torch.as_tensor(gather_chunks(episodes, ep_rows[sl], t_rows[sl], cfg.horizon), device=device)[:, None]
        q, std = _mc_q(critic, obs, torch.cat([samples, demo], 1), seed=seed + sl.start)
        for row, e in enumerate(ep_rows[sl]):
            mode = labels.get(episodes[e].episode_id, "?")
            d = out.setdefault(mode, {"q": [], "spread": [], "std": [], "ratio": [], "demo_above": []})
            qs, ss = q[row, :-1], std[row, :-1]
            d["q"].append(float(qs.mean()))
            d["spread"].append(float(qs.std()))
            d["std"].append(float(np.median(ss)))
            d["ratio"].append(float(qs.std() / max(np.median(ss), 1e-12)))
            d["demo_above"].append(float(q[row, -1] > np.median(qs)))
    return out


def _auc(pos: np.ndarray, neg: np.ndarray) -> float:
    """P(a positive scores above a negative), ties counted half (the Mann-Whitney statistic)."""
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    from scipy.stats import rankdata

    ranks = rankdata(np.concatenate([pos, neg]))
    return float((ranks[: len(pos)].sum() - len(pos) * (len(pos) + 1) / 2) / (len(pos) * len(neg)))


def rollout_figures(
    critic, rollouts_dir: Path, device: str, pessimism: float = 1.0, batch: int = 64
) -> list[RolloutFigures]:
    """The rollout figures of the module docstring, per env in :data:`ROLLOUT_ENVS` order, then
    ``all`` (every decision pooled)."""
    from scipy.stats import spearmanr

    from workbench.models.critic.refit import rollout_samples
    from workbench.models.planning import select_candidate
    from workbench.runners.explore import ROLLOUT_ENVS, read_rollouts

    cfg = critic.config
    keys = tuple(cfg.state_keys) + tuple(cfg.depth_keys)
    episodes = read_rollouts(rollouts_dir)
    if not episodes:
        raise FileNotFoundError(f"--rollouts {rollouts_dir}: no recorded episode")
    s = rollout_samples(episodes, keys, cfg.step_gamma)
    q_exec = np.zeros(len(s), np.float32)
    gated = np.zeros(len(s), bool)
    gen = torch.Generator(device=device).manual_seed(0)
    for sl in _batches(len(s), batch):
        obs = {k: torch.as_tensor(v[sl], dtype=torch.float32, device=device) for k, v in s.context.items()}
        cands = torch.as_tensor(s.candidates[sl], dtype=torch.float32, device=device)
        with torch.no_grad():
            q, _ = critic.scores(obs, cands, passes=0)
            index, _ = select_candidate(critic, obs, cands, selector="max", generator=gen, pessimism=pessimism)
        q_exec[sl] = q.cpu().numpy()[np.arange(sl.stop - sl.start), s.chosen[sl]]
        gated[sl] = index.cpu().numpy() != 0
    branches = _branch_scores(critic, episodes, keys, device, pessimism, gen)
    out = []
    for env in [e for e in ROLLOUT_ENVS if e in set(s.env)] + ["all"]:
        rows = (np.ones(len(s), bool) if env == "all" else s.env == env) & ~s.branched
        eps = [ep for ep in episodes if env in ("all", ep.env)]
        f = RolloutFigures(
            env=env, episodes=len(eps), successes=sum(ep.success for ep in eps), decisions=int(rows.sum())
        )
        f.auc = _auc(q_exec[rows & s.success], q_exec[rows & ~s.success])
        f.gated_override_rate = float(gated[rows].mean())
        pick, sample = rows & s.overrode, rows & ~s.overrode
        f.return_after_pick = float(s.returns[pick].mean()) if pick.any() else float("nan")
        f.return_after_sample = float(s.returns[sample].mean()) if sample.any() else float("nan")
        # the release decision of each episode that let go: its last decision still holding the object
        q_rel, err = [], []
        for e, ep in enumerate(episodes):
            error = ep.arrays["record"].get("release_error")
            if env not in ("all", ep.env) or error is None or "ctx__is_grasped" not in ep.arrays:
                continue
            held = np.nonzero(ep.arrays["ctx__is_grasped"][:, -1, 0] > 0.5)[0]
            if len(held):
                q_rel.append(q_exec[np.nonzero(s.episode == e)[0][held[-1]]])
                err.append(error)
        f.releases = len(err)
        if len(err) >= 3 and np.std(err) > 0 and np.std(q_rel) > 0:
            f.release_spearman = float(spearmanr(q_rel, -np.asarray(err)).statistic)
        _branch_figures(f, [b for b in branches if env in ("all", b["env"])])
        out.append(f)
    return out


def _branch_scores(critic, episodes, keys, device: str, pessimism: float, gen) -> list[dict]:
    """Per branched decision: the critic's Q of its K candidates, the gated rule's pick, each
    candidate's success rate and mean release error over its branches."""
    from workbench.models.planning import select_candidate

    out = []
    for ep in episodes:
        a = ep.arrays
        if "branch__t" not in a:
            continue
        obs = {k: torch.as_tensor(a[f"branch__ctx__{k}"], dtype=torch.float32, device=device) for k in keys}
        cands = torch.as_tensor(a["branch__candidates"], dtype=torch.float32, device=device)
        with torch.no_grad():
            q, _ = critic.scores(obs, cands, passes=0)
            gated, _ = select_candidate(critic, obs, cands, selector="max", generator=gen, pessimism=pessimism)
        with warnings.catch_warnings():  # a candidate none of whose branches let go: NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            release = np.nanmean(a["branch__release_xy"], axis=-1) if "branch__release_xy" in a else None
        for b in range(len(a["branch__t"])):
            out.append(
                {
                    "env": ep.env,
                    "q": q[b].cpu().numpy(),
                    "gated": int(gated[b]),
                    "rate": a["branch__success"][b].mean(axis=-1),
                    "release": None if release is None else release[b],
                }
            )
    return out


def _branch_figures(f: RolloutFigures, branches: list[dict]) -> None:
    from scipy.stats import spearmanr

    f.branched = len(branches)
    if not branches:
        return
    aucs, rhos = [], []
    for b in branches:
        won, lost = b["rate"] > 0.5, b["rate"] < 0.5
        if won.any() and lost.any():
            aucs.append(_auc(b["q"][won], b["q"][lost]))
        r = b["release"]
        if r is not None:
            ok = np.isfinite(r)
            if ok.sum() >= 3 and np.std(r[ok]) > 0 and np.std(b["q"][ok]) > 0:
                rhos.append(float(spearmanr(b["q"][ok], -r[ok]).statistic))
    f.branch_auc = float(np.mean(aucs)) if aucs else float("nan")
    f.branch_spearman = float(np.mean(rhos)) if rhos else float("nan")
    f.branch_rate_sample = float(np.mean([b["rate"][0] for b in branches]))
    f.branch_rate_mean = float(np.mean([b["rate"].mean() for b in branches]))
    f.branch_rate_best = float(np.mean([b["rate"].max() for b in branches]))
    f.branch_rate_argmax = float(np.mean([b["rate"][int(np.argmax(b["q"]))] for b in branches]))
    f.branch_rate_gated = float(np.mean([b["rate"][b["gated"]] for b in branches]))


def heldout_demos(
    run_dir: Path, heldout_dir: Path, per_mode: int, scale: str, depth: bool, progress: bool = True
) -> Path:
    """The held-out demos' trajectory (collected into ``heldout_dir`` when missing, resumable)."""
    from workbench.data.demos import find_trajectory
    from workbench.stages import collect_demos

    try:
        return find_trajectory(heldout_dir)
    except FileNotFoundError:
        pass
    collect_demos(
        heldout_dir,
        scale,
        progress=progress,
        per_mode=per_mode,
        depth=depth,
        episode_seed_offset=HELDOUT_SEED_OFFSET,
    )  # collect_demos resumes by itself
    return find_trajectory(heldout_dir)


def critic_report(
    run_dir: Path,
    critic_dir: Path | None = None,
    heldout_dir: Path | None = None,
    per_mode: int = 10,
    scale: str = "cpu",
    device: str = "cpu",
    out: Path | None = None,
    progress: bool = True,
    rollouts_dir: Path | None = None,
) -> CriticReport:
    """Write and return the report of ``critic_dir`` (default ``<run>/critic-uncertainty``) with
    the policy of ``run_dir``; held-out demos from ``heldout_dir`` (default
    ``<run>/critic-report/heldout``, collected there when missing)."""
    from workbench.data.demos import find_trajectory, load_behavior_labels, load_episodes
    from workbench.models.critic import Critic
    from workbench.models.policy import FlowMatchingPolicy
    from workbench.models.train_critic import return_iterations

    run_dir = Path(run_dir)
    critic_dir = Path(critic_dir) if critic_dir else run_dir / "critic-uncertainty"
    heldout_dir = Path(heldout_dir) if heldout_dir else run_dir / "critic-report" / "heldout"
    out = Path(out) if out else run_dir / "critic-report" / critic_dir.name
    critic = Critic.from_checkpoint(critic_dir, device)
    policy = FlowMatchingPolicy.from_checkpoint(run_dir, device)
    cfg = critic.config
    obs_keys = tuple(cfg.state_keys) + tuple(cfg.depth_keys)
    depth_shape = tuple(cfg.depth_shape) if cfg.depth_keys else None

    train_path = find_trajectory(run_dir)
    train = load_episodes(train_path, depth_shape=depth_shape)
    first = first_chunk_figures(critic, train, load_behavior_labels(train_path), critic_dir, obs_keys, device)
    held_path = heldout_demos(run_dir, heldout_dir, per_mode, scale, depth=bool(cfg.depth_keys), progress=progress)
    held = heldout_figures(
        critic,
        policy,
        load_episodes(held_path, depth_shape=depth_shape),
        load_behavior_labels(held_path),
        obs_keys,
        device,
    )
    report = CriticReport(
        critic=str(critic_dir),
        iteration=return_iterations(critic_dir)[-1],
        discount=cfg.discount,
        gamma=cfg.gamma,
        heldout=str(heldout_dir),
    )
    from workbench.vocabulary import MODES

    for mode in [m for m in MODES if m in first or m in held]:
        f, h = first.get(mode, {}), held.get(mode, {})
        m = ModeFigures(mode=mode, demos=len(f.get("stds", [])))
        if f.get("targets"):
            m.first_target, m.first_target_plain = float(np.mean(f["targets"])), float(np.mean(f["plain"]))
            m.first_mc_std = float(np.median(f["stds"]))
            m.target_over_std = m.first_target / max(m.first_mc_std, 1e-12)
        if h:
            m.heldout_contexts = len(h["q"])
            m.q_mean, m.spread = float(np.mean(h["q"])), float(np.median(h["spread"]))
            m.mc_std, m.spread_over_std = float(np.median(h["std"])), float(np.median(h["ratio"]))
            m.demo_above_median = float(np.mean(h["demo_above"]))
        report.modes.append(m)
    if rollouts_dir is not None:
        report.rollouts, report.rollouts_dir = rollout_figures(critic, Path(rollouts_dir), device), str(rollouts_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "critic_report.json", report.to_json())
    atomic_write_text(out / "critic_report.md", report.markdown())
    return report


__all__ = [
    "HELDOUT_SEED_OFFSET",
    "CriticReport",
    "ModeFigures",
    "RolloutFigures",
    "rollout_figures",
    "critic_report",
    "first_chunk_figures",
    "heldout_demos",
    "heldout_figures",
]
