"""Scripted experts: IK accuracy, navigation success on seeded start states, oracle plans."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import workbench.scenes.experts as E
from workbench.scenes.experts.ik import ArmIK, top_down_rotation
from workbench.scenes.experts.plans import TASK_PLANS
from workbench.scenes.tasks import TASK_MODES


@pytest.fixture(scope="module")
def env():
    e = gym.make(E.ANY_EPISODE_ENV_ID, obs_mode="state_dict")
    yield e
    e.close()


def test_ik_reaches_a_top_down_pose_in_the_simulator(env):
    import torch

    env.reset(seed=3, options={"layout_seed": 1, "episode": "pick"})
    u = env.unwrapped
    robot = u.agent.robot
    ik = ArmIK(robot)
    q = robot.get_qpos()[0].numpy().astype(np.float64)
    b = u.base_pose()
    target = np.array([b[0] + 0.55 * np.cos(b[2]), b[1] + 0.55 * np.sin(b[2]), 0.8])
    res = ik.solve(q, target, top_down_rotation(b[2] + np.pi / 2))
    assert res.converged
    q[ik.arm_index] = res.arm_qpos
    robot.set_qpos(torch.tensor(q[None], dtype=torch.float32))
    assert np.linalg.norm(u.finger_center() - target) < 0.01


@pytest.mark.parametrize("mode", ["nav_to_pick", "nav_to_place"])
def test_navigation_expert_succeeds_on_seeded_starts(env, mode):
    for s in range(2):
        env.reset(seed=500 + s, options={"layout_seed": 10 + s, "episode": mode})
        ex = E.make_expert(mode, E.NoiseConfig.diverse(), seed=s)
        ex.reset(env, seed=s)
        for _ in range(600):
            _, _, _, _, info = env.step(ex.act(env))
            if ex.done or ex.failed:
                break
        assert ex.done and bool(info["success"][0]), f"{mode} seed {s}"


#: (mode, start index) pairs seen to succeed with NoiseConfig.diverse(); seed 1000+i on layout i.
#: pick and place succeed on every start tried; the drawer modes are not yet at 95%
#: (see benchmarks/expert_success.py), so these pin starts that work as a regression check.
MANIPULATION_STARTS = [("pick", 0), ("place", 1), ("open_drawer", 3), ("pick_from_drawer", 0)]


@pytest.mark.parametrize("mode,start", MANIPULATION_STARTS)
def test_manipulation_expert_succeeds_and_ends_tucked(env, mode, start):
    env.reset(seed=1000 + start, options={"layout_seed": start, "episode": mode})
    ex = E.make_expert(mode, E.NoiseConfig.diverse(), seed=start)
    ex.reset(env, seed=start)
    info = {}
    for _ in range(600):
        a = ex.act(env)
        assert a.shape == (10,) and np.all(np.abs(a) <= 1)
        _, _, _, _, info = env.step(a)
        if ex.done or ex.failed:
            break
    assert ex.done and not ex.failed, f"{mode} start {start}: {getattr(ex, 'phase_log', '')}"
    assert bool(info["success"][0]), f"{mode} start {start}: sub-task check failed"


@pytest.mark.parametrize("mode,start", [("open_drawer", 3), ("pick_from_drawer", 0)])
def test_both_drawer_experts_square_the_base_up_to_the_cabinet_axis_before_they_close(env, mode, start):
    """open_drawer and pick_from_drawer start in front of the same cabinet: their bases turn the
    same way (onto the drawer axis), so a six-mode policy cannot run one mode's turn in the other."""
    from workbench.action_spec import wrap_angle

    env.reset(seed=1000 + start, options={"layout_seed": start, "episode": mode})
    u = env.unwrapped
    axis_yaw = wrap_angle(u.layout.cabinet.yaw + np.pi)
    ex = E.make_expert(mode, E.NoiseConfig.diverse(), seed=start)
    ex.reset(env, seed=start)
    for _ in range(600):
        a = ex.act(env)
        if a[9] < 0:  # the first close: the base has done its approach
            break
        env.step(a)
    assert a[9] < 0, f"{mode} start {start}: the expert never closed the gripper"
    assert abs(float(wrap_angle(u.base_pose()[2] - axis_yaw))) < 0.015


