"""The workbench envs: make/reset/step, observation contract, action bounds, seeding, success,
drawer, chained targets, layout splits and bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from in_process import run_cli

import workbench.scenes  # noqa: F401  (registers the envs)
from workbench.obs_spec import STATE_DIMS, STATE_SPEC
from workbench.scenes.home_env import HOLD_OFFSET_MAX, HOLD_OFFSET_OPTION, OPEN_DRAWER_OPTION
from workbench.scenes.layout import DRAWER_TRAVEL, TRAIN_LAYOUTS, UNSEEN_LAYOUTS, generate_layout
from workbench.scenes.make import make_env
from workbench.scenes.tasks import OPEN_MIN, SUBTASK_ENV_IDS, TASK_ENV_IDS

ZERO = np.zeros(10, np.float32)
RELEASE = np.r_[np.zeros(9), 1.0].astype(np.float32)


@pytest.fixture(scope="module")
def depth_env():
    env = make_env("nav-pick-nav-place", layout_seed=1, obs_mode="depth", depth_resolution=32)
    yield env
    env.close()


@pytest.fixture(scope="module")
def place_env():
    env = make_env("place", layout_seed=2, obs_mode="state_dict")
    yield env
    env.close()


@pytest.mark.parametrize("name", sorted(TASK_ENV_IDS) + sorted(SUBTASK_ENV_IDS))
def test_every_env_makes_resets_and_steps(name):
    env = make_env(name, layout_seed=4, obs_mode="state_dict")
    try:
        obs, info = env.reset(seed=3)
        for _ in range(3):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert set(obs) == set(STATE_SPEC)
        assert reward.shape == (1,)
        assert {"success", "task_success", "targets_done", "is_grasped"} <= set(info)
        u = env.unwrapped
        assert u.layout.is_free(u.base_pose()[:2], radius=0.25), "robot starts inside an obstacle"
    finally:
        env.close()


def test_depth_observation_contract(depth_env):
    obs, _ = depth_env.reset(seed=0)
    shapes = {k: (tuple(v.shape), v.dtype) for k, v in obs.items()}
    expected = {k: ((1, dim), torch.float32) for k, dim in STATE_DIMS.items()}
    expected.update(head_depth=((1, 32, 32), torch.float32), hand_depth=((1, 32, 32), torch.float32))
    assert shapes == expected
    for key in ("head_depth", "hand_depth"):
        d = obs[key]
        assert float(d.min()) >= 0 and float(d.max()) <= depth_env.unwrapped.max_depth
        assert float(d.std()) > 0.01, f"{key} is flat: the camera sees nothing"


def test_object_and_target_are_in_the_base_frame(place_env):
    obs, _ = place_env.reset(seed=5)
    u = place_env.unwrapped
    x, y, yaw = u.base_pose()
    rel = u.target_world()[:2] - np.array([x, y])
    expected = np.array([np.cos(yaw) * rel[0] + np.sin(yaw) * rel[1], -np.sin(yaw) * rel[0] + np.cos(yaw) * rel[1]])
    np.testing.assert_allclose(obs["target_pos"][0, :2].numpy(), expected, atol=1e-3)
    # place starts facing the target's receptacle, the target ahead of the robot
    assert obs["target_pos"][0, 0] > 0.3


def test_action_space_and_bounds(place_env):
    space = place_env.unwrapped.single_action_space
    assert space.shape == (10,) and np.all(space.low == -1) and np.all(space.high == 1)
    place_env.reset(seed=0)
    u = place_env.unwrapped
    q0 = u.arm_qpos()
    big = np.zeros(10, np.float32)
    big[2] = 50.0  # far out of bounds: clipped to one 0.1 rad step of shoulder_pan
    for _ in range(3):
        place_env.step(big)
    assert abs((u.arm_qpos() - q0)[0]) < 0.35
    with pytest.raises(ValueError, match="10 numbers"):
        place_env.step(np.zeros(13, np.float32))


def test_base_velocity_moves_the_robot_forward():
    env = make_env("nav_to_place", layout_seed=2, obs_mode="state_dict")
    try:
        env.reset(seed=4)
        u = env.unwrapped
        b0 = u.base_pose()
        for _ in range(4):
            env.step(np.r_[0.3, np.zeros(9)].astype(np.float32))
        b1 = u.base_pose()
        forward = (b1[:2] - b0[:2]) @ np.array([np.cos(b0[2]), np.sin(b0[2])])
        assert forward > 0.02
    finally:
        env.close()


def test_velocities_say_which_way_the_base_and_arm_move():
    """base_vel is in the base's own frame (forward, left, yaw rate) and arm_qvel follows the
    commanded joint: the keys that tell an arm tucking from the same arm unfolding."""
    env = make_env("nav_to_place", layout_seed=2, obs_mode="state_dict")
    try:
        obs, _ = env.reset(seed=4)
        assert not obs["base_vel"].abs().gt(1e-3).any() and not obs["arm_qvel"].abs().gt(1e-3).any()
        for _ in range(4):
            obs, *_ = env.step(np.r_[0.3, np.zeros(9)].astype(np.float32))
        v = obs["base_vel"][0].numpy()
        assert v[0] > 0.05 and abs(v[1]) < 0.2 * v[0] and abs(v[2]) < 0.05
        turn = np.zeros(10, np.float32)
        turn[1] = -0.5
        for _ in range(6):
            obs, *_ = env.step(turn)
        assert obs["base_vel"][0, 2] < -0.05  # clockwise
        lift = np.zeros(10, np.float32)
        lift[3] = -1.0  # shoulder_lift up
        for _ in range(3):
            obs, *_ = env.step(lift)
        qv = obs["arm_qvel"][0].numpy()
        assert qv[1] < -0.1 and abs(qv[1]) == np.abs(qv).max()
    finally:
        env.close()


def test_same_seed_same_observations(place_env):
    def rollout(seed):
        obs, _ = place_env.reset(seed=seed)
        out = [obs["target_pos"].clone()]
        rng = np.random.default_rng(0)
        for _ in range(5):
            obs, *_ = place_env.step(rng.uniform(-1, 1, 10).astype(np.float32))
            out.append(torch.cat([obs["object_pos"], obs["arm_qpos"]], 1))
        return out

    a, b, c = rollout(7), rollout(7), rollout(8)
    assert all(torch.equal(x, y) for x, y in zip(a, b))
    assert not torch.equal(a[0], c[0])


def test_object_on_target_gives_success_and_reward(place_env):
    place_env.reset(seed=1)
    u = place_env.unwrapped
    _, r, term, _, info = place_env.step(RELEASE)  # open the gripper: released away from the target
    assert float(r[0]) == 0 and not bool(info["task_success"][0])
    # elsewhere: on the floor far from the target
    u.set_object_pose(u.target_world() + np.array([0.5, 0.5, 0]))
    _, r, _, _, info = place_env.step(RELEASE)
    assert float(r[0]) == 0 and not bool(info["success"][0])
    u.set_object_pose(u.target_world())
    _, r, term, _, info = place_env.step(RELEASE)
    assert float(r[0]) == 1.0 and bool(info["success"][0]) and bool(term[0])


def test_holding_blocks_success(place_env):
    """The object held at the target is not placed: success needs the release."""
    place_env.reset(seed=2)
    u = place_env.unwrapped
    assert u.is_holding()
    grip = np.r_[np.zeros(9), -1.0].astype(np.float32)
    u.set_object_pose(u.target_world())
    _, r, _, _, info = place_env.step(grip)
    assert float(r[0]) == 0 and bool(info["is_grasped"][0])


def test_a_restored_snapshot_holds_the_object_again_where_it_was(place_env):
    """Branching (workbench/runners/branches.py): let go after a snapshot, restore, and the world,
    the grasp, the task's count and the step count are back."""
    place_env.reset(seed=3)
    u = place_env.unwrapped
    for _ in range(5):
        place_env.step(np.r_[0.2, 0, 0.3, 0, 0, 0, 0, 0, 0, -1.0].astype(np.float32))
    snap = u.snapshot()
    obj, qpos, elapsed = u.object_world().copy(), u.agent.robot.get_qpos().clone(), int(u.elapsed_steps[0])
    for _ in range(10):
        place_env.step(RELEASE)
    assert not u.is_holding() and np.linalg.norm(u.object_world() - obj) > 1e-3
    u.restore(snap)
    assert u.is_holding() and np.allclose(u.object_world(), obj, atol=1e-6)
    assert torch.allclose(u.agent.robot.get_qpos(), qpos) and int(u.elapsed_steps[0]) == elapsed
    moved = u.object_world().copy()
    place_env.step(np.r_[0.5, 0, np.zeros(7), -1.0].astype(np.float32))  # driving on: held in the hand
    assert u.is_holding() and np.linalg.norm(u.object_world() - moved) > 1e-3


