"""The agent's own rollouts and the critic's refit on them (workbench/runners/explore.py,
workbench/models/critic/refit.py), on a tiny run in the real envs (short episodes, seconds)."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from eval_fixtures import make_tiny_run, synthetic_episodes
from in_process import run_cli as cli

from workbench.data.demos import write_episodes
from workbench.models.critic.refit import mc_returns
from workbench.runners.explore import read_episode, read_rollouts

TRAJ = "demos/trajectory.depth.pd_joint_delta_pos.physx_cpu.h5"
ROLLOUTS = ["rollouts", "--envs", "place", "nav-place", "--episodes", "2", "--max-steps", "24", "--no-progress"]


def errors(out: subprocess.CompletedProcess) -> list[str]:
    return [line for line in out.stderr.splitlines() if not line.startswith("threads:")]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A tiny run with demos and a critic trained by one planning iteration, and its rollouts."""
    from workbench.models.critic import CriticConfig
    from workbench.models.policy import FlowMatchingPolicy
    from workbench.models.train_critic import train_critic

    run = make_tiny_run(tmp_path_factory.mktemp("run"), aggregations=())
    eps = synthetic_episodes(n=4, length=24)
    write_episodes(run / TRAJ, eps)
    cfg = CriticConfig(
        depth_shape=(16, 16),
        cnn_channels=(8, 8),
        d_model=16,
        hidden_dim=32,
        num_candidates=4,
        mc_passes=4,
        iterations=1,
        epochs_per_iteration=1,
        batch_size=32,
        value_batch_size=32,
        stride=4,
    )
    train_critic(eps, FlowMatchingPolicy.from_checkpoint(run), cfg, run / "critic-uncertainty", progress=False)
    out = cli(*ROLLOUTS, "--run-dir", str(run))
    assert out.returncode == 0, out.stderr[-2000:]
    return run


def test_every_decision_executes_the_policy_sample_or_the_critic_pick(run):
    eps = read_rollouts(run / "rollouts")
    assert sorted(e.env for e in eps) == ["nav-place", "nav-place", "place", "place"]
    for e in eps:
        a = e.arrays
        d = len(a["t"])
        assert d == 3 and list(a["t"]) == [0, 8, 16] and e.steps == 24  # H = 8, a decision every chunk
        assert a["candidates"].shape == (d, 16, 8, 10) and a["scores"].shape == (d, 16)
        assert np.array_equal(a["critic_pick"], a["scores"].argmax(1))
        assert np.array_equal(a["chosen"], np.where(a["explored"], a["critic_pick"], 0))
        assert a["ctx__head_depth"].shape == (d, 2, 16, 16) and a["ctx__head_depth"].dtype == np.float16
    summary = json.loads((run / "rollouts" / "summary.json").read_text())
    assert summary["episodes"] == 4 and summary["decisions"] == 12


def test_a_resume_keeps_every_episode_and_adds_none(run):
    files = sorted((run / "rollouts" / "episodes").glob("*.npz"))
    before = {p.name: p.read_bytes() for p in files}
    out = cli(*ROLLOUTS, "--run-dir", str(run), "--resume")
    assert out.returncode == 0, out.stderr[-2000:]
    assert {p.name: p.read_bytes() for p in sorted((run / "rollouts" / "episodes").glob("*.npz"))} == before
    again = cli(*ROLLOUTS, "--run-dir", str(run))  # without --resume: refused, nothing touched
    assert again.returncode == 2 and len(errors(again)) == 1 and "--resume" in errors(again)[0]


def test_monte_carlo_returns_follow_the_outcome():
    a = {"t": np.array([0, 8, 16]), "terminal_value": np.float32(0.5)}
    g = 0.99
    assert np.allclose(mc_returns(a, 24, True, True, g), g ** np.array([23, 15, 7]))
    assert np.allclose(mc_returns(a, 24, True, False, g), 0.5 * g ** np.array([24, 16, 8]))
    assert np.all(mc_returns({"t": a["t"]}, 24, False, False, g) == 0)
    assert np.all(mc_returns(a, 24, False, True, g) == 0)  # a failed task earns nothing


