"""The flow-matching policy: multi-modality, training, checkpoints, resume, input checks, CLI."""

from __future__ import annotations

import inspect
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from spec_keys import with_spec_keys
from torch import nn

from workbench.data.demos import write_episodes
from workbench.data.episodes import ACTION_DIM, GRIPPER_INDEX, Episode
from workbench.data.samples import build_sample_index, gather
from workbench.models.encoders import ObservationEncoder
from workbench.models.normalization import Normalizer, config_options, fit_normalization
from workbench.models.policy import FlowMatchingPolicy, FlowPolicyConfig, obs_to_torch, save_policy_checkpoint
from workbench.models.train_policy import PolicyTrainConfig, train_policy

torch.set_num_threads(1)  # tiny models; one thread also keeps a shared 2-core machine from thrashing
DEPTH = (16, 16)
TRAJ = "trajectory.depth.pd_joint_delta_pos.physx_cpu.h5"


def tiny_config(**kw) -> FlowPolicyConfig:
    values = dict(
        depth_shape=DEPTH, cnn_channels=(8, 16), d_model=32, num_heads=2, denoiser_layers=2, integration_steps=4
    )
    values.update(kw)
    return FlowPolicyConfig(**values)


def synthetic_episodes(n: int = 6, length: int = 12, depth_shape=DEPTH, seed: int = 0) -> list[Episode]:
    """Episodes in the real layout whose actions are a fixed function of the state (so a policy
    can learn them) and whose depth views depend on the object position."""
    rng = np.random.default_rng(seed)
    w = np.random.default_rng(123).normal(size=(3, ACTION_DIM)).astype(np.float32)
    eps = []
    for i in range(n):
        p = rng.uniform(-1, 1, 3).astype(np.float32)
        ps, acts = [p], []
        for _ in range(length):
            a = np.tanh(p @ w)
            a[GRIPPER_INDEX] = 1.0 if p[2] > 0 else -1.0
            acts.append(a)
            p = (p - 0.1 * a[:3]).astype(np.float32)
            ps.append(p)
        ps = np.stack(ps)
        ramp = np.linspace(0.5, 2.5, depth_shape[1], dtype=np.float32)
        obs = {
            "object_pos": ps,
            "target_pos": np.tile(np.float32([1.0, 0.5, 0.7]), (length + 1, 1)),
            "arm_qpos": np.tile(ps[:, :1], (1, 7)) * 0.5,
            "is_grasped": (ps[:, 2:3] > 0).astype(np.float32),
            "head_depth": (ramp[None, None, :] + 0.3 * ps[:, 0, None, None]).repeat(depth_shape[0], 1),
            "hand_depth": np.ones((length + 1, *depth_shape), np.float32) * (1.0 + 0.2 * ps[:, 1, None, None]),
        }
        rewards = np.zeros(length, np.float32)
        if i % 2 == 0:
            rewards[-1] = 1.0
        eps.append(
            Episode(
                with_spec_keys({k: v.astype(np.float32) for k, v in obs.items()}),
                np.stack(acts).astype(np.float32),
                rewards,
                episode_id=i,
            )
        )
    return eps


def write_run(run_dir: Path, episodes: list[Episode]) -> Path:
    return write_episodes(
        run_dir / "demos" / TRAJ,
        episodes,
        labels=["mode_a", "mode_b"] * (len(episodes) // 2) + ["mode_a"] * (len(episodes) % 2),
    )


def fixed_batch(eps, cfg, rows) -> dict:
    index = build_sample_index(eps, cfg.context, cfg.horizon, cfg.stride)
    b = gather(eps, index, np.asarray(rows))
    return {"obs": obs_to_torch(b["obs"], "cpu"), "actions": torch.as_tensor(b["actions"])}


# --------------------------------------------------------------------------------------------
# Multi-modality: the reason for a generative policy
# --------------------------------------------------------------------------------------------
class ChunkRegressor(nn.Module):
    """A deterministic behaviour-cloning regressor on the same encoder: context -> one chunk, MSE."""

    def __init__(self, cfg: FlowPolicyConfig):
        super().__init__()
        self.normalizer = Normalizer(**config_options(cfg))
        self.encoder = ObservationEncoder(
            cfg.d_model, cfg.context, cfg.depth_shape, cfg.depth_keys, cnn_channels=cfg.cnn_channels
        )
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Linear(self.encoder.num_tokens * cfg.d_model, 128),
            nn.SiLU(),
            nn.Linear(128, cfg.horizon * ACTION_DIM),
        )
        self.horizon = cfg.horizon

    def forward(self, obs):
        out = self.head(self.encoder(self.normalizer.normalize_obs(obs))).reshape(-1, self.horizon, ACTION_DIM)
        return self.normalizer.unnormalize_actions(out)