def test_start_variations_change_only_the_grip_and_the_drawer(place_env):
    """The reset options that widen the place starts (the hand-over of a learned pick, the drawer
    the longest task leaves open) move the held object off the finger centre and open the drawer,
    draw from their own generator (the rest of the start is the same) and stay rigid in the hand."""

    def start(options):
        place_env.reset(seed=4, options=options)
        u = place_env.unwrapped
        offset = u.gripper_rotation().T @ (u.object_world() - u.finger_center())
        return u, offset, u.base_pose().copy(), u.target_world(), u.drawer_opening()

    u, offset, base, target, drawer = start({})
    assert np.linalg.norm(offset) < 1e-4 and drawer == 0.0
    u, moved, base2, target2, drawer2 = start({HOLD_OFFSET_OPTION: 0.02, OPEN_DRAWER_OPTION: 1.0})
    assert 0.005 < np.linalg.norm(moved) <= HOLD_OFFSET_MAX + 1e-6
    assert OPEN_MIN - 1e-6 <= drawer2 <= DRAWER_TRAVEL + 1e-6
    assert np.array_equal(base, base2) and np.array_equal(target, target2) and u.is_holding()
    for _ in range(5):
        place_env.step(np.r_[0.3, 0, 0.2, 0, 0, 0, 0, 0, 0, -1.0].astype(np.float32))
    assert np.allclose(u.gripper_rotation().T @ (u.object_world() - u.finger_center()), moved, atol=2e-3)
    with pytest.raises(ValueError, match=HOLD_OFFSET_OPTION):
        place_env.reset(seed=4, options={HOLD_OFFSET_OPTION: 0.5})


