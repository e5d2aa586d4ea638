"""Collect the unlabeled sub-task demonstration dataset (and skill-labeled full-task demos).

Two passes per shard, so failed demos never cost rendering:

1. the expert runs in a state-only env (``obs_mode="state_dict"``); only successful episodes
   keep their action sequence;
2. those actions are replayed in a fresh depth env with the same reset arguments (replay is
   exact), recording the env's observations with depth as uint16 millimetres. With
   ``depth=False`` there is no second pass: the expert's own state-mode run is recorded, every
   state key of the observation spec but no images (``trajectory.state_dict.*.h5``).

Everything is written in ManiSkill's trajectory format (``traj_<i>/obs/<key>``, ``actions``,
``rewards``, ``terminated``, ``truncated``, ``success``; json ``env_info`` + ``episodes`` with
``reset_kwargs``). All modes share one env id, ``workbench/AnyEpisode-v0``, whose reset option
``episode`` picks the mode, so ``python -m mani_skill.trajectory.replay_trajectory`` replays the
merged file (with ``workbench.scenes.experts`` imported to register the env; ``workbench
replay`` does that). The behaviour label is only in json ``episodes[i]["behavior"]``.

Crash safety: work is split into shards of a few demos; a worker writes a shard under a
temporary name and renames it when complete, so after a kill ``resume`` keeps every finished
shard and redoes only unfinished ones. The merged trajectory is also written to a temporary name
and renamed; nothing finished is rewritten in place.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import h5py
import numpy as np

from workbench.data.demos import DEPTH_SCALE
from workbench.data.episodes import DEPTH_KEYS, LABEL_KEY
from workbench.obs_spec import obs_to_numpy
from workbench.presets import COLLECT_PRESETS, PAPER_STEP_LIMIT, check_scale
from workbench.system.atomic import atomic_trajectory, atomic_write_text
from workbench.vocabulary import EVAL_EPISODE_SEED_START, MODES, SEED_BLOCK, TASKS, RunPaths

TRAJ_NAME = "trajectory.depth.pd_joint_delta_pos.physx_cpu"
STATE_TRAJ_NAME = "trajectory.state_dict.pd_joint_delta_pos.physx_cpu"
SHARDS_DIR = "shards"
FULL_TASK_DIR = "full_task"
SEED_RECORD = "episode_seeds.json"
#: per-kind episode seed blocks of SEED_BLOCK (training seeds); eval uses seeds >= EVAL_EPISODE_SEED_START
KIND_ORDER = MODES + TASKS
ATTEMPTS_PER_DEMO = 4  # seed budget per kept demo in a shard (experts that fail use up a seed)


@dataclass
class CollectConfig:
    run_dir: Path
    modes: tuple[str, ...]
    per_mode: int
    num_layouts: int
    shard_size: int = 5
    workers: int = 2
    resume: bool = False
    full_task: bool = False
    grasp_mode: str = "magic"
    depth_resolution: int = 64
    noise: bool = True
    seed: int = 0
    step_limit: int = 600
    depth: bool = True
    perturb: float = 0.0  # DART perturbation std of the executed actions (experts/base.py NoiseConfig)
    approach_offset: float = 0.0  # m: radius of the manipulation pre-pose offsets (NoiseConfig)
    hold_turn_scale: float = 0.0  # fraction of the turn-rate burst while the base holds its yaw (NoiseConfig)
    carry_arm_scale: float = 0.0  # fraction of the arm burst while a navigation expert holds the tuck (NoiseConfig)
    # start variations of the modes that begin holding (reset options, so each demo's json keeps
    # them and the replay tool reproduces it; workbench.scenes.home_env.HOLD_OFFSET_OPTION)
    hold_offset_std: float = 0.0  # m: the held object's offset from the fingers (nav_to_place, place)
    open_drawer_share: float = 0.0  # share of place starts with the drawer left open
    # added to every episode seed: 0 for training demos; a development block (200,000,000 and up,
    # disjoint from the training seeds and the tables' 100,000,000 + j) gives held-out demos
    episode_seed_offset: int = 0


def preset_config(run_dir: Path, scale: str = "smoke", **overrides) -> CollectConfig:
    """The collection of ``scale``'s preset (:data:`COLLECT_PRESETS`) with ``overrides`` (CollectConfig
    fields; None keeps the preset's). Modes default to all six (tasks with ``full_task``)."""
    from workbench.scenes.home_env import HOLD_OFFSET_STD_MAX
    from workbench.scenes.tasks import BEHAVIOR_MODES, TASK_ENV_IDS

    check_scale(scale)
    values = {**COLLECT_PRESETS[scale], **{k: v for k, v in overrides.items() if v is not None}}
    unknown = set(values) - {f.name for f in fields(CollectConfig)}
    if unknown:
        raise ValueError(f"unknown collection fields {sorted(unknown)}")
    valid = tuple(TASK_ENV_IDS) if values.get("full_task") else BEHAVIOR_MODES
    values["modes"] = tuple(values.get("modes") or valid)
    for m in values["modes"]:
        if m not in valid:
            raise ValueError(
                f"CollectConfig.modes: unknown {'task' if values.get('full_task') else 'mode'} {m!r}; "
                f"expected some of {list(valid)}"
            )
    if values.get("episode_seed_offset", 0) < 0:
        raise ValueError(f"CollectConfig.episode_seed_offset must be >= 0, got {values['episode_seed_offset']}")
    for name in ("per_mode", "num_layouts", "workers"):
        if name in values and values[name] < 1:
            raise ValueError(f"CollectConfig.{name} must be >= 1, got {values[name]}")
    for name, hi, unit in (
        ("perturb", 1.0, ""),
        ("approach_offset", 0.2, " m"),
        ("hold_turn_scale", 1.0, ""),
        ("carry_arm_scale", 1.0, ""),
        ("hold_offset_std", HOLD_OFFSET_STD_MAX, " m"),
        ("open_drawer_share", 1.0, ""),
    ):
        if not 0.0 <= values.get(name, 0.0) <= hi:
            raise ValueError(f"CollectConfig.{name} must be in [0, {hi:g}]{unit}, got {values[name]}")
    return CollectConfig(run_dir=Path(run_dir), **values)


