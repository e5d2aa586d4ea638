"""Collection round trip: write, read with the learner's loader (no labels), replay with
ManiSkill's tool, resume after a killed collection, truncated files give a one-line error."""

import json
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from workbench.data.collect import CollectConfig, collect
from workbench.data.demos import find_trajectory, load_behavior_labels, load_episodes
from workbench.data.episodes import LABEL_KEY
from workbench.scenes.home_env import HOLD_OFFSET_OPTION

# with a held-offset start variation: the replay test then shows the reset option travels in the json
CFG = dict(
    modes=("nav_to_place",),
    per_mode=2,
    num_layouts=2,
    shard_size=1,
    workers=1,
    depth_resolution=32,
    hold_offset_std=0.02,
)


@pytest.fixture(scope="module")
def killed_then_resumed(tmp_path_factory):
    """Start a 2-shard collection, kill it once the first shard is written, resume it."""
    run = tmp_path_factory.mktemp("run")
    code = (
        "import sys; from pathlib import Path; from workbench.data.collect import CollectConfig, collect; "
        f"collect(CollectConfig(run_dir=Path({str(run)!r}), **{CFG!r}), progress=False)"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
    shard = run / "demos" / "shards" / "nav_to_place_00000.h5"
    deadline = time.time() + 150
    while not shard.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.5)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert shard.exists(), "first shard never appeared"
    first_inode = shard.stat().st_ino
    with pytest.raises(FileExistsError, match="--resume"):
        collect(CollectConfig(run_dir=run, **CFG), progress=False)
    path = collect(CollectConfig(run_dir=run, resume=True, **CFG), progress=False)
    return run, path, shard, first_inode


def test_resume_keeps_finished_shards(killed_then_resumed):
    run, path, shard, inode = killed_then_resumed
    assert shard.stat().st_ino == inode  # never rewritten
    assert find_trajectory(run) == path
    seeds = json.loads((run / "demos" / "episode_seeds.json").read_text())
    assert len(seeds["train_episode_seeds"]["nav_to_place"]) == 2
    kept, attempts = seeds["expert_stats"]["nav_to_place"]
    assert kept == 2 and attempts >= 2  # the shard finished before the kill still counts


def test_round_trip_loader_has_no_labels(killed_then_resumed):
    _, path, _, _ = killed_then_resumed
    eps = load_episodes(path, depth_shape=(32, 32))
    assert len(eps) == 2
    for e in eps:
        assert e.actions.shape[1] == 10 and e.obs["head_depth"].dtype == np.float32
        assert not hasattr(e, "behavior") and LABEL_KEY not in e.obs
    with h5py.File(path) as f:
        assert f["traj_0/obs/head_depth"].dtype == np.uint16
    meta = json.loads(path.with_suffix(".json").read_text())
    assert all("layout_seed" in e["reset_kwargs"]["options"] for e in meta["episodes"])
    assert set(load_behavior_labels(path).values()) == {"nav_to_place"}


def test_replay_with_maniskill_tool(killed_then_resumed):
    """ManiSkill's replay tool reproduces the demos, their start variation (a reset option) included."""
    _, path, _, _ = killed_then_resumed
    episodes = json.loads(path.with_suffix(".json").read_text())["episodes"]
    assert all(e["reset_kwargs"]["options"][HOLD_OFFSET_OPTION] == 0.02 for e in episodes)
    code = (
        "import workbench.scenes.experts; from mani_skill.trajectory import replay_trajectory as r; "
        f"r.main(r.parse_args(['--traj-path', {str(path)!r}, '--count', '1', '-o', 'state_dict']))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert "1/1=100.00% demos saved" in out.stdout, out.stdout + out.stderr[-2000:]


def test_truncated_file_is_a_one_line_error(killed_then_resumed, tmp_path):
    _, path, _, _ = killed_then_resumed
    bad = tmp_path / path.name
    bad.write_bytes(path.read_bytes()[:2000])
    bad.with_suffix(".json").write_text(path.with_suffix(".json").read_text())
    with pytest.raises(ValueError) as exc:
        load_episodes(bad)
    assert str(bad) in str(exc.value) and "\n" not in str(exc.value)


def test_world_poses_replay_the_demos_exactly_and_resume(killed_then_resumed):
    from workbench.data.world_poses import compute_world_poses, layout_file, load_demo_paths

    _, path, _, _ = killed_then_resumed
    out = compute_world_poses(path, progress=False)
    paths = load_demo_paths(path)
    assert len(paths) == 2 and {p.layout_seed for p in paths} <= {0, 1}
    with h5py.File(path) as f:
        for p in paths:
            rec = np.asarray(f[f"traj_{p.episode_id}/obs/target_pos"])[:, :2]
            assert p.base.shape == (len(rec), 3) and p.tcp.shape == (len(rec), 3)
            assert p.replay_error_m < 1e-5
            # every step's recorded target (base frame) maps to one fixed world point through the replayed pose
            c, s = np.cos(p.base[:, 2]), np.sin(p.base[:, 2])
            world = p.base[:, :2] + np.stack([c * rec[:, 0] - s * rec[:, 1], s * rec[:, 0] + c * rec[:, 1]], 1)
            assert np.abs(world - world[0]).max() < 5e-3
            assert np.linalg.norm(p.base[-1, :2] - p.base[0, :2]) > 0.3  # a navigation demo went somewhere
    files = sorted(out.glob("layout_*.npz"))
    stamps = [f.stat().st_mtime_ns for f in files]
    compute_world_poses(path, progress=False)  # resumed: nothing to redo
    assert [f.stat().st_mtime_ns for f in files] == stamps and layout_file(path, paths[0].layout_seed) in files
