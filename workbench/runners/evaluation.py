"""Evaluation: the seeds x episodes loop, per-episode records, resume, aggregation, results.json.

Episodes (the same for every method, so methods are compared on identical starts):

* episode ``j`` of an evaluation (``j = 0 .. episodes-1``) uses episode seed
  ``episode_seed_start + j`` (default :data:`EVAL_EPISODE_SEED_START`, far from the seeds the
  demonstrations are collected with) and layout seed ``j % num_layouts`` (the training layouts:
  held-out object/robot placements in the training scenes, as in the paper), or with
  ``unseen_layouts`` layout seed ``UNSEEN_LAYOUT_START + j`` (a house never trained on);
* every seed ``s`` in ``seeds`` runs all episodes; the seed drives the actor's randomness
  (the policy's noise, the random pick). An actor that is deterministic (``stochastic=False``,
  e.g. the Skill Transformer's deterministic head) would repeat itself exactly, so it runs
  once and its records are copied to the other seeds (marked ``copied_from_seed``).

Resume: every finished episode is written at once to
``<run>/eval/<name>/episodes/seed<s>_ep<j>.json`` (temp file + rename); a rerun skips them.
``<name>`` encodes task, method, targets, split, step limit and first episode seed, so
different settings never share records.

results.json (``SCHEMA``)::

    schema, task, method, scale, run_dir, eval_dir, num_targets, unseen_layouts, max_steps,
    episode_seed_start, num_layouts, seeds [..], episodes_per_seed,
    success_rate_mean, success_rate_std        % over seeds (std: sample std, ddof=1; 0 for 1 seed)
    per_seed: [{seed, success_rate, episodes, targets_rate [k=1..n]}]
    targets_rate_mean, targets_rate_std        % completing up to target k (k = 1..num_targets)
    mean_steps, failure_reasons {reason: count}, actor {...}
    wall_s                                     seconds of this invocation (0 when every record existed)
    episodes_wall_s                            sum of the episodes' own wall_s (compute, over resumes)
    episodes: [per-episode records: task, method, seed, episode_index, layout_seed, episode_seed,
               num_targets, max_steps, steps, success, targets_done, failure_reason, wall_s,
               rendered_steps, actor, video]
"""

from __future__ import annotations

import json
import multiprocessing as mp
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from workbench.presets import NUM_CANDIDATES
from workbench.runners.rollout import DEFAULT_MAX_STEPS, run_episode
from workbench.system.atomic import atomic_write_json
from workbench.vocabulary import EVAL_EPISODE_SEED_START, METHODS, MODES, TASKS, RunPaths

SCHEMA = "workbench.eval/1"
#: Training layouts cycled through by the evaluation episodes when the run does not say.
DEFAULT_NUM_LAYOUTS = 4
# The tasks, the behaviour modes (evaluated in their sub-task envs from that sub-task's start
# distribution), the methods and the first eval episode seed: workbench.vocabulary.
RESULT_KEYS = (
    "schema",
    "task",
    "method",
    "scale",
    "seeds",
    "episodes_per_seed",
    "success_rate_mean",
    "success_rate_std",
    "per_seed",
    "episodes",
)


