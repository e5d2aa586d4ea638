"""Training the critic by in-sample planning (the loop around :mod:`workbench.models.planning`).

Iteration 0 trains Q on the plain discounted returns. Each planning iteration i >= 1 then

1. samples K policy candidates at every distinct next context s_{n+} (once per iteration,
   cached on disk in ``candidates/iter_<i>.npy``, float16, filled batch by batch so a killed
   run continues where it stopped; with ``resample_candidates=False`` iteration 1's cache is
   reused, as SfBC does; a second critic of the same policy, demos and sampling settings
   adopts the first one's finished cache, :func:`adopt_candidates`);
2. computes V_{n+} with the critic of iteration i-1 and the new targets R^(i) (planning.py);
3. writes every sample's target to ``returns/iter_<i>.npz`` (atomically);
4. re-normalises the targets and trains the critic by MSE for ``epochs_per_iteration`` epochs
   with a fresh AdamW (the targets moved), then checkpoints it.

Output folder (``<run>/critic-<aggregation>``)::

    checkpoints/step-<i>/             the critic after iteration i (LATEST names the newest;
                                      ``Critic.from_checkpoint(<this folder>)`` loads it)
    returns/iter_<i>.npz              return targets of iteration i (see :func:`write_returns`)
    candidates/iter_<i>.npy|.json     the candidate cache of the running iteration
    state.json                        config and dataset size, checked on resume
    tb/                               TensorBoard scalars

Resume (``resume=True``) keeps every finished iteration untouched and restarts the unfinished
one from the last checkpoint. Every random draw is seeded by (seed, iteration[, batch]), so a
resumed run produces the same targets and weights as an uninterrupted one (on the same device).
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch.nn import functional as F
from tqdm.auto import tqdm

from workbench.data.episodes import ACTION_DIM, Episode
from workbench.data.samples import SampleIndex, build_sample_index
from workbench.models.checkpoint import latest_checkpoint
from workbench.models.critic.config import CriticConfig
from workbench.models.critic.model import CHECKPOINT_SUBDIR, Critic
from workbench.models.planning import (
    CandidateSampler,
    NextContexts,
    gather_chunks,
    gather_contexts,
    plan_returns,
    planning_iteration,
    planning_levels,
    to_device,
    unique_next_contexts,
)
from workbench.system.atomic import atomic_path, atomic_write_json

STATE_NAME = "state.json"


def output_dir(run_dir: Path | str, aggregation: str) -> Path:
    from workbench.vocabulary import RunPaths

    return RunPaths(run_dir).critic(aggregation)


def returns_path(out_dir: Path | str, iteration: int) -> Path:
    return Path(out_dir) / "returns" / f"iter_{iteration}.npz"


def return_iterations(critic_dir: Path | str) -> list[int]:
    """Iterations with a return file, ascending (an iteration still training already has its targets)."""
    its = []
    for p in (Path(critic_dir) / "returns").glob("iter_*.npz"):
        try:
            its.append(int(p.stem.split("_", 1)[1]))
        except ValueError:
            continue
    return sorted(its)


def checkpoint_root(out_dir: Path | str) -> Path:
    return Path(out_dir) / CHECKPOINT_SUBDIR


# --------------------------------------------------------------------------------------------
# Return files (read by the UI and the return figure)
# --------------------------------------------------------------------------------------------
def write_returns(
    path: Path,
    episodes: Sequence[Episode],
    index: SampleIndex,
    returns: np.ndarray,
    next_value: np.ndarray | None,
    iteration: int,
    config: CriticConfig,
) -> Path:
    """``returns/iter_<i>.npz``: for every episode id ``E``: ``return_E`` (float16, the target of
    each of its samples), ``t_E`` (int32, the samples' decision times) and ``next_value_E``
    (float16 V_{n+}, NaN where none was computed); plus ``episode_ids``, ``iteration``,
    ``aggregation``, ``gamma`` (per control step), ``horizon``, ``context``, ``stride``. Written to a temporary
    file and renamed."""
    path.parent.mkdir(parents=True, exist_ok=True)
    counts = np.bincount(index.episode, minlength=len(episodes))
    bounds = np.cumsum(counts)[:-1]
    v = np.full(len(index), np.nan, np.float32) if next_value is None else next_value
    arrays: dict[str, np.ndarray] = {}
    ids = []
    for e, (t, r, nv) in enumerate(zip(np.split(index.t, bounds), np.split(returns, bounds), np.split(v, bounds))):
        eid = episodes[e].episode_id
        ids.append(eid)
        arrays[f"return_{eid}"] = r.astype(np.float16)
        arrays[f"t_{eid}"] = t.astype(np.int32)
        arrays[f"next_value_{eid}"] = nv.astype(np.float16)
    arrays.update(
        episode_ids=np.asarray(ids, np.int64),
        iteration=np.int64(iteration),
        aggregation=np.str_(config.aggregation),
        gamma=np.float64(config.step_gamma),
        horizon=np.int64(config.horizon),
        context=np.int64(config.context),
        stride=np.int64(config.stride),
    )
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **arrays)
    return path


@dataclass
class EpisodeReturns:
    t: np.ndarray  # (n,) decision times
    returns: np.ndarray  # (n,) float32 targets
    next_value: np.ndarray  # (n,) float32 V_{n+} (NaN where none)


def read_returns(path: Path | str) -> tuple[dict, dict[int, EpisodeReturns]]:
    """``(meta, {episode_id: EpisodeReturns})`` of one ``returns/iter_<i>.npz``."""
    path = Path(path)
    try:
        z = np.load(path)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable returns file ({exc})") from None
    with z:
        meta = {k: z[k].item() for k in ("iteration", "aggregation", "gamma", "horizon", "context", "stride")}
        eps = {
            int(e): EpisodeReturns(
                z[f"t_{e}"].astype(np.int64),
                z[f"return_{e}"].astype(np.float32),
                z[f"next_value_{e}"].astype(np.float32),
            )
            for e in z["episode_ids"]
        }
    return meta, eps


def finished_iterations(out_dir: Path | str) -> list[int]:
    """Finished iterations (return file written and critic checkpointed), ascending. A return
    file beyond the newest checkpoint belongs to an iteration still training."""
    d = Path(out_dir) / "returns"
    if not d.exists():
        return []
    latest = latest_checkpoint(checkpoint_root(out_dir))
    if latest is None:
        return []
    last = int(json.loads((latest / "config.json").read_text())["step"])
    return sorted(i for i in (int(p.stem.split("_")[1]) for p in d.glob("iter_*.npz")) if i <= last)


# --------------------------------------------------------------------------------------------
# Candidates: sampled once per iteration, cached on disk
# --------------------------------------------------------------------------------------------
def _seed(*parts: int) -> int:
    return int(np.random.SeedSequence([int(p) for p in parts]).generate_state(1, np.uint64)[0] >> 1)


@torch.no_grad()
def cached_candidates(
    sampler: CandidateSampler,
    episodes: Sequence[Episode],
    contexts: NextContexts,
    config: CriticConfig,
    obs_keys: Sequence[str],
    cache_dir: Path,
    cache_id: int,
    device: torch.device | str,
    progress: bool = True,
) -> np.ndarray:
    """(U, K, H, 10) float16 candidates at every distinct next context, read from / written to
    ``cache_dir/iter_<cache_id>.npy``; batch b is drawn with a generator seeded by
    (seed, cache_id, b), so a cache continued after a kill equals one made in one go."""
    shape = (len(contexts), config.num_candidates, config.horizon, ACTION_DIM)
    if len(contexts) == 0:
        return np.zeros(shape, np.float16)
    cache_dir.mkdir(parents=True, exist_ok=True)
    data_path, prog_path = cache_dir / f"iter_{cache_id}.npy", cache_dir / f"iter_{cache_id}.json"
    filled = 0
    if data_path.exists() and prog_path.exists():
        prog = json.loads(prog_path.read_text())
        if prog.get("shape") == list(shape) and prog.get("seed") == config.seed:
            filled = int(prog["filled_rows"])
    if filled == 0:
        data = np.lib.format.open_memmap(data_path, mode="w+", dtype=np.float16, shape=shape)
    else:
        data = np.lib.format.open_memmap(data_path, mode="r+")
    bs = config.value_batch_size
    starts = list(range(0, len(contexts), bs))
    gen_device = torch.device(device)
    with tqdm(
        total=len(contexts),
        initial=min(filled, len(contexts)),
        desc=f"candidates iter {cache_id}",
        disable=not progress,
        unit="ctx",
    ) as bar:
        for b, s in enumerate(starts):
            if min(s + bs, len(contexts)) <= filled:
                continue
            sl = slice(s, s + bs)
            obs = to_device(
                gather_contexts(episodes, contexts.episode[sl], contexts.t_end[sl], config.context, obs_keys), device
            )
            gen = torch.Generator(device=gen_device).manual_seed(_seed(config.seed, cache_id, b))
            kwargs = {} if config.flow_steps is None else {"steps": config.flow_steps}
            cand = sampler.sample(obs, config.num_candidates, generator=gen, **kwargs)
            if tuple(cand.shape) != (len(obs[obs_keys[0]]),) + shape[1:]:
                raise ValueError(
                    f"candidate sampler returned {tuple(cand.shape)}, expected "
                    f"(B, {config.num_candidates}, {config.horizon}, {ACTION_DIM})"
                )
            data[sl] = cand.float().cpu().numpy().astype(np.float16)
            data.flush()
            filled = min(s + bs, len(contexts))
            atomic_write_json(prog_path, {"filled_rows": filled, "shape": list(shape), "seed": config.seed})
            bar.update(filled - bar.n)
    return data


#: The config fields that decide iteration 1's candidates (with the policy, its step and the
#: demos): two critics that agree on them sample the same candidates, bit for bit.
CANDIDATE_FIELDS = (
    "context",
    "horizon",
    "stride",
    "gamma",
    "state_keys",
    "depth_keys",
    "depth_shape",
    "num_candidates",
    "flow_steps",
    "value_batch_size",
    "seed",
    "resample_candidates",
)


def adopt_candidates(source_dir: Path, out_dir: Path, config: CriticConfig, episodes: Sequence[Episode]) -> bool:
    """Hard-link (or copy) another critic's finished iteration-1 candidate cache into ``out_dir``
    when it was sampled from the same policy step, demos and :data:`CANDIDATE_FIELDS`, so that a
    second critic (the softmax ablation) does not sample the same K candidates again; False when
    the source does not match, is unfinished, or ``out_dir`` already has a cache."""
    source_dir, out_dir = Path(source_dir), Path(out_dir)
    src_state, cache = source_dir / STATE_NAME, source_dir / "candidates"
    if config.resample_candidates or (out_dir / "candidates" / "iter_1.json").exists() or not src_state.exists():
        return False
    state = json.loads(src_state.read_text())
    old, new = state["config"], config.to_json()
    if any(old.get(k) != new.get(k) for k in CANDIDATE_FIELDS):
        return False
    if any(old.get("extra", {}).get(k) != new.get("extra", {}).get(k) for k in ("policy", "policy_step")):
        return False
    if state.get("episode_ids") != [ep.episode_id for ep in episodes]:
        return False
    try:
        prog = json.loads((cache / "iter_1.json").read_text())
    except (OSError, ValueError):
        return False
    if prog.get("seed") != config.seed or prog.get("filled_rows") != (prog.get("shape") or [None])[0]:
        return False
    (out_dir / "candidates").mkdir(parents=True, exist_ok=True)
    for name in ("iter_1.npy", "iter_1.json"):  # the data first: the json marks the cache as filled
        with atomic_path(out_dir / "candidates" / name) as tmp:
            try:
                os.link(cache / name, tmp)  # a hard link where the cache shares the file system
            except OSError:
                shutil.copyfile(cache / name, tmp)
    return True


# --------------------------------------------------------------------------------------------
# The loop
# --------------------------------------------------------------------------------------------
def _train_epochs(
    critic: Critic,
    episodes: Sequence[Episode],
    index: SampleIndex,
    returns: np.ndarray,
    config: CriticConfig,
    obs_keys: Sequence[str],
    device: torch.device | str,
    iteration: int,
    writer=None,
    progress: bool = True,
) -> float:
    """MSE of the normalised Q onto the normalised targets; returns the last epoch's mean loss."""
    rng = np.random.default_rng(_seed(config.seed, iteration, 1))
    torch.manual_seed(_seed(config.seed, iteration, 2))
    opt = torch.optim.AdamW(critic.parameters(), lr=config.lr, weight_decay=config.weight_decay, foreach=True)
    mean, std = float(critic.return_mean), float(critic.return_std)
    targets = torch.as_tensor((returns - mean) / std, dtype=torch.float32)
    raw_targets = torch.as_tensor(returns, dtype=torch.float32)
    negatives = torch.Generator().manual_seed(_seed(config.seed, iteration, 4))  # the corruptions
    n = len(index)
    steps_per_epoch = max(1, -(-n // config.batch_size))
    critic.train()
    last = float("nan")
    for epoch in range(config.epochs_per_iteration):
        perm = rng.permutation(n)
        total = 0.0
        bar = tqdm(
            range(0, n, config.batch_size),
            desc=f"critic iter {iteration} epoch {epoch + 1}/{config.epochs_per_iteration}",
            disable=not progress,
            leave=False,
        )
        for step, s in enumerate(bar):
            rows = perm[s : s + config.batch_size]
            loss = demo_loss(
                critic, episodes, index, rows, raw_targets[rows], targets[rows], config, obs_keys, device, negatives
            )
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(critic.parameters(), 1.0)
            opt.step()
            loss_value = loss.item()
            total += loss_value * len(rows)
            if writer is not None and step % 10 == 0:
                writer.add_scalar(
                    "critic/loss",
                    loss_value,
                    (iteration * config.epochs_per_iteration + epoch) * steps_per_epoch + step,
                )
        last = total / max(n, 1)
    critic.eval()
    return last


def demo_loss(
    critic: Critic,
    episodes: Sequence[Episode],
    index: SampleIndex,
    rows: np.ndarray,
    returns: torch.Tensor,
    normalised: torch.Tensor,
    config: CriticConfig,
    obs_keys: Sequence[str],
    device: torch.device | str,
    generator: torch.Generator,
) -> torch.Tensor:
    """The critic's loss on the demo samples ``rows`` with their targets ``returns`` (and the same
    ``normalised``): the MSE of Q(s, a_demo), or with ``config.negatives`` that plus a graded
    negative and the pairwise hinge (:func:`_loss_with_negatives`). Planning's epochs and the
    refit on rollouts (workbench/models/critic/refit.py) both train on it."""
    obs = to_device(gather_contexts(episodes, index.episode[rows], index.t[rows], config.context, obs_keys), device)
    acts = torch.as_tensor(gather_chunks(episodes, index.episode[rows], index.t[rows], config.horizon), device=device)[
        :, None
    ]
    if config.negatives:
        return _loss_with_negatives(
            critic,
            obs,
            acts[:, 0],
            returns.to(device),
            float(critic.return_mean),
            float(critic.return_std),
            config,
            generator,
        )
    return F.mse_loss(critic.forward_normalised(obs, acts)[:, 0], normalised.to(device))


def _loss_with_negatives(
    critic: Critic,
    obs: dict[str, torch.Tensor],
    demo: torch.Tensor,
    returns: torch.Tensor,
    mean: float,
    std: float,
    config: CriticConfig,
    generator: torch.Generator,
) -> torch.Tensor:
    """MSE of the demo chunk and of one graded negative onto their targets, plus the pairwise
    hinge that keeps the demo's Q above the negative's by their targets' gap (normalised units;
    workbench/models/critic/negatives.py). One encoding of the context scores both chunks."""
    from workbench.models.critic.negatives import corrupt, graded_targets

    negative = corrupt(demo, config.negatives, generator)
    pred = critic.forward_normalised(obs, torch.stack([demo, negative], 1))
    target = (torch.stack([returns, graded_targets(returns, demo, negative, config.negative_beta)], 1) - mean) / std
    loss = F.mse_loss(pred, target)
    if config.ranking_weight > 0:
        gap = (pred[:, 1] - pred[:, 0]) - (target[:, 1] - target[:, 0])
        loss = loss + config.ranking_weight * F.relu(gap).mean()
    return loss


def _check_resume(
    state: dict, config: CriticConfig, index: SampleIndex, episodes: Sequence[Episode], state_path: Path
) -> None:
    old = state["config"]
    new = config.to_json()
    for key in CriticConfig.TARGET_FIELDS:
        if old.get(key) != new.get(key):
            raise ValueError(
                f"{state_path}: cannot resume, '{key}' was {old.get(key)!r} and is now "
                f"{new.get(key)!r} (use a new run folder or the old value)"
            )
    old_policy, new_policy = old.get("extra", {}).get("policy_step"), new.get("extra", {}).get("policy_step")
    if old_policy != new_policy:
        raise ValueError(
            f"{state_path}: cannot resume, the critic was trained on candidates of the policy at step "
            f"{old_policy} and the policy is now at step {new_policy}"
        )
    ids = [ep.episode_id for ep in episodes]
    if state["num_samples"] != len(index) or state["episode_ids"] != ids:
        raise ValueError(
            f"{state_path}: cannot resume, the demonstrations changed "
            f"({state['num_samples']} samples before, {len(index)} now)"
        )


def train_critic(
    episodes: Sequence[Episode],
    sampler: CandidateSampler | None,
    config: CriticConfig,
    out_dir: Path | str,
    device: torch.device | str = "cpu",
    resume: bool = False,
    progress: bool = True,
) -> Critic:
    """Train a critic with in-sample planning and write the folder described in the module
    docstring. ``sampler`` may be None only for aggregation ``none``."""
    from workbench.system import numeric

    numeric.configure_torch("training")  # a fixed thread count in record mode (workbench/numeric.py)
    out_dir = Path(out_dir)
    episodes = list(episodes)
    if not episodes:
        raise ValueError("train_critic: no episodes")
    if sampler is None and config.aggregation != "none" and config.iterations > 0:
        raise ValueError(f"aggregation {config.aggregation!r} needs a candidate sampler (the policy)")
    obs_keys = tuple(config.state_keys) + tuple(config.depth_keys)
    index = build_sample_index(
        episodes, context=config.context, horizon=config.horizon, stride=config.stride, gamma=config.step_gamma
    )
    levels = planning_levels(index)
    state_path = out_dir / STATE_NAME

    completed = -1
    if state_path.exists():
        if not resume:
            raise FileExistsError(f"{out_dir}: a critic run exists; pass --resume to continue it or remove the folder")
        _check_resume(json.loads(state_path.read_text()), config, index, episodes, state_path)
        if latest_checkpoint(checkpoint_root(out_dir)) is not None:
            critic = Critic.from_checkpoint(checkpoint_root(out_dir), device)
            completed = critic.checkpoint_step  # the checkpoint is written last: it marks a finished iteration
    else:
        out_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_json(
            state_path,
            {"config": config.to_json(), "num_samples": len(index), "episode_ids": [ep.episode_id for ep in episodes]},
        )
    if completed < 0:
        torch.manual_seed(_seed(config.seed, 0, 0))
        critic = Critic(config)
        critic.fit_normalization(episodes, seed=config.seed)
        critic = critic.to(device).eval()
    critic.config = config  # the (possibly longer) iteration count of this call

    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(out_dir / "tb"))
    contexts = unique_next_contexts(index) if config.aggregation != "none" else None
    plain = plan_returns(index, config.step_gamma, None, levels)
    try:
        for it in range(completed + 1, config.iterations + 1):
            if it == 0 or config.aggregation == "none":
                returns, next_value = plain, None
            else:
                cache_id = it if config.resample_candidates else 1
                cands = cached_candidates(
                    sampler, episodes, contexts, config, obs_keys, out_dir / "candidates", cache_id, device, progress
                )
                critic.eval()
                torch.manual_seed(_seed(config.seed, it, 3))  # the MC-dropout masks
                returns, next_value = planning_iteration(
                    critic, episodes, index, contexts, cands, obs_keys, device, levels
                )
            write_returns(returns_path(out_dir, it), episodes, index, returns, next_value, it, config)
            critic.set_return_stats(float(returns.mean()), max(float(returns.std()), config.return_std_floor))
            loss = _train_epochs(critic, episodes, index, returns, config, obs_keys, device, it, writer, progress)
            writer.add_scalar("returns/mean", float(returns.mean()), it)
            writer.add_scalar("returns/nonzero_fraction", float((returns > 0).mean()), it)
            writer.add_scalar("critic/epoch_loss", loss, it)
            if next_value is not None:
                writer.add_scalar("planning/next_value_mean", float(np.nanmean(next_value)), it)
                writer.add_scalar("planning/gain_over_plain", float((returns - plain).mean()), it)
            critic.save(checkpoint_root(out_dir), it, {"iteration": it, "epoch_loss": loss})
            _drop_stale_candidates(out_dir / "candidates", keep=(it + 1 if config.resample_candidates else 1))
        writer.flush()
    finally:
        writer.close()
    return critic


def _drop_stale_candidates(cache_dir: Path, keep: int) -> None:
    """Candidate caches are only needed by the iteration that is running (disk: U*K*H*10*2 bytes each)."""
    if not cache_dir.exists():
        return
    for p in cache_dir.glob("iter_*"):
        if p.stem.split("_")[1] != str(keep):
            p.unlink()
    if not any(cache_dir.iterdir()):
        shutil.rmtree(cache_dir)