def test_the_refit_adds_a_checkpoint_and_keeps_the_offline_critic(run, tmp_path):
    import shutil

    from workbench.models.critic import Critic

    work = tmp_path / "run"
    shutil.copytree(run, work, symlinks=True)
    out = cli("train-critic", "--run-dir", str(work), "--refit", "--no-progress", "--refit-epochs", "1")
    assert out.returncode == 0, out.stderr[-2000:]
    from workbench.stages import refit_done, rollouts_done

    assert rollouts_done(work) and refit_done(work) and not refit_done(run)  # the pipeline skips both now
    refit = Critic.from_checkpoint(work / "critic-uncertainty")
    assert refit.checkpoint_step == 2 and refit.config.extra["refit"]["decisions"] == 12
    offline = Critic.from_checkpoint(work / "critic-uncertainty" / "checkpoints" / "step-00000001")
    assert "refit" not in offline.config.extra
    again = cli("train-critic", "--run-dir", str(work), "--refit", "--no-progress")
    assert again.returncode == 2 and "already a refit" in errors(again)[0]
    episode = [
        "eval",
        "--run-dir",
        str(work),
        "--task",
        "place",
        "--method",
        "ours",
        "--seeds",
        "1",
        "--episodes",
        "1",
        "--max-steps",
        "8",
        "--no-progress",
    ]
    missing = cli(*episode, "--critic-step", "7")
    assert missing.returncode == 2 and errors(missing) == [
        f"workbench: error: --critic-step 7: {work / 'critic-uncertainty' / 'checkpoints'} has steps [0, 1, 2]"
    ]
    offline_cell = cli(*episode, "--critic-step", "1", "--name", "ours-offline")
    assert offline_cell.returncode == 0, offline_cell.stderr[-2000:]
    (spec,) = (work / "eval").glob("place_ours-offline_*/spec.json")
    assert json.loads(spec.read_text())["actor"]["critic_step"] == 1


def test_rollouts_of_another_policy_are_refused_naming_both(run, tmp_path):
    import shutil

    import torch

    from workbench.models.policy import FlowMatchingPolicy, save_policy_checkpoint

    work = tmp_path / "run"
    shutil.copytree(run, work, symlinks=True)
    policy = FlowMatchingPolicy.from_checkpoint(work / "policy")
    with torch.no_grad():
        next(policy.parameters()).add_(0.01)
    save_policy_checkpoint(work / "policy", policy, step=99)  # the run's policy trained on
    out = cli("train-critic", "--run-dir", str(work), "--refit", "--no-progress")
    assert out.returncode == 2 and len(errors(out)) == 1
    line = errors(out)[0]
    assert "step-00000005" in line and "step-00000099" in line and "rollouts" in line
    resumed = cli(*ROLLOUTS, "--run-dir", str(work), "--resume")
    assert resumed.returncode == 2 and "step-00000099" in errors(resumed)[0]


def test_an_episode_file_is_whole_or_absent(run, tmp_path):
    path = next((run / "rollouts" / "episodes").glob("*.npz"))
    torn = tmp_path / path.name
    torn.write_bytes(path.read_bytes()[:200])
    assert read_episode(torn) is None and read_episode(path) is not None


def test_the_report_scores_the_rollouts_per_env(run):
    from workbench.models.critic import Critic
    from workbench.reporting.critic_report import _auc, rollout_figures

    figs = {
        f.env: f for f in rollout_figures(Critic.from_checkpoint(run / "critic-uncertainty"), run / "rollouts", "cpu")
    }
    assert list(figs) == ["place", "nav-place", "all"]
    assert figs["all"].decisions == 12 and figs["place"].episodes == 2
    for f in figs.values():
        assert 0.0 <= f.gated_override_rate <= 1.0
        assert np.isnan(f.auc)  # 24 steps: no episode succeeds, so nothing to rank against a failure
    assert _auc(np.array([3.0, 2.0]), np.array([1.0, 0.0])) == 1.0
    assert _auc(np.array([1.0]), np.array([1.0])) == 0.5 and _auc(np.array([0.0]), np.array([1.0])) == 0.0