def test_only_the_path_of_the_next_navigation_is_read(place_env):
    """The pick path is read while the object is not held, the place path while it is; the other
    reads "arrived", and a path is planned afresh when it becomes active, so the path keys say
    where the robot is, not where its episode began."""
    from workbench.scenes.tasks import INACTIVE_PATH_GOAL, INACTIVE_PATH_WAYPOINT

    def path_keys(obs):
        return {k: np.asarray(obs[k][0]) for k in ("pick_goal", "pick_waypoint", "place_goal", "place_waypoint")}

    obs, _ = place_env.reset(seed=3)
    u = place_env.unwrapped
    keys = path_keys(obs)
    assert u.is_holding()
    np.testing.assert_allclose(keys["pick_goal"], INACTIVE_PATH_GOAL)
    np.testing.assert_allclose(keys["pick_waypoint"], INACTIVE_PATH_WAYPOINT)
    assert keys["place_waypoint"][2] < 0.2  # the place start stands at the place stand pose
    for _ in range(5):
        obs, *_ = place_env.step(RELEASE)
    assert not u.is_holding()
    keys = path_keys(obs)
    np.testing.assert_allclose(keys["place_goal"], INACTIVE_PATH_GOAL)
    np.testing.assert_allclose(keys["place_waypoint"], INACTIVE_PATH_WAYPOINT)
    # the pick path, active now, starts where the robot stands: the lookahead point is at most
    # NAV_LOOKAHEAD_M ahead of the base
    from workbench.obs_spec import NAV_LOOKAHEAD_M

    assert np.linalg.norm(keys["pick_waypoint"][:2]) <= NAV_LOOKAHEAD_M + 0.1


