"""The low-poly Fetch: a deterministic cache, identical physics, depth within 1 cm of the stock robot."""

from __future__ import annotations

import time
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import torch

from workbench.scenes import fast_render


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    root = tmp_path_factory.mktemp("wb_cache")
    mp = pytest.MonkeyPatch()
    mp.setenv("WORKBENCH_CACHE", str(root))
    yield root
    mp.undo()


def test_cache_is_deterministic_and_complete(cache, tmp_path, monkeypatch):
    urdf = fast_render.lowpoly_fetch_urdf()
    assert urdf.is_file() and urdf.with_suffix(".srdf").is_file()
    assert fast_render.lowpoly_fetch_urdf() == urdf  # second call reuses the entry
    assert not [p for p in urdf.parent.parent.iterdir() if p.name.startswith(".tmp-")]
    tree = ET.parse(urdf)
    for kind in ("visual", "collision"):
        for mesh in tree.getroot().iter(kind):
            for m in mesh.iter("mesh"):
                assert (urdf.parent / m.get("filename")).is_file(), m.get("filename")
    # a second, independent generation writes the same bytes
    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path))
    other = fast_render.lowpoly_fetch_urdf()
    assert other != urdf
    for f in sorted((urdf.parent / "meshes").iterdir()):
        assert f.read_bytes() == (other.parent / "meshes" / f.name).read_bytes(), f.name


def test_decimation_keeps_shape_of_a_sphere():
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.1)  # 20480 faces
    v, f = fast_render.decimate(np.asarray(sphere.vertices), np.asarray(sphere.faces), fast_render.DecimationConfig())
    assert len(f) < 0.1 * len(sphere.faces)
    radii = np.linalg.norm(v, axis=1)
    assert np.abs(radii - 0.1).max() < 0.003


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match="face_fraction"):
        fast_render.decimation_config(face_fraction=0.0)


@pytest.fixture(scope="module")
def env_pair(cache):
    torch.set_num_threads(1)
    from workbench.scenes.make import make_env

    ref = make_env("pick", layout_seed=1, obs_mode="depth", robot_uids="fetch")
    fast = make_env("pick", layout_seed=1, obs_mode="depth", robot_uids=fast_render.LOWPOLY_UID)
    yield ref, fast
    ref.close()
    fast.close()


def test_lowpoly_depth_matches_reference(env_pair):
    ref, fast = env_pair
    tri = fast_render.visual_triangle_counts(fast)
    ref_tri = fast_render.visual_triangle_counts(ref)
    robot = lambda c: sum(v for k, v in c.items() if k != "scene")  # noqa: E731
    assert robot(tri) < robot(ref_tri) / 5
    rng = np.random.default_rng(3)
    within = total = robot_within = robot_total = 0
    for i in range(6):
        if i % 3 == 0:
            for env in (ref, fast):
                env.reset(seed=100 + i)
        state = fast_render.random_robot_state(ref, rng)
        for env in (ref, fast):
            fast_render.set_robot_state(env, state)
        a, b = fast_render.depth_images(ref), fast_render.depth_images(fast)
        masks = fast_render.robot_pixel_masks(ref)
        for k in fast_render.DEPTH_KEYS:
            assert a[k].shape == b[k].shape == (64, 64)
            ok = np.abs(a[k] - b[k]) <= 0.01
            within += ok.sum()
            total += ok.size
            robot_within += ok[masks[k]].sum()
            robot_total += masks[k].sum()
    assert robot_total > 500  # the poses do show the robot
    assert within / total >= 0.99
    assert robot_within / robot_total >= 0.95


def test_lowpoly_physics_is_identical_and_render_cheaper(env_pair):
    ref, fast = env_pair
    oa, _ = ref.reset(seed=7)
    ob, _ = fast.reset(seed=7)
    rng = np.random.default_rng(0)
    for _ in range(10):
        act = rng.uniform(-1, 1, 10).astype(np.float32)
        oa, *_ = ref.step(act)
        ob, *_ = fast.step(act)
    assert torch.equal(ref.unwrapped.agent.robot.get_qpos(), fast.unwrapped.agent.robot.get_qpos())
    for k in ("object_pos", "arm_qpos", "is_grasped"):
        assert torch.equal(oa[k], ob[k])

    def cpu_per_render(env, n=6):
        t = time.process_time()
        for _ in range(n):
            env.unwrapped.render_depth()
        return (time.process_time() - t) / n

    # ~10x apart when measured; 2x leaves room for a busy machine
    assert cpu_per_render(fast) < 0.5 * cpu_per_render(ref)
