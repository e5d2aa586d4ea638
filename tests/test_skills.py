"""Per-mode evaluation, the observation spec, one gripper command per chunk, and the skills table."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from eval_fixtures import make_tiny_baselines, make_tiny_run

from workbench.experiments.skills import SKILL_METHODS, cell_summary, run_skills, skills_markdown
from workbench.models.policy.model import one_gripper_command
from workbench.obs_spec import SCAN_BEAMS, SCAN_RANGE_M, STATE_DIMS, STATE_KEYS
from workbench.presets import MODE_MAX_STEPS
from workbench.reporting.rates import wilson_interval
from workbench.runners.evaluation import MODES, EvalSpec, evaluate_method

torch.set_num_threads(1)


def test_one_gripper_command_keeps_the_switch_step_and_drops_lone_flips():
    chunks = torch.zeros(6, 8, 10)
    chunks[0, :, 9] = -0.9
    chunks[0, 3, 9] = 0.2  # one sampled flip inside a closed chunk: stays closed
    chunks[1, :5, 9], chunks[1, 5:, 9] = 0.7, -0.8  # the demo's close at step 5 stays at step 5
    chunks[2, :7, 9], chunks[2, 7:, 9] = -0.7, 0.8  # a lone flip at the end (a carrying hand): no opening
    chunks[3, :6, 9], chunks[3, 6:, 9] = 0.5, -0.5  # two steps after the switch: the switch stays
    chunks[4, :, 9] = torch.tensor([0.7, 0.7, 0.7, -0.1, 0.7, -0.8, -0.8, -0.8])  # 1-1 tie: the later switch
    chunks[5, :, 0] = 0.5  # other dimensions untouched
    out = one_gripper_command(chunks)
    assert out[0, :, 9].tolist() == [-1.0] * 8
    assert out[1, :, 9].tolist() == [1.0] * 5 + [-1.0] * 3
    assert out[2, :, 9].tolist() == [-1.0] * 8
    assert out[3, :, 9].tolist() == [1.0] * 6 + [-1.0] * 2
    assert out[4, :, 9].tolist() == [1.0] * 5 + [-1.0] * 3
    torch.testing.assert_close(out[..., :9], chunks[..., :9])
    for row in out[..., 9]:  # at most one switch in every chunk
        assert int((row[1:] != row[:-1]).sum()) <= 1


def test_base_deadband_zeroes_only_small_base_commands():
    from workbench.models.policy.model import base_deadband

    chunks = torch.zeros(2, 8, 10)
    chunks[0, :, 0], chunks[0, :, 1] = 0.003, -0.002  # a sampled near-zero base beside a still-base label
    chunks[1, :, 0], chunks[1, :, 1] = -0.3, 0.006  # a drive and the squaring-up's last turn stay
    chunks[..., 2:9] = 0.001  # arm deltas are never touched, however small
    out = base_deadband(chunks, 0.004)
    assert (out[0, :, :2] == 0).all()
    torch.testing.assert_close(out[1, :, :2], chunks[1, :, :2])
    torch.testing.assert_close(out[..., 2:], chunks[..., 2:])
    with pytest.raises(ValueError, match="base_deadband"):
        from workbench.models.policy import FlowPolicyConfig

        FlowPolicyConfig(base_deadband=-0.1)


def test_policy_samples_carry_one_gripper_command(tmp_path):
    from workbench.models.policy import FlowMatchingPolicy

    run = make_tiny_run(tmp_path / "run", aggregations=())
    policy = FlowMatchingPolicy.from_checkpoint(run)
    from eval_fixtures import synthetic_episodes

    ep = synthetic_episodes(1)[0]
    obs = {k: torch.as_tensor(v[None, :2]) for k, v in ep.obs.items()}
    g = policy.sample(obs, 16, generator=torch.Generator().manual_seed(0))[..., 9]
    assert set(g.unique().tolist()) <= {-1.0, 1.0}
    assert ((g[..., 1:] != g[..., :-1]).sum(-1) <= 1).all()  # at most one switch in each chunk
    policy.config.gripper_per_chunk = False
    raw = policy.sample(obs, 16, generator=torch.Generator().manual_seed(0))[..., 9]
    assert ((raw[..., 1:] >= 0) != (raw[..., :-1] >= 0)).sum(-1).max() > 1


def test_env_observation_spec_relative_vectors_and_scan():
    from workbench.scenes.make import make_env

    env = make_env("pick", layout_seed=3, obs_mode="state_dict")
    try:
        obs, _ = env.reset(seed=11)
        assert {k: tuple(v.shape) for k, v in obs.items()} == {k: (1, d) for k, d in STATE_DIMS.items()}
        o = {k: v[0].numpy() for k, v in obs.items()}
        np.testing.assert_allclose(o["object_rel_tcp"], o["object_pos"] - o["tcp_pos"], atol=1e-5)
        np.testing.assert_allclose(o["target_rel_object"], o["target_pos"] - o["object_pos"], atol=1e-5)
        np.testing.assert_allclose(o["target_rel_tcp"], o["target_pos"] - o["tcp_pos"], atol=1e-5)
        np.testing.assert_allclose(o["handle_rel_tcp"], o["handle_pos"] - o["tcp_pos"], atol=1e-5)
        scan = o["base_scan"]
        assert scan.shape == (SCAN_BEAMS,) and scan.min() >= 0.3 and scan.max() <= SCAN_RANGE_M
        # a pick starts in front of the receptacle: the beam straight ahead hits it within ~0.6 m
        assert scan[0] < 0.6, scan[:4]
    finally:
        env.close()


def test_old_dataset_and_checkpoint_name_the_missing_key(tmp_path):
    from workbench.data.episodes import validate_obs_keys
    from workbench.models.policy import FlowPolicyConfig

    obs = {
        "object_pos": np.zeros((3, 3)),
        "target_pos": np.zeros((3, 3)),
        "arm_qpos": np.zeros((3, 7)),
        "is_grasped": np.zeros((3, 1)),
    }
    first_missing = next(k for k in STATE_KEYS if k not in obs)  # in the default inputs' order: tcp_pos
    with pytest.raises(ValueError, match=f"old.h5:traj_0: observation key '{first_missing}' missing"):
        validate_obs_keys(obs, None, "old.h5:traj_0")
    old = FlowPolicyConfig().to_dict()
    del old["state_keys"]
    with pytest.raises(ValueError, match="'state_keys'"):
        FlowPolicyConfig.from_dict(old)
    with pytest.raises(ValueError, match="unknown state key"):
        FlowPolicyConfig(state_keys=("object_pos", "no_such_key"))


@pytest.mark.parametrize("mode", ["place", "open_drawer"])
def test_a_solved_sub_task_counts_as_success(mode, tmp_path):
    """The oracle expert solves the sub-task; ManiSkill terminates on info['success'] while
    task_success stays false in a Sub* env: the record must still say success."""
    spec = EvalSpec(
        task=mode, method="oracle-expert", seeds=[0], episodes=1, max_steps=MODE_MAX_STEPS, num_layouts=1, scale="smoke"
    )
    res = evaluate_method(spec, tmp_path, progress=False)
    rec = res["episodes"][0]
    assert rec["success"] and rec["failure_reason"] is None, rec
    assert rec["steps"] < MODE_MAX_STEPS


def test_failed_mode_episode_records_the_sub_task_reason(tmp_path):
    run = make_tiny_baselines(make_tiny_run(tmp_path / "run"))
    for mode, words in (("pick", "grasped"), ("nav_to_pick", "stand pose")):
        spec = EvalSpec(task=mode, method="single", seeds=[0], episodes=1, max_steps=5, num_layouts=1, scale="smoke")
        res = evaluate_method(spec, run, progress=False)
        rec = res["episodes"][0]
        assert not rec["success"] and words in rec["failure_reason"], rec["failure_reason"]


def test_wilson_interval_and_cell_summary():
    lo, hi = wilson_interval(45, 50)
    assert lo == pytest.approx(78.6, abs=0.2) and hi == pytest.approx(95.7, abs=0.2)
    assert wilson_interval(0, 50)[0] == 0.0 and wilson_interval(50, 50)[1] == 100.0
    res = {
        "episodes": [
            {"success": True, "failure_reason": None},
            {"success": False, "failure_reason": "object released 0.21 m from the target (tolerance 0.1 m)"},
            {"success": False, "failure_reason": "object released 0.35 m from the target (tolerance 0.1 m)"},
        ],
        "mean_steps": 100,
    }
    c = cell_summary(res)
    assert (c["successes"], c["episodes"]) == (1, 3)
    assert c["failure_reasons"] == {"object released # m from the target (tolerance # m)": 2}
    md = skills_markdown({("place", "ours", "seen"): c}, "smoke")
    assert "| Place | 33 [" in md and "(1/3)" in md and "x2" in md


def test_skills_experiment_oracle_column_at_smoke_scale(tmp_path):
    """The table's plumbing end to end with the one column that needs no training."""
    md = run_skills(tmp_path, "smoke", progress=False, methods=("oracle-expert",))
    data = json.loads((tmp_path / "tables" / "skills.json").read_text())
    cells = {(c["mode"], c["split"]): c for c in data["cells"]}
    assert set(cells) == {(m, s) for m in MODES for s in ("seen", "unseen")}
    assert all(c["successes"] == c["episodes"] == 1 for c in cells.values()), cells
    assert "oracle-expert" in md.read_text() and SKILL_METHODS[0] == "ours"


def test_state_only_collection_records_every_spec_key(tmp_path):
    from workbench.data.collect import CollectConfig, collect
    from workbench.data.demos import find_trajectory, load_episodes

    path = collect(
        CollectConfig(
            run_dir=tmp_path, modes=("place",), per_mode=1, num_layouts=1, shard_size=1, workers=1, depth=False
        ),
        progress=False,
    )
    assert path.name.startswith("trajectory.state_dict.") and find_trajectory(tmp_path) == path
    ep = load_episodes(path)[0]
    assert set(ep.obs) == set(STATE_DIMS) and ep.rewards.sum() == 1.0  # the place demo earns the task reward once
    assert all(ep.obs[k].shape == (ep.length + 1, d) for k, d in STATE_DIMS.items())


def test_mode_vocabulary_matches_the_envs():
    from workbench.scenes.subtasks import SubTaskEnv
    from workbench.scenes.tasks import BEHAVIOR_MODES

    assert MODES == BEHAVIOR_MODES and MODE_MAX_STEPS == SubTaskEnv.MAX_STEPS