def _max_norm_distance_to_path(q: np.ndarray, waypoints: list[np.ndarray], n: int = 200) -> np.ndarray:
    """(T,) max-norm joint distance of each arm pose in ``q`` (T, 7) to the joint polyline."""
    pts = np.concatenate([a + (b - a) * np.linspace(0, 1, n)[:, None] for a, b in zip(waypoints, waypoints[1:])])
    return np.abs(pts[None] - q[:, None]).max(-1).min(-1)


def test_the_open_drawer_tuck_does_not_retrace_the_unfold_of_pick_from_drawer(env):
    """Both run in front of the same open drawer; a policy reading positions tells them apart
    only if the tuck after the handle stays off the unfold's joint path until open_drawer has
    succeeded (the arm within the tuck tolerance)."""
    from workbench.scenes.experts.manipulation import PRE_TUCK, TUCK_VIA
    from workbench.scenes.home_env import ARM_TUCKED
    from workbench.scenes.tasks import ARM_TOL

    env.reset(seed=1003, options={"layout_seed": 3, "episode": "open_drawer"})
    ex = E.make_expert("open_drawer", E.NoiseConfig(), seed=3)
    ex.reset(env, seed=3)
    u, released, after_release = env.unwrapped, False, []
    for _ in range(700):
        _, _, _, _, info = env.step(ex.act(env))
        released = released or (u.drawer_opening() > 0.2 and not u.holding_handle())
        if released and u.arm_error(ARM_TUCKED) >= ARM_TOL:
            after_release.append(u.arm_qpos().copy())
        if ex.done or ex.failed:
            break
    assert ex.done and bool(info["success"][0]), ex.phase_log
    unfold = [ARM_TUCKED, TUCK_VIA, PRE_TUCK]  # pick_from_drawer's way out of the tuck
    assert len(after_release) > 50
    assert _max_norm_distance_to_path(np.array(after_release), unfold).min() > 0.2


def test_expert_actions_are_in_range_and_seeded(env):
    acts = []
    for _ in range(2):
        env.reset(seed=7, options={"layout_seed": 2, "episode": "nav_to_pick"})
        ex = E.make_expert("nav_to_pick", E.NoiseConfig.diverse(), seed=1)
        ex.reset(env, seed=7)
        acts.append(np.array([ex.act(env) for _ in range(5) if env.step(np.zeros(10)) is not None]))
    assert acts[0].shape == (5, 10) and np.all(np.abs(acts[0]) <= 1)
    np.testing.assert_array_equal(acts[0], acts[1])


def test_task_plans_follow_the_task_modes():
    for task, plan in TASK_PLANS.items():
        assert plan.sequence(1) == list(TASK_MODES[task])
        assert plan.sequence(3)[-4:] == ["nav_to_pick", "pick", "nav_to_place", "place"]


def test_unknown_mode_is_a_one_line_error():
    with pytest.raises(ValueError, match="unknown behaviour mode"):
        E.make_expert("fly")


def test_pick_expert_starts_its_descent_off_axis_and_still_grasps(env):
    """With ``approach_offset`` the pregrasp lands across the approach axis by the episode's
    radius, and the straight descent closes that gap to the grasp."""
    from workbench.scenes.experts.manipulation import PREGRASP

    env.reset(seed=1000, options={"layout_seed": 0, "episode": "pick"})
    ex = E.make_expert("pick", dataclasses.replace(E.NoiseConfig.diverse(), approach_offset=0.08), seed=0)
    for s in range(20):  # an episode whose offset is well above the 2 cm the check allows
        ex.reset(env, seed=s)
        if ex._pre_radius > 0.05:
            break
    off_axis, info = None, {}
    for _ in range(600):
        phase = ex.phases[min(ex.index, len(ex.phases) - 1)].name
        if phase == "descend" and off_axis is None:
            axis = ex.grasp_rotation[:, 0]
            rel = env.unwrapped.finger_center() - (ex.grasp_point - axis * PREGRASP)
            off_axis = float(np.linalg.norm(rel - (rel @ axis) * axis))
        _, _, _, _, info = env.step(ex.act(env))
        if ex.done or ex.failed:
            break
    assert off_axis is not None and abs(off_axis - ex._pre_radius) < 0.02, (off_axis, ex._pre_radius)
    assert ex.done and bool(info["success"][0]), ex.phase_log