def test_samples_cover_every_mode_where_a_regressor_collapses_to_the_mean():
    """One context, four demonstrated chunks: K=64 policy samples land near every one of them
    (each mode >= 10% of the samples), while a deterministic MSE regressor with the same encoder
    predicts their mean, which is near none of them."""
    torch.manual_seed(0)
    cfg = tiny_config(depth_shape=(8, 8), cnn_channels=(4,), horizon=4, integration_steps=10)
    rng = np.random.default_rng(0)
    centres = rng.uniform(-0.8, 0.8, size=(4, cfg.horizon, ACTION_DIM)).astype(np.float32)
    centres[..., GRIPPER_INDEX] = np.array([1.0, 1.0, -1.0, -1.0])[:, None]  # one gripper command per chunk, as demos
    modes = rng.integers(0, 4, 100)  # the normalisation statistics see chunks of every mode
    actions = (centres[modes] + rng.normal(0, 0.02, (100, cfg.horizon, ACTION_DIM))).reshape(-1, ACTION_DIM)
    obs_row = {k: v[:1] for k, v in synthetic_episodes(1, 2, (8, 8))[0].obs.items()}
    ep = Episode(
        {k: np.repeat(v, len(actions) + 1, 0) for k, v in obs_row.items()},
        actions.astype(np.float32),
        np.zeros(len(actions), np.float32),
    )
    stats = fit_normalization([ep], **config_options(cfg))
    obs1 = {k: torch.as_tensor(np.repeat(v[None], cfg.context, 1)) for k, v in obs_row.items()}  # (1, C, ...)

    policy = FlowMatchingPolicy(cfg)
    policy.set_normalization(stats)
    regressor = ChunkRegressor(cfg)
    regressor.normalizer.load_stats(stats)
    opt_p = torch.optim.AdamW(policy.parameters(), 3e-3, fused=True)
    opt_r = torch.optim.AdamW(regressor.parameters(), 3e-3, fused=True)
    gen = torch.Generator().manual_seed(0)
    steps, batch = 400, 64
    obs = {k: v.expand(batch, *v.shape[1:]) for k, v in obs1.items()}
    for step in range(steps):
        for group in opt_p.param_groups + opt_r.param_groups:  # cosine decay for a precise fit
            group["lr"] = 3e-3 * (0.05 + 0.95 * 0.5 * (1 + np.cos(np.pi * step / steps)))
        m = rng.integers(0, 4, batch)
        chunks = torch.as_tensor(centres[m] + rng.normal(0, 0.02, (batch, cfg.horizon, ACTION_DIM)).astype(np.float32))
        loss = policy.loss({"obs": obs, "actions": chunks}, generator=gen)
        opt_p.zero_grad()
        loss.backward()
        opt_p.step()
        if step % 2 == 0:
            mse = (regressor(obs) - chunks).pow(2).mean()
            opt_r.zero_grad()
            mse.backward()
            opt_r.step()

    centres_t = torch.as_tensor(centres)
    gap = float((centres_t[:, None] - centres_t[None]).pow(2).mean((2, 3)).sqrt()[~torch.eye(4, dtype=bool)].min())
    assert gap > 2 * 0.15  # disjoint balls: "within 0.15 RMS of a centre" names one mode
    samples = policy.sample(obs1, 64, generator=torch.Generator().manual_seed(0))[0]  # (K, H, 10)
    rms = (samples[:, None] - centres_t[None]).pow(2).mean((2, 3)).sqrt()  # (K, modes)
    nearest, dist = rms.argmin(1), rms.min(1).values
    counts = [int(((nearest == m) & (dist < 0.15)).sum()) for m in range(4)]
    assert min(counts) >= 0.1 * 64 and sum(counts) >= 0.7 * 64, f"samples near each mode centre: {counts}"

    with torch.no_grad():
        pred = regressor(obs1)[0]
    mean = centres_t.mean(0)
    to_mean = float((pred - mean).pow(2).mean().sqrt())
    to_modes = (pred[None] - centres_t).pow(2).mean((1, 2)).sqrt()
    assert to_mean < 0.05, to_mean
    assert float(to_modes.min()) > 2 * 0.15, to_modes.tolist()  # far outside every mode's ball