@dataclass
class Shard:
    kind: str
    index: int  # shard number within the kind
    first_demo: int
    demos: int
    path: str
    cfg: dict = field(default_factory=dict)


def kind_seed_base(kind: str) -> int:
    return KIND_ORDER.index(kind) * SEED_BLOCK


def shards_for(cfg: CollectConfig, out_dir: Path) -> list[Shard]:
    out = []
    for kind in cfg.modes:
        n = 0
        k = 0
        while n < cfg.per_mode:
            m = min(cfg.shard_size, cfg.per_mode - n)
            out.append(Shard(kind, k, n, m, str(out_dir / SHARDS_DIR / f"{kind}_{k:05d}.h5")))
            n += m
            k += 1
    return out


# ---------------------------------------------------------------------------------- env + expert
def _make(obs_mode: str, cfg: dict):
    import gymnasium as gym

    from workbench.scenes.experts import ANY_EPISODE_ENV_ID
    from workbench.scenes.fast_render import LOWPOLY_UID

    # the low-poly Fetch (same physics, a rendered step a few times cheaper: docs/benchmarks.md) is
    # what make_env gives the evaluation too, so demos and rollouts see the same meshes
    kw = dict(
        obs_mode=obs_mode,
        grasp_mode=cfg["grasp_mode"],
        depth_resolution=cfg["depth_resolution"],
        robot_uids=LOWPOLY_UID,
    )
    return gym.make(ANY_EPISODE_ENV_ID, **kw), kw


def _policy(kind: str, cfg: dict, seed: int):

    from workbench.scenes.experts import TASK_PLANS, NoiseConfig, OracleComposition, make_expert

    noise = NoiseConfig.diverse() if cfg["noise"] else NoiseConfig()
    noise = replace(
        noise,
        perturb_std=float(cfg.get("perturb", 0.0)),
        approach_offset=float(cfg.get("approach_offset", 0.0)),
        hold_turn_scale=float(cfg.get("hold_turn_scale", 0.0)),
        carry_arm_scale=float(cfg.get("carry_arm_scale", 0.0)),
    )
    if kind in TASK_PLANS:
        return OracleComposition(TASK_PLANS[kind], noise=noise, seed=seed)
    return make_expert(kind, noise, seed)