@pytest.mark.parametrize("mode", ["place", "nav_to_place"])
def test_physical_grasp_start_states_already_hold(mode):
    """Start states that begin holding must hold through friction alone from the first
    observation, and keep holding while the gripper stays closed."""
    env = make_env(mode, layout_seed=0, obs_mode="state_dict", grasp_mode="physical")
    try:
        obs, _ = env.reset(seed=7)
        assert env.unwrapped.is_holding() and float(obs["is_grasped"][0, 0]) == 1.0
        closed = np.r_[np.zeros(9), -1.0].astype(np.float32)
        for _ in range(20):
            obs, *_ = env.step(closed)
        assert env.unwrapped.is_holding() and float(obs["is_grasped"][0, 0]) == 1.0
    finally:
        env.close()


def test_a_magically_held_object_leaves_the_tucked_arm_where_it_was(place_env):
    """Held (magic grasp), the object neither weighs on the arm nor is squeezed by the fingers: under
    zero arm deltas the tucked arm stays as still as an empty-handed one (it crept 0.014 rad / 100
    steps before), and on release it weighs and collides again."""
    import sapien.physx as physx

    from workbench.scenes.experts.base import wrapped_error
    from workbench.scenes.home_env import ARM_TUCKED, FINGER_COLLISION_BIT

    obs, _ = place_env.reset(seed=5)
    u = place_env.unwrapped
    body = u.obj._objs[0].find_component_by_type(physx.PhysxRigidDynamicComponent)
    assert u.is_holding() and body.disable_gravity
    assert all(shape.collision_groups[2] & FINGER_COLLISION_BIT for shape in body.collision_shapes)
    closed = np.r_[np.zeros(9), -1.0].astype(np.float32)
    settled = None
    for t in range(200):
        place_env.step(closed)
        if t == 20:
            settled = wrapped_error(ARM_TUCKED, u.arm_qpos())
    assert u.is_holding()
    assert np.abs(wrapped_error(ARM_TUCKED, u.arm_qpos()) - settled).max() < 2e-3
    place_env.step(RELEASE)
    assert not u.is_holding() and not body.disable_gravity
    assert not any(shape.collision_groups[2] & FINGER_COLLISION_BIT for shape in body.collision_shapes)


def test_drawer_opens_when_its_joint_is_driven():
    env = make_env("open_drawer", layout_seed=3, obs_mode="state_dict")
    try:
        env.reset(seed=0)
        u = env.unwrapped
        assert u.drawer_opening() == pytest.approx(0.0, abs=1e-4)
        joint = u.home.drawer_joint
        joint.set_drive_properties(stiffness=2000.0, damping=200.0)
        joint.set_drive_target(torch.tensor([0.3]))
        for _ in range(40):
            env.step(ZERO)
        assert u.drawer_opening() > 0.25
        obj_in_drawer = u.object_world()
        cab = u.layout.cabinet
        # the object rides along in the tray
        assert (obj_in_drawer[:2] - cab.center_xy) @ cab.front > 0.1
    finally:
        env.close()


def test_chained_targets_issue_a_new_target_without_reset():
    env = make_env("place", layout_seed=2, obs_mode="state_dict", num_targets=2)
    try:
        env.reset(seed=3)
        u = env.unwrapped
        env.step(RELEASE)
        first = u.target_world()
        u.set_object_pose(first)
        _, r, term, _, info = env.step(RELEASE)
        assert float(r[0]) == 1 and int(info["targets_done"][0]) == 1
        assert not bool(term[0]) and not bool(info["task_success"][0])
        second = u.target_world()
        assert np.linalg.norm(second[:2] - first[:2]) > 0.2
        u.set_object_pose(second)
        _, r, term, _, info = env.step(RELEASE)
        assert float(r[0]) == 1 and int(info["targets_done"][0]) == 2 and bool(term[0])
    finally:
        env.close()