@dataclass
class EvalSpec:
    """Which episodes an evaluation runs (everything that must match for records to be reused)."""

    task: str
    method: str
    seeds: Sequence[int] = (0, 1, 2)
    episodes: int = 10
    num_targets: int = 1
    episode_seed_start: int = EVAL_EPISODE_SEED_START
    unseen_layouts: bool = False
    num_layouts: int = DEFAULT_NUM_LAYOUTS
    max_steps: int = DEFAULT_MAX_STEPS
    scale: str = "cpu"
    label: str | None = None  # overrides the method part of the folder name (e.g. task-specific agents)
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.task not in TASKS + MODES:
            raise ValueError(f"EvalSpec.task must be one of {TASKS + MODES}, got {self.task!r}")
        if self.method not in METHODS:
            raise ValueError(f"EvalSpec.method must be one of {METHODS}, got {self.method!r}")
        if self.episodes < 1:
            raise ValueError(f"EvalSpec.episodes must be >= 1, got {self.episodes}")
        if len(self.seeds) < 1:
            raise ValueError("EvalSpec.seeds must be >= 1")
        if not 1 <= self.num_targets <= 5:
            raise ValueError(f"EvalSpec.num_targets must be in 1..5, got {self.num_targets}")
        if self.max_steps < 1:
            raise ValueError(f"EvalSpec.max_steps must be >= 1, got {self.max_steps}")
        if self.num_layouts < 1:
            raise ValueError(f"EvalSpec.num_layouts must be >= 1, got {self.num_layouts}")
        if self.episode_seed_start < 0:
            raise ValueError(f"EvalSpec.episode_seed_start must be >= 0, got {self.episode_seed_start}")
        self.seeds = [int(s) for s in self.seeds]

    @property
    def name(self) -> str:
        split = "unseen" if self.unseen_layouts else "seen"
        return (
            f"{self.task}_{self.label or self.method}_t{self.num_targets}_{split}_max{self.max_steps}"
            f"_s{self.episode_seed_start}"
        )

    def episode(self, j: int) -> tuple[int, int]:
        """(layout_seed, episode_seed) of episode ``j``."""
        from workbench.scenes.layout import UNSEEN_LAYOUT_START

        layout = UNSEEN_LAYOUT_START + j if self.unseen_layouts else j % self.num_layouts
        return int(layout), int(self.episode_seed_start + j)


def episode_path(eval_dir: Path, seed: int, j: int) -> Path:
    return Path(eval_dir) / "episodes" / f"seed{seed}_ep{j:04d}.json"


def read_record(path: Path) -> dict | None:
    """A finished episode record, or None when absent or unreadable (a kill mid-write leaves
    only a temp file, but be lenient with anything else too: it is re-run)."""
    try:
        d = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) and "success" in d else None


def layouts_of_run(run_dir: Path | str) -> int | None:
    """How many training layouts the run's demonstrations used, from the trajectory json
    (``env_info.layout_seeds`` or ``env_info.num_layouts``), or None when it does not say."""
    demos = RunPaths(run_dir).demos
    record = demos / "episode_seeds.json"  # written by workbench.data.collect
    if record.exists():
        try:
            layouts = json.loads(record.read_text()).get("train_layouts")
            if layouts:
                return max(int(x) for x in layouts) + 1
        except (OSError, ValueError):
            pass
    for js in sorted(demos.glob("trajectory.*.json")) if demos.exists() else []:
        try:
            info = json.loads(js.read_text()).get("env_info", {}) or {}
        except (OSError, ValueError):
            continue
        for key, fn in (("layout_seeds", len), ("num_layouts", int)):
            if key in info:
                try:
                    return max(1, fn(info[key]))
                except (TypeError, ValueError):
                    pass
        kwargs = info.get("env_kwargs", {}) or {}
        if "layout_seeds" in kwargs:
            return max(1, len(kwargs["layout_seeds"]))
    return None


# ------------------------------------------------------------------------------------------ aggregation
def _std(x: Sequence[float]) -> float:
    return float(np.std(x, ddof=1)) if len(x) > 1 else 0.0


def aggregate(spec: EvalSpec, records: list[dict]) -> dict:
    """The summary numbers of results.json from the per-episode records (all seeds)."""
    per_seed = []
    for s in spec.seeds:
        rs = [r for r in records if r["seed"] == s]
        if not rs:
            continue
        done = np.array([r["targets_done"] for r in rs])
        per_seed.append(
            {
                "seed": s,
                "episodes": len(rs),
                "success_rate": 100.0 * float(np.mean([bool(r["success"]) for r in rs])),
                "targets_rate": [100.0 * float(np.mean(done >= k)) for k in range(1, spec.num_targets + 1)],
            }
        )
    rates = [p["success_rate"] for p in per_seed]
    tr = np.array([p["targets_rate"] for p in per_seed]) if per_seed else np.zeros((0, spec.num_targets))
    reasons: dict[str, int] = {}
    for r in records:
        if r.get("failure_reason"):
            key = re.sub(r"^step limit \d+: ", "", r["failure_reason"])
            reasons[key] = reasons.get(key, 0) + 1
    return {
        "success_rate_mean": float(np.mean(rates)) if rates else float("nan"),
        "success_rate_std": _std(rates),
        "per_seed": per_seed,
        "targets_rate_mean": [float(x) for x in tr.mean(0)] if len(tr) else [],
        "targets_rate_std": [_std(tr[:, k]) for k in range(tr.shape[1])] if len(tr) else [],
        "mean_steps": float(np.mean([r["steps"] for r in records])) if records else float("nan"),
        "failure_reasons": dict(sorted(reasons.items(), key=lambda kv: -kv[1])),
    }