# --------------------------------------------------------------------------------------------
# Network properties
# --------------------------------------------------------------------------------------------
def test_k_candidates_share_the_memory_exactly_and_run_in_one_forward_per_step():
    torch.manual_seed(0)
    eps = synthetic_episodes(2)
    policy = FlowMatchingPolicy(tiny_config())
    policy.fit_normalization(eps)
    for p in policy.parameters():  # non-zero gates and outputs, so every path matters
        nn.init.normal_(p, std=0.1) if p.ndim > 1 else nn.init.normal_(p, std=0.05)
    obs = fixed_batch(eps, policy.config, [0, 5, 9])["obs"]  # B = 3 contexts
    with torch.no_grad():
        cache = policy.encode(obs)
        x = torch.randn(3, 5, policy.config.horizon, ACTION_DIM)
        t = torch.rand(3, 5)
        together = policy.velocity(x, t, cache)
        alone = torch.cat([policy.velocity(x[:, k : k + 1], t[:, k : k + 1], cache) for k in range(5)], 1)
    torch.testing.assert_close(together, alone, atol=1e-5, rtol=1e-5)  # chunks never see each other

    calls = {"encoder": 0, "denoiser": []}
    policy.encoder.register_forward_hook(lambda m, i, o: calls.__setitem__("encoder", calls["encoder"] + 1))
    policy.action_out.register_forward_hook(lambda m, i, o: calls["denoiser"].append(tuple(o.shape)))
    out = policy.sample(obs, 7, generator=torch.Generator().manual_seed(0), steps=6)
    assert out.shape == (3, 7, policy.config.horizon, ACTION_DIM) and float(out.abs().max()) <= 1.0
    assert not out.is_inference() and not out.requires_grad
    assert calls["encoder"] == 1 and calls["denoiser"] == [(3, 7, policy.config.horizon, ACTION_DIM)] * 6
    policy.config.integrator = "midpoint"
    calls["denoiser"].clear()
    policy.sample(obs, 2, steps=3)
    assert len(calls["denoiser"]) == 6  # two evaluations per midpoint step


def test_wrong_observation_keys_or_shapes_give_one_line_errors():
    eps = synthetic_episodes(2)
    policy = FlowMatchingPolicy(tiny_config())
    obs = fixed_batch(eps, policy.config, [0, 1])["obs"]
    cases = [
        ({k: v for k, v in obs.items() if k != "hand_depth"}, "'hand_depth' missing"),
        (dict(obs, arm_qpos=obs["arm_qpos"][..., :6]), "'arm_qpos' has shape"),
        (dict(obs, head_depth=obs["head_depth"][:, :, :8]), "'head_depth' has shape"),
        (dict(obs, is_grasped=obs["is_grasped"][:1]), "'is_grasped' has batch size"),
        ({k: v[:, :1] for k, v in obs.items()}, "'object_pos' has shape"),
    ]  # context of 1, not C=2
    for bad, message in cases:
        with pytest.raises(ValueError, match=message) as info:
            policy.sample(bad, 2)
        assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match="'actions' has shape"):
        policy.loss({"obs": obs, "actions": torch.zeros(2, 3, ACTION_DIM)})


def test_the_policy_code_never_reads_behaviour_labels():
    import workbench.commands.train_policy as command
    import workbench.models.policy.model as model
    import workbench.models.train_policy as loop

    for module in (command, loop, model):
        source = inspect.getsource(module)
        assert "load_behavior_labels" not in source and "LABEL_KEY" not in source, module.__name__


# --------------------------------------------------------------------------------------------
# Training, checkpoints, resume
# --------------------------------------------------------------------------------------------
def small_train(**kw) -> PolicyTrainConfig:
    values = dict(
        steps=6,
        batch_size=16,
        lr=2e-3,
        warmup_steps=2,
        checkpoint_every=3,
        log_every=1,
        val_fraction=0.2,
        val_batches=2,
        ema_decay=0.9,
    )
    values.update(kw)
    return PolicyTrainConfig(**values)