def test_open_drawer_expert_squares_up_while_the_arm_unfolds(env):
    """The approach turns, drives and unfolds the arm in one phase: from the first step every
    turn label is the P-control of the yaw error still to turn (no switch from a turn to a
    drive at the turn's tolerance), and the base is squared up to the cabinet axis before the
    handle grasp is planned."""
    from workbench.action_spec import OMEGA_SCALE, wrap_angle

    env.reset(seed=1003, options={"layout_seed": 3, "episode": "open_drawer"})
    u = env.unwrapped
    axis_yaw = wrap_angle(u.layout.cabinet.yaw + np.pi)
    ex = E.make_expert("open_drawer", E.NoiseConfig(), seed=3)
    ex.reset(env, seed=3)
    turns, arm_moves = [], []
    while ex.phases[ex.index].name != "plan handle grasp":
        err = wrap_angle(axis_yaw - u.base_pose()[2])
        approaching = ex.phases[ex.index].name == "square up, set distance"
        a = ex.act(env)
        if approaching and abs(err) > 0.006:
            turns.append((err, a[1]))
        arm_moves.append(np.abs(a[2:9]).max())
        env.step(a)
        assert not ex.failed and len(arm_moves) < 300, ex.phase_log
    assert len(turns) > 3, "the start should need a turn"
    for err, omega in turns:  # the label is the turn's P-control at every step that needs one
        assert (
            np.sign(omega) == np.sign(err) and abs(omega * OMEGA_SCALE) > 0.9 * min(3 * abs(err), 1.2 * ex.speed) - 1e-3
        )
    assert max(arm_moves[:5]) > 0.1, "the arm unfolds while the base still turns"
    assert abs(wrap_angle(axis_yaw - u.base_pose()[2])) < 0.01


@pytest.mark.parametrize(
    "mode,phase,next_phase", [("open_drawer", "pregrasp", "reach handle"), ("place", "above target", "lower")]
)
def test_base_comes_back_to_its_mark_under_the_moving_arm(env, mode, phase, next_phase):
    """Through the arm phase the base holds its mark (the cabinet axis; facing the place target
    at the reach distance): bursts push it off while the arm moves, every label brings it back
    (the P-control of the yaw error, and of the distance for place), and the next phase starts
    with the base on its mark again."""
    from workbench.action_spec import OMEGA_SCALE, V_SCALE, wrap_angle
    from workbench.scenes.experts.manipulation import REACH

    env.reset(seed=1003, options={"layout_seed": 3, "episode": mode})
    u = env.unwrapped

    def errors():  # (yaw error, distance error) of the base against its mark
        b = u.base_pose()
        if mode == "open_drawer":
            return wrap_angle(u.layout.cabinet.yaw + np.pi - b[2]), 0.0
        t = u.target_world()
        return (wrap_angle(np.arctan2(t[1] - b[1], t[0] - b[0]) - b[2]), float(np.linalg.norm(t[:2] - b[:2])) - REACH)

    noise = E.NoiseConfig(perturb_std=0.3, perturb_rate=0.1, hold_turn_scale=0.5)
    ex = E.make_expert(mode, noise, seed=3)
    ex.reset(env, seed=3)
    held, pushed = [], 0
    while ex.phases[ex.index].name != next_phase:
        err, rem = errors()
        holding = ex.phases[ex.index].name == phase
        a = ex.act(env)
        if holding:
            pushed += abs(a[1] - ex.label[1]) > 1e-6
            if abs(err) > 0.006:
                held.append((err, ex.label[1], rem, ex.label[0]))
        env.step(a)
        assert not ex.failed and ex.steps < 600, ex.phase_log
    assert pushed > 0, "the turn rate is perturbed while the arm moves"
    assert len(held) > 3, "the bursts should turn the base off its mark"
    for err, omega, rem, v in held:
        assert (
            np.sign(omega) == np.sign(err) and abs(omega * OMEGA_SCALE) > 0.9 * min(3 * abs(err), 1.2 * ex.speed) - 1e-3
        )
        if mode == "place" and abs(rem) > 0.004:
            assert np.sign(v) == np.sign(rem) and abs(v * V_SCALE) > 0.9 * min(2 * abs(rem), 0.3 * ex.speed) - 1e-3
    err, rem = errors()
    assert abs(err) < 0.01 and abs(rem) < 0.01