def validate_results(d: dict) -> None:
    """One-line ValueError naming the first missing or ill-typed key of a results dict."""
    for k in RESULT_KEYS:
        if k not in d:
            raise ValueError(f"results: key '{k}' missing")
    if d["schema"] != SCHEMA:
        raise ValueError(f"results: schema {d['schema']!r}, expected {SCHEMA!r}")
    for k in ("success_rate_mean", "success_rate_std"):
        if not isinstance(d[k], (int, float)) or not (0.0 <= d[k] <= 100.0 or np.isnan(d[k])):
            raise ValueError(f"results: '{k}' must be a percentage, got {d[k]!r}")
    for r in d["episodes"]:
        for k in ("seed", "episode_index", "steps", "success", "targets_done", "failure_reason"):
            if k not in r:
                raise ValueError(f"results: episode record key '{k}' missing")


# ------------------------------------------------------------------------------------------ loop
def evaluate(
    spec: EvalSpec,
    make_actor: Callable,
    make_env: Callable,
    eval_dir: Path,
    out: Path | None = None,
    video: bool = False,
    progress: bool = True,
    run_dir: Path | str | None = None,
    actor_info: dict | None = None,
    env=None,
    only: Sequence[tuple[int, int]] | None = None,
    started: float | None = None,
) -> dict | None:
    """Run (or resume) an evaluation and write results.json.

    ``make_actor()`` -> actor (created once, reset per episode); ``make_env(actor, video)`` -> env
    (created lazily, once, only when some episode still has to run, and closed at the end), or
    ``env``: an env to reuse (left open). Returns the results dict. ``only``: run just these
    (seed, episode index) pairs and return None (a worker's share; the caller aggregates).
    ``started``: when this invocation began (``time.time()``; default now), for ``wall_s`` when
    worker processes ran the episodes before this call."""
    from tqdm.auto import tqdm

    eval_dir = Path(eval_dir)
    t0 = time.time() if started is None else started
    todo = [
        (s, j) for s in spec.seeds for j in range(spec.episodes) if read_record(episode_path(eval_dir, s, j)) is None
    ]
    if only is not None:
        wanted = set(map(tuple, only))
        todo = [p for p in todo if p in wanted]
    # the models load before anything is written: a run without them (or with a broken
    # checkpoint) is a one-line error that leaves no eval folder behind
    actor, own_env = (make_actor() if todo else None), env is None
    actor_info = _with_fingerprint(actor_info or {}, actor, eval_dir)
    atomic_write_json(
        eval_dir / "spec.json",
        {
            "name": spec.name,
            "task": spec.task,
            "method": spec.method,
            "seeds": spec.seeds,
            "episodes": spec.episodes,
            "num_targets": spec.num_targets,
            "max_steps": spec.max_steps,
            "episode_seed_start": spec.episode_seed_start,
            "unseen_layouts": spec.unseen_layouts,
            "num_layouts": spec.num_layouts,
            "actor": actor_info or {},
            **spec.extra,
        },
    )
    bar = tqdm(
        total=len(spec.seeds) * spec.episodes,
        initial=len(spec.seeds) * spec.episodes - len(todo),
        desc=spec.name,
        disable=not progress,
        unit="ep",
        dynamic_ncols=True,
    )
    wins = 0
    try:
        for s, j in todo:
            path = episode_path(eval_dir, s, j)
            if read_record(path) is not None:  # written as a copy meanwhile
                bar.update(1)
                continue
            if not actor.stochastic and s != spec.seeds[0]:
                src = read_record(episode_path(eval_dir, spec.seeds[0], j))
                if src is not None:
                    atomic_write_json(path, {**src, "seed": s, "copied_from_seed": spec.seeds[0]})
                    bar.update(1)
                    continue
            if env is None:
                env = make_env(actor, video)
            layout_seed, episode_seed = spec.episode(j)
            rec = run_episode(
                env,
                actor,
                task=spec.task,
                method=spec.method,
                seed=s,
                episode_index=j,
                layout_seed=layout_seed,
                episode_seed=episode_seed,
                num_targets=spec.num_targets,
                max_steps=spec.max_steps,
                video_path=eval_dir / "videos" / f"seed{s}_ep{j:04d}.mp4" if video else None,
            )
            atomic_write_json(path, rec.to_json())
            wins += int(rec.success)
            bar.update(1)
            bar.set_postfix(success=f"{wins}", steps=rec.steps)
    finally:
        bar.close()
        if own_env and env is not None:
            env.close()
    if only is not None:
        return None
    records = [read_record(episode_path(eval_dir, s, j)) for s in spec.seeds for j in range(spec.episodes)]
    missing = [
        episode_path(eval_dir, s, j)
        for (s, j), r in zip([(s, j) for s in spec.seeds for j in range(spec.episodes)], records)
        if r is None
    ]
    if missing:
        raise RuntimeError(f"{missing[0]}: record missing after the evaluation loop")
    results = {
        "schema": SCHEMA,
        "task": spec.task,
        "method": spec.method,
        "label": spec.label or spec.method,
        "scale": spec.scale,
        "run_dir": str(run_dir) if run_dir is not None else None,
        "eval_dir": str(eval_dir),
        "num_targets": spec.num_targets,
        "unseen_layouts": spec.unseen_layouts,
        "max_steps": spec.max_steps,
        "episode_seed_start": spec.episode_seed_start,
        "num_layouts": spec.num_layouts,
        "seeds": spec.seeds,
        "episodes_per_seed": spec.episodes,
        **aggregate(spec, records),
        "wall_s": round(time.time() - t0, 2),
        "episodes_wall_s": round(sum(float(r.get("wall_s") or 0.0) for r in records), 2),
        "actor": actor_info or {},
        "episodes": records,
        **spec.extra,
    }
    atomic_write_json(eval_dir / "results.json", results)
    if out is not None:
        atomic_write_json(Path(out), results)
    return results