def test_loss_falls_on_a_dataset_in_the_real_format(tmp_path):
    from workbench.data.demos import load_episodes

    path = write_run(tmp_path / "run", synthetic_episodes(8, 16))
    eps = load_episodes(path, depth_shape=DEPTH)
    cfg = tiny_config()
    result = train_policy(
        eps,
        tmp_path / "run" / "policy",
        cfg,
        small_train(steps=150, batch_size=32, log_every=25, checkpoint_every=150),
        progress=False,
    )
    first, last = result.losses[0][1], result.losses[-1][1]
    assert last < 0.5 * first, result.losses
    assert result.val_loss is not None and result.val_loss < first
    assert list((tmp_path / "run" / "policy" / "tb").glob("events.out.tfevents.*"))


def test_save_then_load_gives_identical_samples(tmp_path):
    torch.manual_seed(0)
    eps = synthetic_episodes(3)
    policy = FlowMatchingPolicy(tiny_config())
    policy.fit_normalization(eps)
    opt = torch.optim.AdamW(policy.parameters(), 1e-2)
    for step in range(3):
        loss = policy.loss(fixed_batch(eps, policy.config, [step, step + 4, step + 8]))
        opt.zero_grad()
        loss.backward()
        opt.step()
    ema = FlowMatchingPolicy(policy.config)
    ema.load_state_dict(policy.state_dict())
    with torch.no_grad():
        for p in ema.parameters():
            p.mul_(0.5)  # EMA weights differ from the training weights
    save_policy_checkpoint(tmp_path / "policy", policy, ema, opt, step=3)
    loaded = FlowMatchingPolicy.from_checkpoint(tmp_path, "cpu")  # the run folder
    assert loaded.config == policy.config and loaded.checkpoint_step == 3 and not loaded.training
    obs = fixed_batch(eps, policy.config, [1, 2])["obs"]
    a = ema.sample(obs, 8, generator=torch.Generator().manual_seed(5))
    b = loaded.sample(obs, 8, generator=torch.Generator().manual_seed(5))
    assert torch.equal(a, b)  # loads the EMA weights, bit for bit
    assert not torch.equal(b, policy.sample(obs, 8, generator=torch.Generator().manual_seed(5)))
    assert not torch.equal(b, loaded.sample(obs, 8, generator=torch.Generator().manual_seed(6)))
    torch.testing.assert_close(loaded.normalizer.action_scale, policy.normalizer.action_scale)
    # without an EMA entry the training weights are loaded
    save_policy_checkpoint(tmp_path / "plain", policy, step=1)
    plain = FlowMatchingPolicy.from_checkpoint(tmp_path / "plain")
    assert torch.equal(
        plain.sample(obs, 4, generator=torch.Generator().manual_seed(0)),
        policy.sample(obs, 4, generator=torch.Generator().manual_seed(0)),
    )


def _all_state(root: Path) -> dict[str, torch.Tensor]:
    from workbench.models.checkpoint import load_checkpoint

    ck = load_checkpoint(root)
    out = {f"{s}.{k}": v for s, sd in ck.tensors.items() for k, v in sd.items()}
    for pid, st in ck.optimizer_state["state"].items():
        out.update({f"opt.{pid}.{k}": torch.as_tensor(v) for k, v in st.items()})
    return out


def test_resume_continues_exactly_where_the_uninterrupted_run_would_be(tmp_path):
    import shutil

    eps = synthetic_episodes(5)
    cfg = tiny_config()
    straight = train_policy(eps, tmp_path / "a", cfg, small_train(steps=6), progress=False)
    assert sorted(p.name for p in (tmp_path / "a").glob("step-*")) == ["step-00000003", "step-00000006"]
    # a run killed after its step-3 checkpoint: the folder as it was then
    (tmp_path / "b").mkdir()
    shutil.copytree(tmp_path / "a" / "step-00000003", tmp_path / "b" / "step-00000003")
    (tmp_path / "b" / "LATEST").write_text("step-00000003\n")
    with pytest.raises(FileExistsError, match="--resume"):
        train_policy(eps, tmp_path / "b", cfg, small_train(steps=6), progress=False)
    with pytest.raises(ValueError, match="'lr' was 0.002"):
        train_policy(eps, tmp_path / "b", cfg, small_train(steps=6, lr=1e-3), resume=True, progress=False)
    with pytest.raises(ValueError, match="'d_model' was 32"):
        train_policy(eps, tmp_path / "b", tiny_config(d_model=16), small_train(steps=6), resume=True, progress=False)
    resumed = train_policy(eps, tmp_path / "b", cfg, small_train(steps=6), resume=True, progress=False)
    assert resumed.step == 6 and [s for s, _ in resumed.losses] == [4, 5, 6]
    assert [loss for _, loss in resumed.losses] == [loss for _, loss in straight.losses[3:]]
    a, b = _all_state(tmp_path / "a"), _all_state(tmp_path / "b")
    assert a.keys() == b.keys() and any(k.startswith("opt.") for k in a) and any(k.startswith("ema.") for k in a)
    for k in a:
        assert torch.equal(a[k], b[k]), k
    # nothing left to do: a second resume returns at once; more steps continue from the last one
    assert train_policy(eps, tmp_path / "b", cfg, small_train(steps=6), resume=True, progress=False).step == 6
    longer = train_policy(eps, tmp_path / "b", cfg, small_train(steps=8), resume=True, progress=False)
    assert longer.step == 8 and [s for s, _ in longer.losses] == [7, 8]


