"""Read demonstration runs written in ManiSkill's trajectory format (h5 + json).

Layout of a run folder: ``<run>/demos/trajectory.<obs_mode>.pd_joint_delta_pos.physx_cpu.h5``
and the ``.json`` beside it. Inside the h5, ``traj_<i>/obs/<key>`` holds the flat observation
dict the env returns (depth as uint16 millimetres, converted back to float metres here),
``traj_<i>/actions`` (T, 10) and ``traj_<i>/rewards`` (T,) the sparse task reward. A perturbed
collection adds ``traj_<i>/expert_actions`` (T, 10), the expert's clean labels: ``actions`` stays
what was executed, so ManiSkill's replay reproduces the run, and the learners train on the labels.

:func:`load_episodes` is what the method's learning code calls: it never returns the
behaviour label. :func:`load_behavior_labels` is for baselines and diagnostics only.
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np

from workbench.data.episodes import DEPTH_KEYS, LABEL_KEY, STATE_KEYS, Episode, validate_obs_keys
from workbench.system.atomic import atomic_trajectory

DEPTH_SCALE = 1000.0  # uint16 millimetres on disk


#: Obs modes a dataset may be recorded in, the preferred first (a depth dataset also holds every state key).
DATASET_OBS_MODES = ("depth", "state_dict")


def find_trajectory(run_dir: Path | str, obs_mode: str | None = None) -> Path:
    """The trajectory h5 of a run (``<run>/demos/trajectory.<obs_mode>.*.h5``; by default a depth
    dataset, else a state-only one)."""
    run_dir = Path(run_dir)
    demos = run_dir / "demos"
    for mode in (obs_mode,) if obs_mode else DATASET_OBS_MODES:
        hits = sorted(demos.glob(f"trajectory.{mode}.*.h5"))
        if hits:
            return hits[0]
    raise FileNotFoundError(
        f"{demos}: no trajectory.{obs_mode or '{depth,state_dict}'}.*.h5 "
        f"(run `workbench collect --run-dir {run_dir}` first)"
    )


def find_full_task_trajectory(run_dir: Path | str, obs_mode: str | None = None) -> Path:
    """The skill-labeled full-task trajectory of a run (``<run>/demos/full_task/trajectory.<obs_mode>.*.h5``
    with its json; written by ``workbench collect --full-task``; by default depth, else state-only)."""
    folder = Path(run_dir) / "demos" / "full_task"
    for mode in (obs_mode,) if obs_mode else DATASET_OBS_MODES:
        hits = [h for h in sorted(folder.glob(f"trajectory.{mode}.*.h5")) if h.with_suffix(".json").exists()]
        if hits:
            return hits[0]
    raise FileNotFoundError(
        f"{folder}: no trajectory.{obs_mode or '{depth,state_dict}'}.*.h5 with its json "
        f"(run `workbench collect --run-dir {run_dir} --full-task` first)"
    )


def _open(path: Path) -> h5py.File:
    try:
        return h5py.File(path, "r")
    except OSError as exc:  # truncated or not HDF5 at all
        raise ValueError(f"{path}: not a readable HDF5 trajectory file ({exc.__class__.__name__}: {exc})") from None


def read_trajectory_meta(path: Path | str, required: bool = True) -> dict | None:
    """The json beside a trajectory h5, checked for its ``episodes`` list: a one-line error naming
    the file otherwise. A missing json is an error too, unless not ``required`` (then None)."""
    meta_path = Path(path).with_suffix(".json")
    if not meta_path.exists():
        if required:
            raise FileNotFoundError(f"{meta_path}: trajectory metadata missing")
        return None
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{meta_path}: not valid JSON ({exc})") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("episodes"), list):
        raise ValueError(f"{meta_path}: expected a ManiSkill trajectory json with an 'episodes' list")
    for e in meta["episodes"]:
        if not isinstance(e, dict) or "episode_id" not in e:
            raise ValueError(f"{meta_path}: every entry of 'episodes' needs an 'episode_id'")
    return meta


def load_episodes(
    path: Path | str,
    depth_shape: tuple[int, int] | None = None,
    episode_ids: list[int] | None = None,
    state_keys=STATE_KEYS,
) -> list[Episode]:
    """Episodes of one trajectory file, without behaviour labels.

    ``state_keys`` must exist (default: the whole observation spec), and with ``depth_shape``
    the depth keys with that shape (one-line error naming the key).
    """
    path = Path(path)
    meta = read_trajectory_meta(path, required=False)
    eps = []
    with _open(path) as f:
        ids = episode_ids
        if ids is None:
            ids = (
                [e["episode_id"] for e in meta["episodes"]]
                if meta
                else sorted(int(k.split("_")[1]) for k in f.keys() if k.startswith("traj_"))
            )
        for i in ids:
            key = f"traj_{i}"
            if key not in f:
                raise ValueError(f"{path}: group '{key}' missing (file truncated or json out of sync)")
            g = f[key]
            try:
                obs = {}
                for k, v in g["obs"].items():
                    arr = v[()]
                    if k in DEPTH_KEYS and np.issubdtype(arr.dtype, np.integer):
                        arr = arr.astype(np.float32) / DEPTH_SCALE
                        if arr.ndim == 4:  # (T, H, W, 1) as ManiSkill writes camera textures
                            arr = arr[..., 0]
                    obs[k] = arr.astype(np.float32)
                actions = g["actions"][()].astype(np.float32)
                executed = None
                if "expert_actions" in g:  # a perturbed collection: train on the expert's labels
                    executed, actions = actions, g["expert_actions"][()].astype(np.float32)
                rewards = g["rewards"][()].astype(np.float32) if "rewards" in g else np.zeros(len(actions), np.float32)
            except (KeyError, OSError) as exc:
                raise ValueError(f"{path}: '{key}' unreadable ({exc})") from None
            validate_obs_keys(obs, depth_shape, f"{path}:{key}", state_keys=state_keys)
            eps.append(
                Episode(
                    obs=obs, actions=actions, rewards=rewards.reshape(-1), episode_id=int(i), executed_actions=executed
                )
            )
    return eps


def load_behavior_labels(path: Path | str) -> dict[int, str]:
    """episode_id -> hidden behaviour label. Baselines and diagnostics only: the method never calls this."""
    meta = read_trajectory_meta(path)
    return {int(e["episode_id"]): e[LABEL_KEY] for e in meta["episodes"] if LABEL_KEY in e}


def write_episodes(
    path: Path | str,
    episodes: list[Episode],
    labels: list[str] | None = None,
    env_info: dict | None = None,
    episode_meta: list[dict] | None = None,
) -> Path:
    """Write episodes in the trajectory layout above (used for synthetic datasets and tests);
    ``episode_meta``: extra fields of each episode's json record (e.g. ``layout_seed``).
    Written to a temporary name and renamed: an existing file is never overwritten in place."""
    path = Path(path)
    if path.exists():
        raise FileExistsError(f"{path}: exists; refusing to overwrite a dataset")
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {"env_info": env_info or {}, "episodes": []}
    with atomic_trajectory(path) as tmp:
        with h5py.File(tmp, "w") as f:
            for j, ep in enumerate(episodes):
                g = f.create_group(f"traj_{ep.episode_id}")
                og = g.create_group("obs")
                for k, v in ep.obs.items():
                    if k in DEPTH_KEYS:
                        v = np.clip(np.round(v * DEPTH_SCALE), 0, 65535).astype(np.uint16)
                    og.create_dataset(k, data=v, compression="gzip" if k in DEPTH_KEYS else None)
                if ep.executed_actions is None:
                    g.create_dataset("actions", data=ep.actions.astype(np.float32))
                else:  # as collect writes it: what ran (replayable), and the labels apart
                    g.create_dataset("actions", data=ep.executed_actions.astype(np.float32))
                    g.create_dataset("expert_actions", data=ep.actions.astype(np.float32))
                g.create_dataset("rewards", data=ep.rewards.astype(np.float32))
                g.create_dataset("terminated", data=np.zeros(ep.length, bool))
                g.create_dataset("truncated", data=np.zeros(ep.length, bool))
                rec = {"episode_id": ep.episode_id, "elapsed_steps": ep.length, "control_mode": "pd_joint_delta_pos"}
                if labels is not None:
                    rec[LABEL_KEY] = labels[j]
                if episode_meta is not None:
                    rec.update(episode_meta[j])
                meta["episodes"].append(rec)
        tmp.with_suffix(".json").write_text(json.dumps(meta, indent=1))
    return path
