"""The agent's own rollouts, recorded for the critic: decisions, candidates, executed chunk, outcome.

Why: trained on successful demonstrations alone, the critic has never seen a chunk that fails, so
its ranking of one mode's K samples is extrapolation (docs/findings.md, "Critic report"; its
overrides at the place released the object off target). Here the current agent (the run's policy
and critic) runs in the training layouts, in the six sub-task envs and the three task envs, never
on evaluation seeds, and every decision is written down with what followed it, so that the critic
can be refit on real outcomes (:mod:`workbench.models.critic.refit`) while the policy stays frozen.

Exploration: at each decision the agent samples K candidates and scores them with the critic;
with probability ``explore`` it executes the critic's argmax, otherwise candidate 0 (the policy's
own sample, what ``single`` executes). The K samples are i.i.d. draws of the policy, so a
uniform pick would add nothing over candidate 0; the critic's argmax is what an override executes,
so its real outcomes are what the critic must learn (the chunks it overrates, V-GPS's "exploited"
actions).

Layout (``<run>/rollouts/``)::

    manifest.json                       the policy and critic the rollouts come from, the settings
    episodes/<env>_ep<j>.npz            one finished episode (temp file + rename: a kill loses only
                                        the episodes in flight, a resume duplicates none)

An episode file holds, for its D decisions: ``t`` (D,) decision step, ``chosen`` (D,) executed
candidate, ``critic_pick`` (D,) the critic's argmax, ``explored`` (D,) whether the argmax was
executed by the exploration coin, ``scores`` (D, K) the critic's deterministic Q,
``candidates`` (D, K, H, 10) float16, ``ctx__<key>`` (D, C, ...) the context of the critic's keys
(depth float16); for a successful sub-task that carries no task reward (every mode but place) the
terminal context ``terminal__<key>`` (C, ...) and ``terminal_value`` (the critic's
uncertainty-weighted V over K policy candidates there, the bootstrap of the Monte-Carlo return);
and ``record``: the episode record as JSON (:class:`~workbench.runners.rollout.EpisodeRecord`
plus ``env``, ``rewarded``, ``release_error``: the object's xy distance to the target at the end,
``branched_decisions``). With ``branch_decisions`` > 0, an episode of a rewarded env also holds
its B branched release decisions (:mod:`workbench.runners.branches`): ``branch__t`` (B,),
``branch__candidates`` (B, K, H, 10) float16, ``branch__ctx__<key>`` (B, C, ...),
``branch__success``, ``branch__steps`` and ``branch__release_xy`` (B, K, R): each candidate's R
continuations (the last one privileged, for the critic report only).

Seeds: episode ``j`` of env number ``i`` (in :data:`ROLLOUT_ENVS` order) has episode seed
``ROLLOUT_EPISODE_SEED_START + i * SEED_BLOCK + j`` and layout ``j % num_layouts`` (the run's
training layouts); the block starts at 300,000,000, above the evaluation (100,000,000) and the
development (200,000,000) blocks.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import time
import zipfile
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from workbench.presets import MODE_MAX_STEPS, NUM_CANDIDATES, ROLLOUT_ENVS, ROLLOUT_PRESETS, STEP_LIMITS
from workbench.runners.agent import ChunkAgent
from workbench.runners.branches import BranchConfig, ReleaseWindow, run_branches
from workbench.runners.rollout import AgentActor, run_episode
from workbench.system.atomic import atomic_path
from workbench.vocabulary import MODES, SEED_BLOCK, TASKS

#: Where the rollouts' episode seeds start (disjoint from demos, evaluation and development blocks).
ROLLOUT_EPISODE_SEED_START = 300_000_000
#: The sub-task whose success is the task reward (the others bootstrap at their end).
REWARDED_MODES = ("place",)


@dataclass
class RolloutConfig:
    """What a rollout collection runs (all of it must match for a resume)."""

    envs: tuple[str, ...] = ROLLOUT_ENVS
    episodes: int = 24
    """Episodes per env."""
    explore: float = 0.5
    """Probability that a decision executes the critic's argmax instead of the policy's own sample."""
    num_candidates: int = NUM_CANDIDATES
    episode_seed_start: int = ROLLOUT_EPISODE_SEED_START
    num_layouts: int = 47
    """Training layouts the episodes cycle through (the run's, when it says)."""
    max_steps: int | None = None
    """Step limit of every episode; None: a mode's sub-task limit, a task's table limit."""
    seed: int = 0
    """Seeds the agent's noise and the exploration coin (with the episode)."""
    branch_decisions: int = 0
    """Release decisions an episode of a rewarded env (a task, or place) branched from: each of
    their K candidates run from the saved state (:mod:`workbench.runners.branches`; 0: none)."""
    branch_steps: int = 200
    """Steps a branch runs at most."""
    branch_repeats: int = 1
    """Continuations a branched candidate, each with its own noise seed."""

    def __post_init__(self) -> None:
        BranchConfig(self.branch_decisions, self.branch_steps, self.branch_repeats)  # checks them
        self.envs = tuple(self.envs)
        unknown = [e for e in self.envs if e not in ROLLOUT_ENVS]
        if unknown or not self.envs:
            raise ValueError(f"rollout envs must be some of {ROLLOUT_ENVS}, got {list(self.envs)}")
        if self.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {self.episodes}")
        if not 0.0 <= self.explore <= 1.0:
            raise ValueError(f"--explore must be in [0, 1], got {self.explore}")
        if self.num_candidates < 2:
            raise ValueError(f"--num-candidates must be >= 2 (the critic picks among them), got {self.num_candidates}")

    @property
    def branching(self) -> BranchConfig:
        return BranchConfig(self.branch_decisions, self.branch_steps, self.branch_repeats)

    def steps_for(self, env: str) -> int:
        if self.max_steps is not None:
            return int(self.max_steps)
        return MODE_MAX_STEPS if env in MODES else STEP_LIMITS[env]

    def episode(self, env: str, j: int) -> tuple[int, int]:
        """(layout_seed, episode_seed) of episode ``j`` of ``env``."""
        return j % self.num_layouts, self.episode_seed_start + ROLLOUT_ENVS.index(env) * SEED_BLOCK + j


def preset_config(run_dir: Path | str, scale: str, **overrides) -> RolloutConfig:
    """``scale``'s preset (:data:`ROLLOUT_PRESETS`) in the run's training layouts, with ``overrides``
    (RolloutConfig fields; None keeps the preset's value)."""
    from workbench.runners.evaluation import layouts_of_run

    values = {**ROLLOUT_PRESETS[scale], "num_layouts": layouts_of_run(run_dir) or 1}
    values.update({k: v for k, v in overrides.items() if v is not None})
    return RolloutConfig(**values)


def rollouts_dir(run_dir: Path | str) -> Path:
    return Path(run_dir) / "rollouts"


def episode_file(out_dir: Path, env: str, j: int) -> Path:
    return Path(out_dir) / "episodes" / f"{env}_ep{j:04d}.npz"


def _file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def model_identity(root: Path) -> dict:
    """``{"checkpoint": <step folder>, "step": n, "digest": sha256 of its weights}`` of the newest
    checkpoint under ``root`` (a policy or critic folder)."""
    from workbench.models.checkpoint import resolve_checkpoint

    ckpt = resolve_checkpoint(root, "checkpoints")
    weights = ckpt / "model.safetensors"
    if not weights.is_file():
        raise FileNotFoundError(f"{weights}: no weights")
    step = json.loads((ckpt / "config.json").read_text()).get("step")
    return {"checkpoint": str(ckpt), "step": step, "digest": _file_digest(weights)}


def check_same_policy(out_dir: Path, run_dir: Path) -> dict:
    """The manifest of ``out_dir``; a one-line error naming both checkpoints when its rollouts
    come from another policy than the run's current one."""
    manifest_path = Path(out_dir) / "manifest.json"
    try:
        manifest = json.loads(manifest_path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{manifest_path}: not a readable rollout manifest ({exc})") from None
    current = model_identity(Path(run_dir) / "policy")
    old = manifest.get("policy", {})
    if old.get("digest") != current["digest"]:
        raise ValueError(
            f"{manifest_path}: the rollouts come from the policy {old.get('checkpoint')} (weights "
            f"{old.get('digest')}), the run's policy is now {current['checkpoint']} (weights "
            f"{current['digest']}); record them again in a new folder"
        )
    return manifest


class ExploringActor(AgentActor):
    """The chunk agent with the exploration coin of the module docstring, recording every decision."""

    def __init__(
        self,
        agent: ChunkAgent,
        explore: float,
        keys: Sequence[str],
        rewarded: bool,
        mc_passes: int = 8,
        branch_decisions: int = 0,
    ):
        super().__init__(agent, name="rollout")
        self.explore, self.keys, self.rewarded, self.mc_passes = float(explore), tuple(keys), rewarded, mc_passes
        self.branch_decisions = int(branch_decisions) if rewarded else 0
        self.coin = np.random.default_rng(0)
        self.decisions: list[dict] = []
        self.window = ReleaseWindow(self.branch_decisions)

    def reset(self, env, obs, seed):
        super().reset(env, obs, seed)
        self.coin = np.random.default_rng([int(seed), 7])
        self.decisions = []
        self.window = ReleaseWindow(self.branch_decisions)

    def act(self, env, obs):
        a = self.agent
        a.observe(obs)
        if a.actions_left == 0:
            decision = a.decide()  # K candidates, the critic's argmax as ``chosen``
            pick = decision.chosen
            explored = bool(self.coin.random() < self.explore)
            if not explored:
                decision = replace(decision, chosen=0)
            self.window.offer(env, a, decision)
            a.queue(decision)
            self.decisions.append(
                {
                    "t": a.step,
                    "chosen": decision.chosen,
                    "critic_pick": pick,
                    "explored": explored,
                    "scores": decision.scores,
                    "candidates": decision.candidates,
                    "context": {k: decision.context[k] for k in self.keys},
                }
            )
        return a.pop_action()

    @torch.no_grad()
    def terminal(self, env) -> tuple[dict[str, np.ndarray], float]:
        """The context at the episode's end (C copies of the final observation, the padding of an
        episode start) and the critic's uncertainty-weighted V over K policy candidates there."""
        from workbench.models.planning import aggregate_value
        from workbench.obs_spec import obs_to_numpy
        from workbench.runners.rollout import set_depth_rendering

        a = self.agent
        if "depth" in str(getattr(env.unwrapped, "obs_mode", "")):
            set_depth_rendering(env, True)
        last = obs_to_numpy(env.unwrapped.get_obs())
        context = {k: np.stack([last[k]] * a.context) for k in last}
        obs = a._torch_context(context)
        candidates = a.policy.sample(obs, num_samples=a.num_candidates, generator=a.generator)
        torch.manual_seed(int(torch.randint(2**62, (1,), generator=a.generator)))
        q, q_mc = a.critic.scores(obs, candidates, passes=self.mc_passes)
        value = float(aggregate_value(q, q_mc, "uncertainty", variance_eps=a.critic.config.variance_eps)[0])
        return {k: context[k] for k in self.keys}, value


def _pack(actor: ExploringActor, record: dict, terminal: tuple | None) -> dict[str, np.ndarray]:
    d = actor.decisions
    arrays = {
        "t": np.array([x["t"] for x in d], np.int32),
        "chosen": np.array([x["chosen"] for x in d], np.int16),
        "critic_pick": np.array([x["critic_pick"] for x in d], np.int16),
        "explored": np.array([x["explored"] for x in d], bool),
        "scores": np.stack([x["scores"] for x in d]).astype(np.float32),
        "candidates": np.stack([x["candidates"] for x in d]).astype(np.float16),
        "record": np.str_(json.dumps(record)),
    }
    for k in actor.keys:
        v = np.stack([x["context"][k] for x in d])
        arrays[f"ctx__{k}"] = v.astype(np.float16 if v.ndim >= 4 else np.float32)
    if terminal is not None:
        context, value = terminal
        for k, v in context.items():
            arrays[f"terminal__{k}"] = v.astype(np.float16 if v.ndim >= 3 else np.float32)
        arrays["terminal_value"] = np.float32(value)
    return arrays


def write_episode(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """One episode file, written to a temporary name and renamed."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **arrays)


def read_episode(path: Path, keys: Sequence[str] | None = None) -> dict | None:
    """The arrays of a finished episode file (``keys`` of them and ``record``; all by default),
    ``record`` parsed; None when unreadable. An npz reads only the members asked for."""

    try:
        with np.load(path) as z:
            out = {k: z[k] for k in (z.files if keys is None else (*keys, "record"))}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile):
        return None
    out["record"] = json.loads(str(out["record"]))
    return out


def release_error(env) -> float | None:
    """Metres (xy) between the object and the target at the episode's end, None while it is held."""
    u = env.unwrapped
    return None if u.is_holding() else round(u.object_to_target_xy(), 4)


def _run_share(job) -> int:
    """Episodes ``js`` of one env, in this process (a pool worker or the caller)."""
    from workbench.runners.actors import load_critic, load_policy
    from workbench.scenes.make import make_env
    from workbench.system import numeric

    run_dir, out_dir, config, env_name, js, device = job
    numeric.configure_torch("episode", 1)
    todo = [j for j in js if read_episode(episode_file(out_dir, env_name, j)) is None]
    if not todo:
        return 0
    policy, critic = load_policy(run_dir, device), load_critic(run_dir, "uncertainty", device)
    agent = ChunkAgent(
        policy,
        critic,
        selector="uncertainty",
        num_candidates=config.num_candidates,
        device=device,
        pessimism=0.0,
        seed=config.seed,
    )
    keys = tuple(critic.config.state_keys) + tuple(critic.config.depth_keys)
    actor = ExploringActor(
        agent,
        config.explore,
        keys,
        rewarded=env_name in TASKS + REWARDED_MODES,
        mc_passes=critic.config.mc_passes,
        branch_decisions=config.branch_decisions,
    )
    env = make_env(
        env_name,
        layout_seed=config.episode(env_name, todo[0])[0],
        obs_mode="depth" if critic.config.depth_keys or policy.config.depth_keys else "state_dict",
        depth_resolution=int(policy.config.depth_shape[0]),
    )
    try:
        for j in todo:
            layout, episode_seed = config.episode(env_name, j)
            rec = run_episode(
                env,
                actor,
                task=env_name,
                method="rollout",
                seed=config.seed,
                episode_index=j,
                layout_seed=layout,
                episode_seed=episode_seed,
                max_steps=config.steps_for(env_name),
            )
            terminal = actor.terminal(env) if rec.success and not actor.rewarded else None
            record = {
                **rec.to_json(),
                "env": env_name,
                "rewarded": bool(rec.success and actor.rewarded),
                "release_error": release_error(env),
                "branched_decisions": len(actor.window.snaps),
            }
            arrays = _pack(actor, record, terminal)
            # after the record: the branches leave the env wherever their last one ended
            arrays.update(run_branches(env, policy, actor.window, config.branching, keys, seed=episode_seed))
            write_episode(episode_file(out_dir, env_name, j), arrays)
    finally:
        env.close()
    return len(todo)


def collect_rollouts(
    run_dir: Path | str,
    config: RolloutConfig,
    out_dir: Path | str | None = None,
    device: str = "cpu",
    workers: int = 1,
    resume: bool = False,
    progress: bool = True,
) -> dict:
    """Run (or resume) the rollouts of ``config`` with the run's current policy and critic into
    ``out_dir`` (default ``<run>/rollouts``); returns the summary written to ``summary.json``."""

    from tqdm.auto import tqdm

    from workbench.system import threads
    from workbench.system.atomic import atomic_write_json

    run_dir = Path(run_dir)
    out_dir = Path(out_dir) if out_dir is not None else rollouts_dir(run_dir)
    manifest_path = out_dir / "manifest.json"
    manifest = {
        "config": asdict(config),
        "policy": model_identity(run_dir / "policy"),
        "critic": model_identity(run_dir / "critic-uncertainty"),
    }
    if manifest_path.exists():
        if not resume:
            raise FileExistsError(f"{out_dir}: rollouts exist; pass --resume to continue them or use another --out")
        old = check_same_policy(out_dir, run_dir)
        # rollouts recorded before branching existed carry no branch settings: they had none
        before = {f.name: f.default for f in fields(RolloutConfig) if f.name.startswith("branch_")}
        old_config = {**before, **old.get("config", {})}
        if old_config != json.loads(json.dumps(manifest["config"])) or old.get("critic") != manifest["critic"]:
            raise ValueError(
                f"{manifest_path}: cannot resume, the rollout settings or the critic changed "
                "(use a new --out or the old settings)"
            )
    else:
        atomic_write_json(manifest_path, manifest)
    for stale in (out_dir / "episodes").glob("*.tmp*"):  # an episode a kill caught mid-write
        stale.unlink()
    t0 = time.time()
    todo: dict[str, list[int]] = {}
    for env in config.envs:
        todo[env] = [j for j in range(config.episodes) if read_episode(episode_file(out_dir, env, j)) is None]
    # a share is a few episodes of one env: an env is built once a share (its scene costs seconds)
    shares = [
        (run_dir, out_dir, config, env, js[i : i + 4], device) for env, js in todo.items() for i in range(0, len(js), 4)
    ]
    total = len(config.envs) * config.episodes
    with tqdm(
        total=total,
        initial=total - sum(map(len, todo.values())),
        desc="rollouts",
        unit="ep",
        disable=not progress,
        dynamic_ncols=True,
    ) as bar:
        n_workers = threads.workers(workers)
        if n_workers > 1 and len(shares) > 1:
            with mp.get_context("spawn").Pool(min(n_workers, len(shares)), initializer=threads.apply_in_worker) as pool:
                for n in pool.imap_unordered(_run_share, shares):
                    bar.update(n)
        else:
            for share in shares:
                bar.update(_run_share(share))
    summary = summarize(out_dir)
    summary["wall_s_this_call"] = round(time.time() - t0, 1)
    atomic_write_json(out_dir / "summary.json", summary)
    return summary


@dataclass
class RolloutEpisode:
    env: str
    success: bool
    rewarded: bool
    steps: int
    wall_s: float
    arrays: dict = field(repr=False, default_factory=dict)


def read_rollouts(out_dir: Path | str, keys: Sequence[str] | None = None) -> list[RolloutEpisode]:
    """Every finished episode under ``out_dir`` (sorted by file name), with the arrays ``keys``
    (all by default; ``()``: the records only)."""
    eps = []
    for path in sorted((Path(out_dir) / "episodes").glob("*.npz")):
        d = read_episode(path, keys)
        if d is None:
            continue
        r = d["record"]
        eps.append(
            RolloutEpisode(
                env=r["env"],
                success=bool(r["success"]),
                rewarded=bool(r["rewarded"]),
                steps=int(r["steps"]),
                wall_s=float(r["wall_s"]),
                arrays=d,
            )
        )
    return eps


def summarize(out_dir: Path | str) -> dict:
    """Per env: episodes, successes, decisions, executed overrides (the critic's pick executed and
    not candidate 0), branched release decisions and the episodes' compute (branches not counted)."""
    per_env: dict[str, dict] = {}
    for ep in read_rollouts(out_dir, keys=("t", "chosen")):
        s = per_env.setdefault(
            ep.env,
            {"episodes": 0, "successes": 0, "decisions": 0, "overrides": 0, "branched": 0, "wall_s": 0.0},
        )
        a = ep.arrays
        s["branched"] += int(a["record"].get("branched_decisions", 0))
        s["episodes"] += 1
        s["successes"] += int(ep.success)
        s["decisions"] += int(len(a["t"]))
        s["overrides"] += int(np.sum(a["chosen"] != 0))
        s["wall_s"] = round(s["wall_s"] + ep.wall_s, 1)
    return {
        "per_env": per_env,
        "episodes": sum(s["episodes"] for s in per_env.values()),
        "decisions": sum(s["decisions"] for s in per_env.values()),
        "episodes_wall_s": round(sum(s["wall_s"] for s in per_env.values()), 1),
    }


__all__ = [
    "ExploringActor",
    "REWARDED_MODES",
    "ROLLOUT_EPISODE_SEED_START",
    "RolloutConfig",
    "RolloutEpisode",
    "check_same_policy",
    "collect_rollouts",
    "episode_file",
    "model_identity",
    "preset_config",
    "read_episode",
    "read_rollouts",
    "rollouts_dir",
    "summarize",
    "write_episode",
]