def test_ctrl_c_saves_a_consistent_checkpoint_that_resumes_exactly(tmp_path):
    """SIGINT mid-run: the step in flight finishes, a checkpoint of that step is written and
    KeyboardInterrupt propagates; that checkpoint equals an uninterrupted run of as many steps."""
    import os
    import signal
    import threading
    import time

    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # a background job without job control
        signal.signal(signal.SIGINT, signal.default_int_handler)
    eps = synthetic_episodes(4)
    cfg = tiny_config()
    train = lambda steps: small_train(steps=steps, min_lr_ratio=1.0, checkpoint_every=10_000)  # noqa: E731
    out = tmp_path / "killed"

    def interrupt_once_training():
        deadline = time.time() + 60
        while not (out / "tb").exists() and time.time() < deadline:  # the loop's handler is installed by then
            time.sleep(0.02)
        time.sleep(0.5)
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=interrupt_once_training, daemon=True).start()
    with pytest.raises(KeyboardInterrupt):
        train_policy(eps, out, cfg, train(100_000), progress=False)
    from workbench.models.checkpoint import latest_checkpoint

    stopped = int(latest_checkpoint(out).name.split("-")[1])
    assert 0 < stopped < 100_000
    train_policy(eps, tmp_path / "straight", cfg, train(stopped), progress=False)
    a, b = _all_state(out), _all_state(tmp_path / "straight")
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the handler was restored


# --------------------------------------------------------------------------------------------
# The command
# --------------------------------------------------------------------------------------------
def test_cli_run_end_to_end(tmp_path, capsys):
    from workbench.commands.train_policy import TrainPolicyArgs, run
    from workbench.models.policy_run import PolicyOverrides

    run_dir = tmp_path / "run"
    write_run(run_dir, synthetic_episodes(4, 10))
    args = TrainPolicyArgs(
        run_dir=run_dir,
        scale="smoke",
        progress=False,
        threads=1,
        overrides=PolicyOverrides(steps=4, checkpoint_every=2, log_every=2),
    )
    run(args)
    assert "policy at step 4" in capsys.readouterr().out
    policy = FlowMatchingPolicy.from_checkpoint(run_dir, "cpu")
    assert policy.checkpoint_step == 4 and policy.config.depth_shape == DEPTH  # taken from the dataset
    assert policy.config.d_model == 64  # the smoke preset
    obs = fixed_batch(synthetic_episodes(1, 4), policy.config, [2])["obs"]
    assert policy.sample(obs, 3).shape == (1, 3, policy.config.horizon, ACTION_DIM)
    assert list((run_dir / "policy" / "tb").glob("events.out.tfevents.*"))
    with pytest.raises(FileExistsError, match="--resume"):
        run(args)
    args.resume, args.overrides.steps = True, 6
    run(args)
    assert FlowMatchingPolicy.from_checkpoint(run_dir).checkpoint_step == 6
    assert sorted(p.name for p in (run_dir / "policy").glob("step-*")) == ["step-00000004", "step-00000006"]

    # the BC skills of an experiment train as many epochs of their own demos as this policy made
    from workbench.models.policy_run import bc_steps_for_epochs, policy_epochs

    meta = json.loads((run_dir / "policy" / "step-00000006" / "config.json").read_text())["extra"]
    epochs = policy_epochs(run_dir)
    assert epochs == pytest.approx(6 * 32 / meta["num_train_samples"])  # the smoke batch is 32
    short = tmp_path / "short"
    write_run(short, synthetic_episodes(2, 40))  # 2 x 33 whole chunks of 8, 62.7 after the 5 % validation share
    assert bc_steps_for_epochs(short, 3.0, "smoke") == 6  # ceil(3 x 62.7 / 32)
    assert bc_steps_for_epochs(short, 10.0, "smoke") == 20