def _with_fingerprint(actor_info: dict, actor, eval_dir: Path) -> dict:
    """``actor_info`` with the numeric fingerprint of the process that ran the episodes
    (workbench/numeric.py): this one's when it built the actor, else the one the cell's
    ``spec.json`` kept from the invocation (or worker) that did."""
    from workbench.system import numeric

    if actor is not None:
        return {**actor_info, "numeric": numeric.fingerprint(actor)}
    try:
        kept = json.loads((Path(eval_dir) / "spec.json").read_text()).get("actor", {}).get("numeric")
    except (OSError, ValueError):
        kept = None
    return {**actor_info, **({"numeric": kept} if kept else {})}


def evaluate_method(
    spec,
    run_dir: Path,
    out: Path | None = None,
    video: bool = False,
    device: str = "cpu",
    num_candidates: int = NUM_CANDIDATES,
    execute_horizon: int | None = None,
    grasp_mode: str = "magic",
    progress: bool = True,
    policy_run_dir: Path | None = None,
    env=None,
    workers: int = 1,
    only: list[tuple[int, int]] | None = None,
    pessimism: float | None = None,
    critic_step: int | None = None,
) -> dict | None:
    """Build the actor of ``spec.method`` from ``policy_run_dir`` (default ``run_dir``) and run
    :func:`workbench.runners.evaluation.evaluate` with records under ``run_dir/eval/<name>``; with
    ``workers`` > 1 the missing episodes first run in that many processes (see :func:`_parallel`)."""
    from workbench.runners.actors import ActorOptions, actor_depth_resolution, build_actor, set_torch_threads
    from workbench.runners.agent import DEFAULT_PESSIMISM
    from workbench.scenes.make import make_env

    pessimism = DEFAULT_PESSIMISM if pessimism is None else float(pessimism)

    started = time.time()
    if workers > 1 and only is None and env is None and not video:
        _parallel(
            spec,
            run_dir,
            workers,
            progress,
            dict(
                device=device,
                num_candidates=num_candidates,
                execute_horizon=execute_horizon,
                grasp_mode=grasp_mode,
                policy_run_dir=policy_run_dir,
                pessimism=pessimism,
                critic_step=critic_step,
            ),
        )
    set_torch_threads(device)
    opts = ActorOptions(
        num_candidates=num_candidates,
        execute_horizon=execute_horizon,
        device=device,
        pessimism=pessimism,
        critic_step=critic_step,
    )
    src = Path(policy_run_dir or run_dir)

    def make_actor():
        return build_actor(spec.method, src, spec.task, opts)

    def make_task_env(actor, with_video: bool):
        res = actor_depth_resolution(actor)
        depth = actor.needs_depth or with_video
        return make_env(
            spec.task,
            layout_seed=spec.episode(0)[0],
            obs_mode="depth" if depth else "state_dict",
            num_targets=spec.num_targets,
            depth_resolution=res or 64,
            grasp_mode=grasp_mode,
        )

    from workbench.system import threads

    info = {
        "policy_run_dir": str(src),
        "num_candidates": num_candidates,
        "execute_horizon": execute_horizon,
        "pessimism": pessimism,
        **({"critic_step": critic_step} if critic_step is not None else {}),
        # the rule select_candidate applies with a critic (the bound argmax alone before the eleventh skills run)
        "critic_rule": "bound argmax over candidate 0 when sure" if pessimism > 0 else "argmax Q",
        "grasp_mode": grasp_mode,
        "device": device,
        "threads": threads.as_dict(),
    }
    return evaluate(
        spec,
        make_actor,
        make_task_env,
        RunPaths(run_dir).eval_cell(spec.name),
        out=out,
        video=video,
        progress=progress,
        run_dir=run_dir,
        actor_info=info,
        env=env,
        only=only,
        started=started,
    )