def test_layout_and_episode_seeds_are_separate(place_env):
    place_env.reset(seed=0, options={"layout_seed": 2})
    u = place_env.unwrapped
    walls = [w.center.copy() for w in u.layout.walls]
    t0 = u.target_world()
    place_env.reset(seed=1)
    assert np.array_equal(np.stack(walls), np.stack([w.center for w in u.layout.walls]))
    assert not np.allclose(t0, u.target_world())


def test_layout_splits_are_disjoint_and_layouts_differ():
    assert set(range(TRAIN_LAYOUTS.start, TRAIN_LAYOUTS.start + 10)).isdisjoint(UNSEEN_LAYOUTS)
    assert TRAIN_LAYOUTS.stop <= UNSEEN_LAYOUTS.start
    a, b = generate_layout(0), generate_layout(UNSEEN_LAYOUTS.start)
    assert not np.allclose(a.extent, b.extent)
    again = generate_layout(0)
    assert np.array_equal(a.occupancy, again.occupancy)


def test_every_layout_has_reachable_stand_poses():
    from scipy.ndimage import label

    for seed in range(20):
        lay = generate_layout(seed)
        assert 2 <= len(lay.rooms) <= 4 and 2 <= len(lay.receptacles) <= 4
        assert 0.3 <= lay.cabinet.tray_height <= 0.55
        assert all(0.5 <= r.height <= 0.75 for r in lay.receptacles)
        comp, _ = label(~lay.inflated())
        poses = [r.stand_pose(r.center_xy) for r in lay.receptacles] + [lay.cabinet.open_stand_pose()]
        ids = {int(comp[tuple(lay.to_cell(p[:2]))]) for p in poses}
        assert 0 not in ids and len(ids) == 1, f"layout {seed}: stand poses not in one free component"


def test_the_depth_only_shader_gives_the_minimal_packs_depth_bit_for_bit():
    """Both packs in the same states along an oracle place episode (the hidden target marker, the
    held object and its release in view): every depth pixel equal (workbench/scenes/sensors.py)."""
    from workbench.scenes.experts import make_expert

    envs = {s: make_env("place", layout_seed=3, depth_resolution=32, depth_shader=s) for s in ("depth-only", "minimal")}
    try:
        obs = {s: e.reset(seed=200_000_001)[0] for s, e in envs.items()}
        expert = make_expert("place", seed=1)
        expert.reset(envs["depth-only"].unwrapped, seed=1)
        success = False
        for _ in range(300):
            for key in ("head_depth", "hand_depth"):
                assert torch.equal(obs["depth-only"][key], obs["minimal"][key]), key
            if success:
                break
            action = expert.act(envs["depth-only"].unwrapped)
            steps = {s: e.step(action) for s, e in envs.items()}
            obs = {s: out[0] for s, out in steps.items()}
            success = bool(steps["depth-only"][4]["success"].item())
        assert success  # the whole episode, to the release
        assert (obs["depth-only"]["head_depth"] < 4.0).any()  # the cameras saw the scene, not only "no hit"
    finally:
        for e in envs.values():
            e.close()


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(layout_seed=-1), "layout_seed"),
        (dict(depth_resolution=0), "depth_resolution"),
        (dict(num_targets=0), "num_targets"),
        (dict(depth_shader="default"), "depth_shader"),
    ],
)
def test_bad_arguments_name_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        make_env("place", obs_mode="state_dict", **kwargs)


def test_unknown_task_is_a_one_line_error():
    with pytest.raises(ValueError, match="unknown task"):
        make_env("nav-fly", obs_mode="state_dict")


def test_scene_cli_rejects_bad_input_with_one_line_error():
    proc = run_cli("scene", "--layout-seed", "-3")
    assert proc.returncode != 0
    lines = [line for line in proc.stderr.strip().splitlines() if line.strip()]
    assert lines[-1].startswith("workbench: error:") and "--layout-seed" in lines[-1]