def test_cli_rejects_datasets_with_wrong_keys_or_shapes(tmp_path):
    from workbench.commands.train_policy import TrainPolicyArgs, run
    from workbench.models.policy_run import PolicyOverrides

    eps = synthetic_episodes(2, 5)
    for name, edit, message in [
        ("missing", lambda ep: ep.obs.pop("hand_depth"), "'hand_depth' missing"),
        ("state", lambda ep: ep.obs.__setitem__("arm_qpos", ep.obs["arm_qpos"][:, :6]), "'arm_qpos' has shape"),
        ("depth", lambda ep: ep.obs.__setitem__("hand_depth", ep.obs["hand_depth"][:, :8]), "'hand_depth' has shape"),
    ]:
        bad = synthetic_episodes(2, 5)
        edit(bad[1])
        write_run(tmp_path / name, bad)
        with pytest.raises(ValueError, match=message) as info:
            run(
                TrainPolicyArgs(
                    run_dir=tmp_path / name, scale="smoke", progress=False, overrides=PolicyOverrides(steps=1)
                )
            )
        assert "\n" not in str(info.value) and "traj_1" in str(info.value)
    with pytest.raises(FileNotFoundError, match="collect"):
        (tmp_path / "empty").mkdir()
        run(TrainPolicyArgs(run_dir=tmp_path / "empty", progress=False))
    assert eps  # the helper itself is deterministic and valid
    write_run(tmp_path / "ok", eps)
    with pytest.raises(ValueError, match="--horizon must be"):
        run(
            TrainPolicyArgs(
                run_dir=tmp_path / "ok", scale="smoke", progress=False, overrides=PolicyOverrides(horizon=0)
            )
        )


def test_cli_parses_with_tyro():
    import tyro

    from workbench.commands.train_policy import TrainPolicyArgs

    args = tyro.cli(
        TrainPolicyArgs,
        args=[
            "--run-dir",
            "runs/x",
            "--scale",
            "smoke",
            "--device",
            "cpu",
            "--resume",
            "--seed",
            "3",
            "--steps",
            "10",
            "--integrator",
            "midpoint",
        ],
    )
    assert args.scale == "smoke" and args.resume and args.seed == 3 and args.overrides.steps == 10
    assert args.overrides.integrator == "midpoint" and args.overrides.horizon is None


def test_positions_are_log_scaled_before_standardising_and_old_configs_keep_the_plain_map():
    from workbench.models.normalization import log_scale_positions, signed_log
    from workbench.obs_spec import STATE_DIMS, STATE_KEYS, log_scaled_mask

    x = torch.tensor([-5.0, -0.01, 0.0, 0.01, 5.0])
    y = signed_log(x, 0.1)
    assert torch.allclose(y[1:4], x[1:4], atol=1e-3)  # slope 1 near zero: centimetres stay centimetres
    assert abs(float(y[-1]) - 0.1 * np.log(51.0)) < 1e-5 and float(y[0]) == -float(y[-1])
    mask = log_scaled_mask(STATE_KEYS)
    start = {k: sum(STATE_DIMS[j] for j in STATE_KEYS[:i]) for i, k in enumerate(STATE_KEYS)}
    assert mask[start["object_rel_tcp"]] and mask[start["pick_goal"] + 1]
    assert not mask[start["pick_goal"] + 2] and not mask[start["arm_qpos"]] and not mask[start["base_scan"]]
    eps = synthetic_episodes(4)
    for ep in eps:  # the object metres away in some steps, centimetres in others
        ep.obs["object_rel_tcp"] = ep.obs["object_rel_tcp"] + np.float32([[3.0, 0, 0]]) * (
            np.arange(len(ep.actions) + 1)[:, None] % 2
        )
    stats = fit_normalization(eps, depth_keys=(), position_log_m=0.1)
    norm = Normalizer((), position_log_m=0.1)
    norm.load_stats(stats)
    states = np.concatenate([np.concatenate([ep.obs[k] for k in STATE_KEYS], -1) for ep in eps])
    out = norm.normalize_obs({k: torch.as_tensor(np.concatenate([ep.obs[k] for ep in eps])) for k in STATE_KEYS})[
        "state"
    ]
    expected = (log_scale_positions(states, STATE_KEYS, 0.1) - stats.state_shift) / stats.state_scale
    torch.testing.assert_close(out, torch.as_tensor(expected), atol=1e-4, rtol=1e-4)
    col = start["object_rel_tcp"]
    assert abs(float(out[:, col].mean())) < 1e-3 and abs(float(out[:, col].std(unbiased=False)) - 1) < 1e-3
    with pytest.raises(ValueError, match="position_log_m"):
        Normalizer((), position_log_m=0.0).load_stats(stats)
    # a checkpoint's config from before the log scaling loads with the plain mean/std it was trained with
    old = {k: v for k, v in tiny_config().to_dict().items() if k not in ("position_log_m", "log_angles")}
    assert FlowPolicyConfig.from_dict(old).position_log_m == 0.0 and FlowPolicyConfig().position_log_m == 0.1
    assert not FlowPolicyConfig.from_dict(old).log_angles and FlowPolicyConfig().log_angles
    # the goals' yaw sines: log-mapped with log_angles only, like the positions
    angled = log_scaled_mask(STATE_KEYS, angles=True)
    assert angled[start["pick_goal"] + 2] and angled[start["place_goal"] + 2] and not angled[start["pick_goal"] + 3]
    assert sum(angled) == sum(mask) + 2
    for ep in eps:  # yaws still to turn from half a turn down to a hundredth of a radian
        ep.obs["pick_goal"][:, 2] = np.sin(np.geomspace(1.5, 0.01, len(ep.actions) + 1)).astype(np.float32)
    plain = fit_normalization(eps, depth_keys=(), position_log_m=0.1)
    stats_a = fit_normalization(eps, depth_keys=(), position_log_m=0.1, log_angles=True)
    col = start["pick_goal"] + 2
    assert stats_a.log_angles and stats_a.state_scale[col] < 0.6 * plain.state_scale[col]  # small yaws magnified
    with pytest.raises(ValueError, match="log_angles"):
        Normalizer((), position_log_m=0.1).load_stats(stats_a)