def start_options(kind: str, cfg: dict) -> dict:
    """The start-variation reset options of a ``kind`` demo under ``cfg`` (only those set, so a
    collection without them records the same reset_kwargs as before they existed)."""
    from workbench.scenes.home_env import HOLD_OFFSET_OPTION, OPEN_DRAWER_OPTION

    out = {}
    if kind in ("nav_to_place", "place") and cfg.get("hold_offset_std", 0.0) > 0:
        out[HOLD_OFFSET_OPTION] = float(cfg["hold_offset_std"])
    if kind == "place" and cfg.get("open_drawer_share", 0.0) > 0:
        out[OPEN_DRAWER_OPTION] = float(cfg["open_drawer_share"])
    return out


def run_expert(env, kind: str, layout_seed: int, episode_seed: int, cfg: dict, record: bool = False) -> dict:
    """Run the expert (or oracle composition) of ``kind`` once; returns the executed actions, the
    expert's clean labels (``expert_actions``; they differ only under a perturbation), skills,
    success, and with ``record`` the observations and rewards (a state dataset needs no replay)."""
    from workbench.scenes.experts.base import act_labelled

    reset_kwargs = dict(
        seed=int(episode_seed), options={"layout_seed": int(layout_seed), "episode": kind, **start_options(kind, cfg)}
    )
    obs, _ = env.reset(**reset_kwargs)
    frames = [_obs_numpy(obs)] if record else None
    pol = _policy(kind, cfg, cfg["seed"])
    pol.reset(env, seed=episode_seed)
    actions, labels, rewards, info = [], [], [], {}
    limit = cfg["step_limit"] if kind not in TASKS else PAPER_STEP_LIMIT
    for _ in range(limit):
        a, label = act_labelled(pol, env)
        actions.append(a)
        labels.append(label)
        obs, r, _, _, info = env.step(a)
        if record:
            frames.append(_obs_numpy(obs))
            rewards.append(float(r[0]) if hasattr(r, "__len__") else float(r))
        if pol.done or pol.failed:
            break
    success = bool(info.get("success", [False])[0]) and not pol.failed
    skills = list(getattr(pol, "skills", []))
    out = dict(
        actions=np.array(actions, np.float32),
        expert_actions=np.array(labels, np.float32),
        skills=skills,
        success=success,
        reset_kwargs=reset_kwargs,
    )
    if record:
        out.update(obs={k: np.stack([f[k] for f in frames]) for k in frames[0]}, rewards=np.array(rewards, np.float32))
    return out


def _obs_numpy(obs: dict) -> dict:
    """One step's observation as stored: float32, depth as uint16 at DEPTH_SCALE."""
    out = obs_to_numpy(obs)
    for k in DEPTH_KEYS:
        if k in out:
            out[k] = np.clip(np.round(out[k] * DEPTH_SCALE), 0, 65535).astype(np.uint16)
    return out


def render_episode(env, demo: dict) -> dict | None:
    """Replay ``demo['actions']`` in the depth env; None if the replay does not succeed."""
    obs, _ = env.reset(**demo["reset_kwargs"])
    frames = [_obs_numpy(obs)]
    rewards, info = [], {}
    for a in demo["actions"]:
        obs, r, term, trunc, info = env.step(a)
        frames.append(_obs_numpy(obs))
        rewards.append(float(r[0]) if hasattr(r, "__len__") else float(r))
    if not bool(info.get("success", [False])[0]):
        return None
    return dict(obs={k: np.stack([f[k] for f in frames]) for k in frames[0]}, rewards=np.array(rewards, np.float32))