def test_release_decisions_are_branched_with_every_candidate(run, tmp_path):
    from workbench.models.critic import Critic
    from workbench.models.critic.refit import rollout_samples
    from workbench.runners.explore import RolloutConfig, collect_rollouts

    config = RolloutConfig(
        envs=("place",), episodes=1, explore=0.0, max_steps=16, branch_decisions=2, branch_steps=8, num_layouts=2
    )
    collect_rollouts(run, config, out_dir=tmp_path / "ro", progress=False)
    (ep,) = read_rollouts(tmp_path / "ro")
    a = ep.arrays
    b = len(a["branch__t"])
    assert 1 <= b <= 2 and a["record"]["branched_decisions"] == b
    # the place starts holding the object, so the first decision is a release decision
    assert a["branch__t"][0] == 0 and a["ctx__is_grasped"][0, -1, 0] == 1
    for i, t in enumerate(a["branch__t"]):
        d = list(a["t"]).index(t)
        assert np.array_equal(a["branch__candidates"][i], a["candidates"][d])
        assert np.array_equal(a["branch__ctx__head_depth"][i], a["ctx__head_depth"][d])
    assert a["branch__success"].shape == a["branch__steps"].shape == (b, 16, 1)
    assert np.all((1 <= a["branch__steps"]) & (a["branch__steps"] <= 8))
    keys = Critic.from_checkpoint(run / "critic-uncertainty").config
    s = rollout_samples([ep], tuple(keys.state_keys) + tuple(keys.depth_keys), 0.99)
    assert len(s) == 2 + b * 16 and s.branched.sum() == b * 16
    assert list(s.chosen[s.branched][:16]) == list(range(16))
    from workbench.reporting.critic_report import rollout_figures

    figs = {
        f.env: f for f in rollout_figures(Critic.from_checkpoint(run / "critic-uncertainty"), tmp_path / "ro", "cpu")
    }
    assert figs["all"].decisions == 2 and figs["place"].branched == b  # branched rows are not decisions
    rates = [figs["place"].branch_rate_sample, figs["place"].branch_rate_mean, figs["place"].branch_rate_gated]
    assert all(0.0 <= r <= figs["place"].branch_rate_best <= 1.0 for r in rates)


def test_branch_returns_discount_each_continuation_then_average():
    from workbench.runners.branches import branch_returns

    success = np.array([[[True, False], [True, True]]])
    steps = np.array([[[3, 8], [1, 5]]])
    assert np.allclose(branch_returns(success, steps, 0.5), [[0.25 / 2, (1 + 0.0625) / 2]])


def test_a_release_window_keeps_the_last_decisions_before_the_first_release():
    from types import SimpleNamespace

    from workbench.runners.agent import Decision
    from workbench.runners.branches import ReleaseWindow

    env = SimpleNamespace(unwrapped=SimpleNamespace(snapshot=lambda: {}))
    agent = SimpleNamespace(execute_horizon=8, step=0, context_frames=lambda: [])
    opening, closed = np.zeros((2, 8, 10), np.float32), -np.ones((2, 8, 10), np.float32)
    opening[1, 5, 9] = 1.0  # the second candidate opens the gripper at its sixth action
    window = ReleaseWindow(2)
    for step, (held, cands) in enumerate([(0, opening), (1, closed), (1, opening), (1, opening), (1, opening)]):
        agent.step = step
        ctx = {"is_grasped": np.array([[1.0], [float(held)]])}
        window.offer(env, agent, Decision(ctx, cands, None, 0, "single"))
    assert [s[3] for s in window.snaps] == [3, 4]  # held, some candidate opens; the last two
    for held in (0, 1):  # let go, then held again: another attempt, not branched
        window.offer(env, agent, Decision({"is_grasped": np.array([[float(held)]])}, opening, None, 0, "single"))
    assert window.closed and [s[3] for s in window.snaps] == [3, 4]


def test_rollouts_recorded_before_branching_existed_still_resume(run, tmp_path):
    import shutil

    from workbench.runners.explore import collect_rollouts, preset_config

    work = tmp_path / "ro"
    shutil.copytree(run / "rollouts", work)
    manifest = json.loads((work / "manifest.json").read_text())
    manifest["config"] = {k: v for k, v in manifest["config"].items() if not k.startswith("branch_")}
    (work / "manifest.json").write_text(json.dumps(manifest))
    config = preset_config(run, "smoke", envs=("place", "nav-place"), episodes=2, max_steps=24)
    summary = collect_rollouts(run, config, out_dir=work, resume=True, progress=False)
    assert summary["episodes"] == 4 and summary["wall_s_this_call"] < 30  # nothing run again