def test_base_commands_are_log_scaled_and_sampled_back_in_action_units():
    """With ``base_action_log`` the small turns of the manipulation modes get a large share of
    omega's normalised range (set by the navigation modes' full-speed turns); unnormalising inverts
    the map, so sampled chunks are in action units; old configs load with the plain min-max."""
    from workbench.action_spec import BASE_ACTION_DIMS

    eps = synthetic_episodes(4)
    for ep in eps:  # full-speed turns in some steps, squaring-up turns of a few hundredths in others
        ep.actions[:, 1] = np.where(np.arange(len(ep.actions)) % 2, 0.5, 0.02).astype(np.float32)
    plain = fit_normalization(eps, depth_keys=(), base_action_log=0.0)
    stats = fit_normalization(eps, depth_keys=(), base_action_log=0.02)
    norm, old = Normalizer((), base_action_log=0.02), Normalizer(())
    norm.load_stats(stats)
    old.load_stats(plain)
    a = torch.zeros(2, ACTION_DIM)
    a[:, BASE_ACTION_DIMS[1]] = torch.tensor([0.02, 0.04])  # two squaring-up turns
    gap_log = float(torch.diff(norm.normalize_actions(a)[:, 1]))
    gap_plain = float(torch.diff(old.normalize_actions(a)[:, 1]))
    assert gap_log > 3 * gap_plain  # they lie 3x further apart than under the plain min-max
    x = torch.rand(64, ACTION_DIM) * 2 - 1
    torch.testing.assert_close(norm.unnormalize_actions(norm.normalize_actions(x)), x, atol=1e-5, rtol=1e-4)
    assert float(norm.unnormalize_actions(torch.full((1, ACTION_DIM), 50.0))[0, 1]) <= 1.0  # overshoot stays bounded
    with pytest.raises(ValueError, match="base_action_log"):
        Normalizer(()).load_stats(stats)
    old_cfg = {k: v for k, v in tiny_config().to_dict().items() if k != "base_action_log"}
    assert FlowPolicyConfig.from_dict(old_cfg).base_action_log == 0.0
    assert FlowPolicyConfig.from_dict({**old_cfg, "base_action_log": 0.02}).base_action_log == 0.02