def _write_shard(path: Path, episodes: list[dict], env_info: dict, attempts: int) -> None:
    """Write one shard (ManiSkill trajectory layout) to a temp name, then rename. The json also
    keeps the expert's attempts, so a resumed collection still reports every shard's statistics."""
    meta = {"env_info": env_info, "episodes": [], "expert_attempts": int(attempts)}
    with atomic_trajectory(path) as tmp:
        with h5py.File(tmp, "w") as f:
            for i, ep in enumerate(episodes):
                g = f.create_group(f"traj_{i}")
                og = g.create_group("obs")
                for k, v in ep["obs"].items():
                    og.create_dataset(k, data=v, compression="gzip" if k in DEPTH_KEYS else None)
                t = len(ep["actions"])
                g.create_dataset("actions", data=ep["actions"].astype(np.float32))
                if not np.array_equal(ep["expert_actions"], ep["actions"]):  # perturbed: the labels apart
                    g.create_dataset("expert_actions", data=ep["expert_actions"].astype(np.float32))
                g.create_dataset("rewards", data=ep["rewards"].astype(np.float32))
                g.create_dataset("terminated", data=np.zeros(t, bool))
                g.create_dataset("truncated", data=np.zeros(t, bool))
                succ = np.zeros(t, bool)
                succ[-1] = True
                g.create_dataset("success", data=succ)
                if ep.get("skills"):
                    from workbench.scenes.tasks import BEHAVIOR_MODES

                    g.create_dataset(
                        "skill", data=np.array([BEHAVIOR_MODES.index(s) for s in ep["skills"][:t]], np.int8)
                    )
                meta["episodes"].append(
                    dict(
                        episode_id=i,
                        episode_seed=ep["reset_kwargs"]["seed"],
                        reset_kwargs=ep["reset_kwargs"],
                        control_mode="pd_joint_delta_pos",
                        elapsed_steps=t,
                        layout_seed=ep["reset_kwargs"]["options"]["layout_seed"],
                        **{LABEL_KEY: ep["kind"]},
                    )
                )
        tmp.with_suffix(".json").write_text(json.dumps(meta, indent=1))


_ENVS: dict = {}


def _worker_envs(cfg: dict):
    """(expert env, depth env or None, the recorded env's kwargs); without depth the expert's own
    state-mode run is what the dataset records."""
    key = (cfg["grasp_mode"], cfg["depth_resolution"], cfg.get("depth", True))
    if key not in _ENVS:
        state_env, state_kw = _make("state_dict", cfg)
        record_env, kw = _make("depth", cfg) if key[2] else (None, state_kw)
        _ENVS[key] = (state_env, record_env, kw)
    return _ENVS[key]


def collect_shard(shard: Shard) -> dict:
    """Run one shard to completion and write it; returns counts for the progress bar."""
    from workbench.scenes.experts import ANY_EPISODE_ENV_ID
    from workbench.scenes.layout import TRAIN_LAYOUTS

    cfg = shard.cfg
    state_env, record_env, kw = _worker_envs(cfg)
    base = kind_seed_base(shard.kind) + shard.first_demo * ATTEMPTS_PER_DEMO + int(cfg.get("episode_seed_offset", 0))
    kept, attempts, steps = [], 0, 0
    for j in range(shard.demos * ATTEMPTS_PER_DEMO):
        if len(kept) == shard.demos:
            break
        seed = base + j
        layout = TRAIN_LAYOUTS[seed % cfg["num_layouts"]]
        attempts += 1
        depth = cfg.get("depth", True)
        demo = run_expert(state_env, shard.kind, layout, seed, cfg, record=not depth)
        if not demo["success"]:
            continue
        if depth:  # replay is exact: render only the demos that are kept
            rendered = render_episode(record_env, demo)
            if rendered is None:
                continue
            demo.update(rendered)
        steps += len(demo["actions"])
        kept.append(dict(demo, kind=shard.kind))
    env_info = dict(
        env_id=ANY_EPISODE_ENV_ID,
        max_episode_steps=PAPER_STEP_LIMIT,
        env_kwargs=dict(
            kw,
            control_mode="pd_joint_delta_pos",
            sim_backend="physx_cpu",
            render_backend="sapien_cpu",
            reward_mode="sparse",
        ),
    )
    _write_shard(Path(shard.path), kept, env_info, attempts)
    return dict(kind=shard.kind, kept=len(kept), attempts=attempts, steps=steps)


def _is_complete(path: Path) -> bool:
    if not (path.exists() and path.with_suffix(".json").exists()):
        return False
    try:
        with h5py.File(path, "r"):
            return True
    except OSError:
        return False


