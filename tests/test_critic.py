"""The critic: shapes, MC dropout, target normalisation, checkpoints, resume after a kill,
and the `train-critic` command end to end on a tiny synthetic run."""

from __future__ import annotations

import hashlib
import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch
from spec_keys import with_spec_keys
from test_planning import DatasetChunkSampler, stitching_episodes, tiny_config

from workbench.data.samples import build_sample_index
from workbench.models import train_critic as tc
from workbench.models.critic import Critic
from workbench.models.planning import gather_chunks, gather_contexts, to_device
from workbench.models.train_critic import finished_iterations, read_returns, returns_path, train_critic

torch.set_num_threads(1)
DEPTH = (16, 16)


def _obs(b: int, depth: bool = True, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    obs = {
        "object_pos": torch.randn(b, 2, 3, generator=g),
        "target_pos": torch.randn(b, 2, 3, generator=g),
        "arm_qpos": torch.randn(b, 2, 7, generator=g),
        "is_grasped": torch.ones(b, 2, 1),
    }
    with_spec_keys(obs)
    if depth:
        for k in ("head_depth", "hand_depth"):
            obs[k] = torch.rand(b, 2, *DEPTH, generator=g) * 3
    return obs


def _depth_critic(**kw) -> Critic:
    return Critic(tiny_config(depth_keys=("head_depth", "hand_depth"), depth_shape=DEPTH, cnn_channels=(8, 16), **kw))


def test_forward_is_deterministic_and_mc_dropout_varies_per_candidate():
    critic = _depth_critic().eval()
    obs, cand = _obs(3), torch.randn(3, 5, 4, 10, generator=torch.Generator().manual_seed(1))
    q = critic(obs, cand)
    assert q.shape == (3, 5)
    torch.testing.assert_close(critic(obs, cand), q)
    q_mc = critic.mc_dropout(obs, cand, passes=16)
    assert q_mc.shape == (16, 3, 5)
    var = q_mc.var(0)
    assert torch.all(var > 0)
    assert var.std() > 0.05 * var.mean()  # the variance depends on the candidate
    q2, q_mc2 = critic.scores(obs, cand, passes=4)
    torch.testing.assert_close(q2, q)
    assert q_mc2.shape == (4, 3, 5)
    with pytest.raises(ValueError, match="action chunks"):
        critic(obs, torch.zeros(3, 5, 8, 10))


def test_set_return_stats_keeps_predictions_in_return_units():
    critic = _depth_critic().eval()
    obs, cand = _obs(2), torch.randn(2, 3, 4, 10)
    before = critic(obs, cand)
    critic.set_return_stats(0.3, 0.05)
    torch.testing.assert_close(critic(obs, cand), before, rtol=1e-4, atol=1e-5)
    assert float(critic.return_std) == pytest.approx(0.05)


def test_save_load_round_trip(tmp_path):
    critic = _depth_critic(aggregation="softmax", softmax_temperature=0.5)
    critic.set_return_stats(0.2, 0.3)
    critic.save(tmp_path / "checkpoints", step=3, extra={"iteration": 3})
    loaded = Critic.from_checkpoint(tmp_path, "cpu")  # the critic folder: newest iteration
    assert loaded.checkpoint_step == 3 and loaded.config == critic.config
    obs, cand = _obs(2), torch.randn(2, 4, 4, 10)
    torch.testing.assert_close(loaded(obs, cand), critic.eval()(obs, cand))
    assert float(loaded.return_mean) == pytest.approx(0.2)
    assert not list(tmp_path.rglob("*.tmp*"))
    with pytest.raises(FileNotFoundError):
        Critic.from_checkpoint(tmp_path / "nothing")


def test_critics_from_before_the_log_scaling_load_with_the_plain_standardisation():
    from workbench.models.critic import CriticConfig

    old = {k: v for k, v in CriticConfig().to_json().items() if k != "position_log_m"}
    assert CriticConfig.from_json(old).position_log_m == 0.0 and CriticConfig().position_log_m == 0.1


def test_training_fits_the_plain_returns(tmp_path):
    eps = stitching_episodes()
    cfg = tiny_config(aggregation="none", iterations=0, epochs_per_iteration=60)
    critic = train_critic(eps, None, cfg, tmp_path, progress=False)
    index = build_sample_index(eps, cfg.context, cfg.horizon, gamma=cfg.gamma)
    obs = to_device(gather_contexts(eps, index.episode, index.t, cfg.context, cfg.state_keys), "cpu")
    acts = torch.as_tensor(gather_chunks(eps, index.episode, index.t, cfg.horizon))[:, None]
    with torch.no_grad():
        q = critic(obs, acts)[:, 0].numpy()
    _, rets = read_returns(returns_path(tmp_path, 0))
    target = np.concatenate([rets[e].returns for e in sorted(rets)])
    assert np.abs(q - target).mean() < 0.05
    assert (tmp_path / "tb").is_dir()


# --------------------------------------------------------------------------------------------
# Resume
# --------------------------------------------------------------------------------------------
class _Killed(BaseException):
    """Stands in for SIGKILL: nothing after the raise point runs."""


class _KillingSampler(DatasetChunkSampler):
    def __init__(self, *a, kill_at_call: int):
        super().__init__(*a)
        self.calls, self.kill_at_call = 0, kill_at_call

    def sample(self, obs, num_samples, generator=None):
        self.calls += 1
        if self.calls == self.kill_at_call:
            raise _Killed
        return super().sample(obs, num_samples, generator)


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_resume_after_kills_keeps_finished_iterations_and_matches_an_uninterrupted_run(tmp_path, monkeypatch):
    eps = stitching_episodes()
    cfg = tiny_config(
        aggregation="uncertainty", iterations=2, epochs_per_iteration=10, value_batch_size=16, resample_candidates=True
    )  # fresh candidates each iteration: the cache of each is dropped
    ref_dir, run_dir = tmp_path / "ref", tmp_path / "run"
    ref = train_critic(eps, DatasetChunkSampler(eps, 2, 4), cfg, ref_dir, progress=False)

    # kill 1: inside iteration 1's candidate sampling (its cache is half full)
    with pytest.raises(_Killed):
        train_critic(eps, _KillingSampler(eps, 2, 4, kill_at_call=3), cfg, run_dir, progress=False)
    assert finished_iterations(run_dir) == [0]
    assert (run_dir / "candidates" / "iter_1.json").exists()
    it0 = _digest(returns_path(run_dir, 0))
    mtime0 = returns_path(run_dir, 0).stat().st_mtime_ns

    # kill 2: after iteration 2's critic trained, before its checkpoint
    original = tc._train_epochs

    def train_then_die(critic, episodes, index, returns, config, obs_keys, device, iteration, *a, **kw):
        loss = original(critic, episodes, index, returns, config, obs_keys, device, iteration, *a, **kw)
        if iteration == 2:
            raise _Killed
        return loss

    monkeypatch.setattr(tc, "_train_epochs", train_then_die)
    with pytest.raises(FileExistsError, match="--resume"):
        train_critic(eps, DatasetChunkSampler(eps, 2, 4), cfg, run_dir, progress=False)
    with pytest.raises(_Killed):
        train_critic(eps, DatasetChunkSampler(eps, 2, 4), cfg, run_dir, resume=True, progress=False)
    assert finished_iterations(run_dir) == [0, 1]  # iteration 2's return file exists but it is not finished
    assert returns_path(run_dir, 2).exists()
    it1 = _digest(returns_path(run_dir, 1))
    mtime1 = returns_path(run_dir, 1).stat().st_mtime_ns

    monkeypatch.setattr(tc, "_train_epochs", original)
    resumed = train_critic(eps, DatasetChunkSampler(eps, 2, 4), cfg, run_dir, resume=True, progress=False)
    assert finished_iterations(run_dir) == [0, 1, 2]
    # finished iterations were not touched
    assert _digest(returns_path(run_dir, 0)) == it0 and returns_path(run_dir, 0).stat().st_mtime_ns == mtime0
    assert _digest(returns_path(run_dir, 1)) == it1 and returns_path(run_dir, 1).stat().st_mtime_ns == mtime1
    # ... and the result is the one of the uninterrupted run
    for i in range(3):
        _, a = read_returns(returns_path(ref_dir, i))
        _, b = read_returns(returns_path(run_dir, i))
        for e in a:
            np.testing.assert_array_equal(a[e].returns, b[e].returns)
    for k, v in ref.state_dict().items():
        torch.testing.assert_close(resumed.state_dict()[k], v, msg=k)
    assert not (run_dir / "candidates").exists()  # caches of finished iterations are dropped

    # a resumed run must keep what the targets mean
    with pytest.raises(ValueError, match="'gamma' was 0.99"):
        train_critic(
            eps,
            DatasetChunkSampler(eps, 2, 4),
            tiny_config(gamma=0.9, iterations=3),
            run_dir,
            resume=True,
            progress=False,
        )
    # more iterations continue from the last one
    train_critic(
        eps,
        DatasetChunkSampler(eps, 2, 4),
        tiny_config(
            aggregation="uncertainty",
            iterations=3,
            epochs_per_iteration=10,
            value_batch_size=16,
            resample_candidates=True,
        ),
        run_dir,
        resume=True,
        progress=False,
    )
    assert finished_iterations(run_dir) == [0, 1, 2, 3]
    assert _digest(returns_path(run_dir, 1)) == it1


# --------------------------------------------------------------------------------------------
# The command, end to end on a tiny synthetic run
# --------------------------------------------------------------------------------------------
def _write_synthetic_run(run_dir: Path) -> list:
    from workbench.data.demos import write_episodes

    eps = stitching_episodes()
    for ep in eps:  # depth views that change with the progress variable
        p = ep.obs["object_pos"][:, 0]
        ramp = np.linspace(0.5, 2.5, DEPTH[1], dtype=np.float32)
        ep.obs["head_depth"] = (ramp[None, None, :] + 0.2 * p[:, None, None]).repeat(DEPTH[0], 1)
        ep.obs["hand_depth"] = (1.0 + 0.1 * p[:, None, None] + 0 * ramp[None, None, :]).repeat(DEPTH[0], 1)
    write_episodes(
        run_dir / "demos" / "trajectory.depth.pd_joint_delta_pos.physx_cpu.h5",
        eps,
        labels=["nav_a", "nav_b", "place"] * 3,
    )
    return eps


def _save_untrained_policy(run_dir: Path, eps) -> None:
    from workbench.models.policy import FlowMatchingPolicy, FlowPolicyConfig, save_policy_checkpoint

    torch.manual_seed(0)
    policy = FlowMatchingPolicy(
        FlowPolicyConfig(
            context=2,
            horizon=4,
            depth_shape=DEPTH,
            cnn_channels=(8, 16),
            d_model=32,
            num_heads=2,
            denoiser_layers=1,
            integration_steps=2,
        )
    )
    policy.fit_normalization(eps)
    save_policy_checkpoint(run_dir / "policy", policy)


def _cli_checks(run_dir: Path) -> None:
    from workbench.commands.train_critic import TrainCriticArgs, run
    from workbench.models.critic_run import CriticOverrides

    args = TrainCriticArgs(
        run_dir=run_dir,
        aggregation="uncertainty",
        scale="smoke",
        progress=False,
        overrides=CriticOverrides(iterations=1, epochs_per_iteration=1, num_candidates=4),
    )
    run(args)
    out = run_dir / "critic-uncertainty"
    assert finished_iterations(out) == [0, 1]
    meta, rets = read_returns(returns_path(out, 1))
    assert meta["aggregation"] == "uncertainty" and meta["horizon"] == 4 and sorted(rets) == list(range(9))
    assert all(np.isfinite(r.next_value).all() for r in rets.values())
    critic = Critic.from_checkpoint(out)
    assert critic.config.depth_shape == DEPTH and critic.config.num_candidates == 4
    assert critic.config.stride == 2  # the smoke preset
    # the critic reads positions the way the policy does (log-scaled), fitted that way
    from workbench.models.policy import FlowMatchingPolicy

    policy_log = FlowMatchingPolicy.from_checkpoint(run_dir).config.position_log_m
    assert critic.config.position_log_m == policy_log == critic.normalizer.position_log_m
    mtime = returns_path(out, 1).stat().st_mtime_ns
    with pytest.raises(FileExistsError, match="--resume"):
        run(args)
    args.resume, args.overrides.iterations = True, 2
    run(args)
    assert finished_iterations(out) == [0, 1, 2] and returns_path(out, 1).stat().st_mtime_ns == mtime


def test_cli_end_to_end_with_an_untrained_policy(tmp_path, capsys):
    """The command's plumbing (demos on disk, policy checkpoint, depth, presets, resume) with a
    real but untrained FlowMatchingPolicy: its candidates are noise, which is all this needs."""
    eps = _write_synthetic_run(tmp_path)
    from workbench.commands.train_critic import TrainCriticArgs, run

    with pytest.raises(FileNotFoundError, match="train-policy"):
        run(TrainCriticArgs(run_dir=tmp_path, progress=False))
    _save_untrained_policy(tmp_path, eps)
    _cli_checks(tmp_path)
    assert "non-zero" in capsys.readouterr().out


def test_a_second_critic_adopts_the_first_ones_candidates_and_they_equal_its_own(tmp_path, capsys):
    """The softmax ablation reuses the uncertainty critic's K candidates (same policy step, demos and
    sampling settings) instead of sampling them again, and they are the ones it would have drawn."""
    import shutil

    from workbench.commands.train_critic import TrainCriticArgs, run
    from workbench.models.critic_run import CriticOverrides

    eps = _write_synthetic_run(tmp_path / "a")
    _save_untrained_policy(tmp_path / "a", eps)
    shutil.copytree(tmp_path / "a", tmp_path / "b")  # the same run, without the first critic

    def critic(run_dir, aggregation, **kw):
        run(
            TrainCriticArgs(
                run_dir=run_dir,
                aggregation=aggregation,
                scale="smoke",
                progress=False,
                overrides=CriticOverrides(iterations=1, epochs_per_iteration=1, **kw),
            )
        )
        return run_dir / f"critic-{aggregation}" / "candidates" / "iter_1.npy"

    first = critic(tmp_path / "a", "uncertainty", num_candidates=4)
    capsys.readouterr()
    adopted = critic(tmp_path / "a", "softmax", num_candidates=4)
    assert "candidates of" in capsys.readouterr().out and adopted.stat().st_ino == first.stat().st_ino
    own = critic(tmp_path / "b", "softmax", num_candidates=4)
    assert "candidates of" not in capsys.readouterr().out and _digest(own) == _digest(adopted)
    # other sampling settings sample anew
    shutil.rmtree(tmp_path / "a" / "critic-softmax")
    critic(tmp_path / "a", "softmax", num_candidates=3)
    assert "candidates of" not in capsys.readouterr().out


def test_cli_parses_with_tyro():
    import tyro

    from workbench.commands.train_critic import TrainCriticArgs

    args = tyro.cli(
        TrainCriticArgs,
        args=[
            "--run-dir",
            "runs/x",
            "--aggregation",
            "softmax",
            "--scale",
            "cpu",
            "--iterations",
            "4",
            "--device",
            "cpu",
            "--resume",
            "--seed",
            "3",
        ],
    )
    assert args.aggregation == "softmax" and args.overrides.iterations == 4 and args.resume and args.overrides.seed == 3


@pytest.mark.skipif(
    importlib.util.find_spec("workbench.commands.train_policy") is None,
    reason="workbench.commands.train_policy (the policy's train command) does not exist yet",
)
def test_cli_end_to_end_after_train_policy(tmp_path):
    """`train-policy` then `train-critic` on the same run folder, as a user runs them."""
    from workbench.commands.train_policy import TrainPolicyArgs
    from workbench.commands.train_policy import run as train_policy_run
    from workbench.models.policy_run import PolicyOverrides

    _write_synthetic_run(tmp_path)
    train_policy_run(
        TrainPolicyArgs(run_dir=tmp_path, scale="smoke", progress=False, overrides=PolicyOverrides(steps=20, horizon=4))
    )
    _cli_checks(tmp_path)