def test_fourier_features_resolve_centimetres_far_from_zero_and_fade_out_metres_away(tmp_path):
    from workbench.obs_spec import STATE_DIMS, STATE_KEYS

    start = {k: sum(STATE_DIMS[j] for j in STATE_KEYS[:i]) for i, k in enumerate(STATE_KEYS)}
    eps = synthetic_episodes(4)
    for ep in eps:  # the target 0.5 m ahead in some steps, 3 m in others: a plain standardisation squeezes the first
        steps = np.arange(len(ep.actions) + 1)
        ep.obs["target_pos"][:, 0] = np.where(steps % 2, 3.0, 0.5 + 0.002 * steps).astype(np.float32)
    waves = (0.04, 0.16)
    policy = FlowMatchingPolicy(tiny_config(depth_keys=(), state_fourier=waves))
    policy.fit_normalization(eps)
    norm = policy.normalizer
    n_dims = sum(1 for _ in norm.fourier_dims)
    width = sum(STATE_DIMS[k] for k in STATE_KEYS)
    assert norm.state_width == width + 2 * len(waves) * n_dims and n_dims == 33
    obs = {k: torch.as_tensor(eps[0].obs[k][:1]) for k in STATE_KEYS}

    def state_at(x):
        o = dict(obs, target_pos=torch.tensor([[x, 0.0, 0.7]]))
        return norm.normalize_obs(o)["state"][0]

    col = start["target_pos"]
    near, moved = state_at(0.50), state_at(0.51)
    assert abs(float(moved[col] - near[col])) < 0.05  # the standardised value barely moves for a centimetre
    assert float((moved[width:] - near[width:]).abs().max()) > 0.5  # the 4 cm wave turns by a quarter
    assert float(state_at(3.0)[width:].abs().max()) <= 1.0  # bounded everywhere
    far = state_at(4.0)[width:].reshape(n_dims, 2 * len(waves))
    target_row = list(map(int, norm.fourier_dims)).index(col)
    assert float(far[target_row].abs().max()) < 1e-3  # metres away: only the standardised direction is left
    # the policy trains, saves and loads with them; an old config loads without them
    save_policy_checkpoint(tmp_path / "policy", policy, step=0)
    loaded = FlowMatchingPolicy.from_checkpoint(tmp_path)
    assert loaded.config.state_fourier == waves
    torch.testing.assert_close(loaded.normalizer.normalize_obs(obs)["state"], norm.normalize_obs(obs)["state"])
    old = {k: v for k, v in tiny_config().to_dict().items() if k != "state_fourier"}
    assert FlowPolicyConfig.from_dict(old).state_fourier == ()
    with pytest.raises(ValueError, match="state_fourier"):
        tiny_config(state_fourier=(0.0,))


def test_a_policy_can_read_its_inputs_on_another_policys_scale(tmp_path):
    """The oracle-BC skills' case: trained on one mode's demos, where a key is nearly constant, a
    policy takes the statistics of the policy trained on every demo instead of fitting its own."""
    from workbench.models.checkpoint import latest_checkpoint, load_checkpoint
    from workbench.models.policy_run import normalizer_state_of

    eps = synthetic_episodes(6)
    cfg = tiny_config()
    train_policy(eps, tmp_path / "main" / "policy", cfg, small_train(steps=2), progress=False)
    narrow = [
        Episode({**e.obs, "target_pos": e.obs["target_pos"] * 0 + 0.7}, e.actions, e.rewards, episode_id=e.episode_id)
        for e in eps[:3]
    ]  # one "mode" whose target never moves: its own scale would be EPS-floored
    state = normalizer_state_of(tmp_path / "main", cfg)
    assert set(state) >= {"normalizer.state_shift", "normalizer.state_scale", "normalizer.action_scale"}
    train_policy(
        narrow, tmp_path / "skill" / "policy", cfg, small_train(steps=2), progress=False, normalizer_state=state
    )
    own = FlowMatchingPolicy(cfg)
    own.fit_normalization(narrow)
    skill = load_checkpoint(latest_checkpoint(tmp_path / "skill" / "policy"), "cpu", kind="flow_policy").tensors[
        "model"
    ]
    for k, v in state.items():
        assert torch.equal(skill[k], v), k  # the main policy's, kept through training
    assert not torch.equal(skill["normalizer.state_scale"], own.normalizer.state_scale)
    with pytest.raises(ValueError, match="reads its inputs differently.*position_log_m"):
        normalizer_state_of(tmp_path / "main", tiny_config(position_log_m=0.5))
    with pytest.raises(ValueError, match="reads its inputs differently.*state_fourier"):
        normalizer_state_of(tmp_path / "main", tiny_config(state_fourier=(0.5,)))
    with pytest.raises(FileNotFoundError, match="no policy checkpoint"):
        normalizer_state_of(tmp_path / "nowhere", cfg)