def _eval_share(job) -> int:
    """A worker process's share: the (seed, episode) pairs of one episode index."""
    from workbench.system import numeric

    spec, run_dir, pairs, kwargs = job
    numeric.configure_torch("episode", 1)  # the workers share the cores; one intra-op thread each
    evaluate_method(spec, run_dir, progress=False, only=pairs, **kwargs)
    return len(pairs)


def _parallel(spec, run_dir: Path, workers: int, progress: bool, kwargs: dict) -> None:
    """Run the missing episodes of ``spec`` in ``workers`` spawned processes, grouped by episode
    index. Records land where the serial loop looks for them, so the caller's own
    :func:`~workbench.runners.evaluation.evaluate` call afterwards only aggregates (and a kill loses
    nothing but the episodes in flight)."""

    from tqdm.auto import tqdm

    from workbench.system import threads

    eval_dir = RunPaths(run_dir).eval_cell(spec.name)
    groups = {}
    for s in spec.seeds:
        for j in range(spec.episodes):
            if read_record(episode_path(eval_dir, s, j)) is None:
                groups.setdefault(j, []).append((s, j))
    if len(groups) < 2:
        return  # nothing to share: the serial loop does it
    jobs = [(spec, Path(run_dir), pairs, kwargs) for pairs in groups.values()]
    workers = threads.workers(workers)
    with (
        mp.get_context("spawn").Pool(min(workers, len(jobs)), initializer=threads.apply_in_worker) as pool,
        tqdm(
            total=sum(map(len, groups.values())),
            desc=f"{spec.name} ({workers} workers)",
            unit="ep",
            disable=not progress,
            dynamic_ncols=True,
        ) as bar,
    ):
        for n in pool.imap_unordered(_eval_share, jobs):
            bar.update(n)


def load_results(path: Path | str) -> dict:
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable results JSON ({exc})") from None
    validate_results(d)
    return d


def format_rate(mean: float, std: float) -> str:
    """``mean +- std`` in the paper's tables (one decimal)."""
    if mean is None or (isinstance(mean, float) and np.isnan(mean)):
        return "--"
    return f"{mean:.1f} ± {std:.1f}"


__all__ = [
    "DEFAULT_NUM_LAYOUTS",
    "EVAL_EPISODE_SEED_START",
    "EvalSpec",
    "METHODS",
    "SCHEMA",
    "TASKS",
    "aggregate",
    "atomic_write_json",
    "episode_path",
    "evaluate",
    "evaluate_method",
    "format_rate",
    "layouts_of_run",
    "load_results",
    "read_record",
    "validate_results",
]
