"""Where every demonstration went in its house: the base pose and the end-effector, in world
coordinates, at every step (for the return map of the page and of ``workbench export``).

The datasets keep what the learners read (observations in the robot's frame) and what replays
them (the executed actions and each episode's ``reset_kwargs`` in the trajectory json), not the
world poses. This module replays each demo's actions in the env it was collected in (ManiSkill's
physics is deterministic on the CPU: a replay reaches the recorded states; ``error_<id>``
measures it against the recorded object - end-effector vector at the last step) and stores, per layout, one file

    <run>/demos/world_poses/layout_<L>.npz   base_<id> (T+1, 3) x, y, yaw; tcp_<id> (T+1, 3) x, y, z;
                                             error_<id> () max |object_rel_tcp replayed - recorded| at the last step (m)

written to a temporary name and renamed, so a killed job resumes with the layouts it has not
written. These are display data: no learner reads them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from workbench.system.atomic import atomic_path

POSES_DIR = "world_poses"


@dataclass
class DemoPath:
    episode_id: int
    layout_seed: int
    label: str | None
    base: np.ndarray  # (T+1, 3) x, y, yaw
    tcp: np.ndarray  # (T+1, 3)
    replay_error_m: float


def poses_dir(trajectory: Path) -> Path:
    return Path(trajectory).parent / POSES_DIR


def layout_file(trajectory: Path, layout_seed: int) -> Path:
    return poses_dir(trajectory) / f"layout_{int(layout_seed)}.npz"


def _episodes_by_layout(meta: dict, replayable: bool = False) -> dict[int, list[dict]]:
    out: dict[int, list[dict]] = {}
    for rec in meta["episodes"]:
        if "reset_kwargs" in rec:
            layout = rec["reset_kwargs"]["options"]["layout_seed"]
        elif replayable or "layout_seed" not in rec:
            raise ValueError(
                f"episode {rec.get('episode_id')} has no reset_kwargs in the trajectory json: "
                "it cannot be replayed (collected by `workbench collect`?)"
            )
        else:
            layout = rec["layout_seed"]
        out.setdefault(int(layout), []).append(rec)
    return out


def _make_env(env_info: dict):
    import gymnasium as gym

    import workbench.scenes  # noqa: F401  (registers the envs)

    kwargs = dict(env_info.get("env_kwargs", {}))
    kwargs["obs_mode"] = "none"  # no observations (nor range scans) per step: the poses come from the physics
    return gym.make(env_info["env_id"], **kwargs)


def replay_layout(env, h5: h5py.File, records: list[dict]) -> dict[str, np.ndarray]:
    """Replay ``records`` (one layout's episodes) and return the arrays of its file."""
    out: dict[str, np.ndarray] = {}
    u = env.unwrapped
    for rec in records:
        eid = int(rec["episode_id"])
        g = h5[f"traj_{eid}"]
        actions = np.asarray(g["actions"], np.float32)  # executed (the labels may differ under DART)
        env.reset(**rec["reset_kwargs"])
        base, tcp = [u.base_pose().copy()], [u.finger_center().copy()]
        for a in actions:
            env.step(a)
            base.append(u.base_pose().copy())
            tcp.append(u.finger_center().copy())
        err = float("nan")
        if "obs/object_rel_tcp" in g:  # the recorded object - tcp (base frame) against the replayed one
            yaw = float(base[-1][2])
            rot = np.array([[np.cos(yaw), np.sin(yaw), 0.0], [-np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
            rel = rot @ (np.asarray(u.object_world(), np.float64) - tcp[-1])
            err = float(np.abs(rel - np.asarray(g["obs/object_rel_tcp"][-1], np.float64)).max())
        out[f"base_{eid}"] = np.asarray(base, np.float32)
        out[f"tcp_{eid}"] = np.asarray(tcp, np.float32)
        out[f"error_{eid}"] = np.float32(err)
    return out


def compute_world_poses(trajectory: Path | str, progress: bool = True) -> Path:
    """Write the missing ``layout_<L>.npz`` files of a trajectory (resumable); returns their folder."""
    from workbench.data.demos import read_trajectory_meta

    trajectory = Path(trajectory)
    meta = read_trajectory_meta(trajectory)
    by_layout = _episodes_by_layout(meta, replayable=True)
    todo = [lay for lay in sorted(by_layout) if not layout_file(trajectory, lay).exists()]
    out_dir = poses_dir(trajectory)
    out_dir.mkdir(parents=True, exist_ok=True)
    if not todo:
        return out_dir
    env = _make_env(meta["env_info"])
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=sum(len(by_layout[lay]) for lay in todo), desc="world poses", unit="demo")
    try:
        with h5py.File(trajectory, "r") as h5:
            for layout in todo:
                arrays = replay_layout(env, h5, by_layout[layout])
                final = layout_file(trajectory, layout)
                with atomic_path(final, ".npz") as tmp:  # numpy appends .npz to a name without it
                    np.savez(tmp, **arrays)
                if bar is not None:
                    bar.update(len(by_layout[layout]))
    finally:
        env.close()
        if bar is not None:
            bar.close()
    return out_dir


def load_demo_paths(trajectory: Path | str, layout_seed: int | None = None) -> list[DemoPath]:
    """The demo paths with world poses (all layouts, or one); empty when none were computed."""
    from workbench.data.demos import LABEL_KEY

    trajectory = Path(trajectory)
    meta = json.loads(trajectory.with_suffix(".json").read_text())
    by_layout = _episodes_by_layout(meta)
    layouts = sorted(by_layout) if layout_seed is None else [int(layout_seed)]
    paths: list[DemoPath] = []
    for layout in layouts:
        f = layout_file(trajectory, layout)
        if layout not in by_layout or not f.exists():
            continue
        with np.load(f) as z:
            for rec in by_layout[layout]:
                eid = int(rec["episode_id"])
                if f"base_{eid}" in z.files:
                    paths.append(
                        DemoPath(
                            eid, layout, rec.get(LABEL_KEY), z[f"base_{eid}"], z[f"tcp_{eid}"], float(z[f"error_{eid}"])
                        )
                    )
    return paths


def missing_layouts(trajectory: Path | str) -> list[int]:
    meta = json.loads(Path(trajectory).with_suffix(".json").read_text())
    return [lay for lay in sorted(_episodes_by_layout(meta)) if not layout_file(trajectory, lay).exists()]


__all__ = [
    "DemoPath",
    "compute_world_poses",
    "layout_file",
    "load_demo_paths",
    "missing_layouts",
    "poses_dir",
    "replay_layout",
]