def merge(paths: list[Path], out: Path) -> Path:
    """Merge finished shards into ``out`` (temp name + rename; ``out`` must not exist)."""
    from mani_skill.trajectory.merge_trajectory import merge_trajectories

    if out.exists():
        raise FileExistsError(f"{out}: exists; refusing to overwrite a dataset (use a new --run-dir)")
    with atomic_trajectory(out) as tmp:
        merge_trajectories(str(tmp), [str(p) for p in paths])
    return out


def collect(cfg: CollectConfig, progress: bool = True) -> Path:
    """Collect (or resume) the dataset of ``cfg``; returns the merged trajectory h5 path."""
    from tqdm import tqdm

    from workbench.system import threads
    from workbench.system.procs import remove_orphan_tmp

    out_dir = RunPaths(cfg.run_dir).demos
    if cfg.full_task:
        out_dir = out_dir / FULL_TASK_DIR
    final = out_dir / f"{TRAJ_NAME if cfg.depth else STATE_TRAJ_NAME}.h5"
    if final.exists():
        raise FileExistsError(f"{final}: exists; the collection is finished (use a new --run-dir)")
    shard_dir = out_dir / SHARDS_DIR
    if shard_dir.exists() and any(shard_dir.glob("*.h5")) and not cfg.resume:
        raise FileExistsError(f"{shard_dir}: holds shards of an unfinished collection; pass --resume to continue it")
    shard_dir.mkdir(parents=True, exist_ok=True)
    remove_orphan_tmp(shard_dir)  # a killed worker's partial shard (a live worker's stays)
    cfg_dict = asdict(cfg)
    cfg_dict["run_dir"] = str(cfg.run_dir)
    shards = shards_for(cfg, out_dir)
    for s in shards:
        s.cfg = cfg_dict
    todo = [s for s in shards if not _is_complete(Path(s.path))]
    stats = {k: [0, 0] for k in cfg.modes}
    for s in shards:  # finished before a kill: their statistics are in their json
        if s not in todo:
            meta = json.loads(Path(s.path).with_suffix(".json").read_text())
            stats[s.kind][0] += len(meta["episodes"])
            stats[s.kind][1] += int(meta.get("expert_attempts", len(meta["episodes"])))
    t0 = time.time()
    resumed = sum(v[0] for v in stats.values())
    bar = tqdm(
        total=sum(s.demos for s in shards),
        initial=sum(s.demos for s in shards if s not in todo),
        desc="collect",
        unit="demo",
        disable=not progress,
    )

    def update(res):
        stats[res["kind"]][0] += res["kept"]
        stats[res["kind"]][1] += res["attempts"]
        bar.update(res["kept"])
        rate = (sum(v[0] for v in stats.values()) - resumed) / max(time.time() - t0, 1e-6)
        bar.set_postfix_str(f"{rate:.2f} demo/s " + " ".join(f"{k}:{v[0]}/{v[1]}" for k, v in stats.items() if v[1]))

    workers = threads.workers(cfg.workers)
    if workers <= 1 or len(todo) <= 1:
        for s in todo:
            update(collect_shard(s))
    else:
        ctx = mp.get_context("spawn")
        with ctx.Pool(workers, initializer=threads.apply_in_worker) as pool:
            for res in pool.imap_unordered(collect_shard, todo):
                update(res)
    bar.close()
    record = out_dir / SEED_RECORD
    seeds: dict[str, list[int]] = {}
    layouts: set[int] = set()
    for s in shards:
        meta = json.loads(Path(s.path).with_suffix(".json").read_text())
        for e in meta["episodes"]:
            seeds.setdefault(s.kind, []).append(int(e["episode_seed"]))
            layouts.add(int(e["layout_seed"]))
    atomic_write_text(
        record,
        json.dumps(
            dict(
                train_episode_seeds=seeds,
                train_layouts=sorted(layouts),
                eval_episode_seed_start=EVAL_EPISODE_SEED_START,
                expert_stats=stats,
            ),
            indent=1,
        ),
    )
    return merge([Path(s.path) for s in shards], final)