def test_navigation_bursts_push_the_carried_arm_and_the_labels_pull_it_back(env):
    """With ``carry_arm_scale`` the navigation expert's executed arm deltas get a share of the
    burst while the labels stay the hold-tucked P-control (towards the tuck), and the drive ends
    only with the arm back within ARM_SETTLED of the tuck."""
    from workbench.scenes.experts.base import arm_error, wrapped_error
    from workbench.scenes.experts.navigation import ARM_SETTLED
    from workbench.scenes.home_env import ARM_TUCKED

    env.reset(seed=1005, options={"layout_seed": 2, "episode": "nav_to_place"})
    u = env.unwrapped
    ex = E.make_expert("nav_to_place", E.NoiseConfig(perturb_std=0.3, perturb_rate=0.1, carry_arm_scale=0.5), seed=4)
    ex.reset(env, seed=4)
    pushed = corrected = 0
    while not ex.done:
        err = wrapped_error(ARM_TUCKED, u.arm_qpos())
        a = ex.act(env)
        pushed += bool(np.abs(a[2:9] - ex.label[2:9]).max() > 1e-6)
        if np.abs(err).max() > 0.02:  # off the tuck: the label points back to it
            corrected += 1
            assert float(ex.label[2:9] @ err) > 0
        env.step(a)
        assert not ex.failed and ex.steps < 600
    assert pushed > 0 and corrected > 0
    assert arm_error(env, ARM_TUCKED) < ARM_SETTLED


def test_the_oracle_hands_over_where_the_one_mode_check_holds(env):
    """In a full task, each scripted expert finishes where mode_success (the check the sub-task
    envs end on, and the oracle-BC plan hands over on) holds for the mode it ran."""
    from workbench.scenes.subtasks import mode_start, mode_success

    env.reset(seed=7, options={"layout_seed": 2, "episode": "nav-pick-nav-place"})
    u = env.unwrapped
    oracle = E.OracleComposition(TASK_PLANS["nav-pick-nav-place"], noise=None, seed=0)
    oracle.reset(env, seed=0)
    starts = {0: mode_start(u, oracle.current_mode)}
    handed_over = []
    for _ in range(2000):
        before = oracle.index
        action = oracle.act(env)  # decides on the current state: an expert that is done hands over here
        for i in range(before, min(oracle.index, len(oracle.sequence))):
            assert mode_success(u, starts[i]), f"{oracle.sequence[i]} handed over before its check held"
            handed_over.append(oracle.sequence[i])
        if not oracle.done and oracle.index not in starts:
            starts[oracle.index] = mode_start(u, oracle.current_mode)
        if oracle.done or oracle.failed:
            break
        env.step(action)
    assert not oracle.failed
    assert handed_over == ["nav_to_pick", "pick", "nav_to_place", "place"]
    assert not mode_success(u, mode_start(u, "place"))  # a fresh place start is not already done
