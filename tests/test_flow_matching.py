"""The flow-matching core: one time convention (t=0 noise, t=1 data), interpolation, target,
integrators; normalisation and generic checkpoints the policy builds on."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from spec_keys import with_spec_keys

from workbench.data.episodes import ACTION_DIM, Episode
from workbench.models import flow_matching as fm
from workbench.models.checkpoint import latest_checkpoint, load_checkpoint, resolve_checkpoint, save_checkpoint
from workbench.models.normalization import STATE_DIM, Normalizer, affine_stats, concat_state, fit_normalization

torch.set_num_threads(1)  # tiny models; one thread also keeps a shared 2-core machine from thrashing


def test_interpolation_endpoints_and_target_velocity():
    g = torch.Generator().manual_seed(0)
    x0, a = torch.randn(5, 8, 10, generator=g), torch.randn(5, 8, 10, generator=g)
    torch.testing.assert_close(fm.interpolate(x0, a, torch.zeros(5)), x0)  # t=0: noise
    torch.testing.assert_close(fm.interpolate(x0, a, torch.ones(5)), a)  # t=1: data
    t = torch.rand(5, generator=g)
    mid = fm.interpolate(x0, a, t)
    torch.testing.assert_close(mid, (1 - t)[:, None, None] * x0 + t[:, None, None] * a)
    # v* is the time derivative of x_t along the straight path
    eps = 1e-3
    deriv = (fm.interpolate(x0, a, t + eps) - fm.interpolate(x0, a, t - eps)) / (2 * eps)
    torch.testing.assert_close(deriv, fm.target_velocity(x0, a), atol=1e-3, rtol=1e-3)


def test_training_pair_is_consistent_and_seeded():
    a = torch.randn(64, 8, 10)
    x_t, t, v = fm.training_pair(a, torch.Generator().manual_seed(1))
    assert t.shape == (64,) and float(t.min()) >= 0 and float(t.max()) < 1
    x0 = a - v
    torch.testing.assert_close(x_t, fm.interpolate(x0, a, t))
    again = fm.training_pair(a, torch.Generator().manual_seed(1))
    assert all(torch.equal(p, q) for p, q in zip((x_t, t, v), again))
    assert abs(float(x0.mean())) < 0.1 and abs(float(x0.std()) - 1) < 0.1  # the noise is N(0, I)


def test_integrators_run_forward_from_noise_to_data():
    x0 = torch.randn(3, 4)
    # constant field: both integrators are exact, and the direction is +t
    for method in ("euler", "midpoint"):
        torch.testing.assert_close(fm.integrate(lambda x, t: torch.full_like(x, 2.0), x0, 7, method), x0 + 2.0)
    # v = 2t: exact displacement over [0, 1] is 1; Euler (left endpoints) gets (n-1)/n, midpoint is exact
    field = lambda x, t: 2 * t[:, None].expand_as(x)  # noqa: E731
    torch.testing.assert_close(fm.integrate(field, x0, 10, "euler"), x0 + 0.9)
    torch.testing.assert_close(fm.integrate(field, x0, 10, "midpoint"), x0 + 1.0)
    # the marginal field of a single data point a, (a - x)/(1 - t), lands exactly on a
    a = torch.randn(3, 4)
    torch.testing.assert_close(fm.integrate(lambda x, t: (a - x) / (1 - t[:, None]), x0, 5, "euler"), a)
    # times seen by the field: 0, 1/n, ..., (n-1)/n
    seen = []
    fm.integrate(lambda x, t: seen.append(float(t[0])) or torch.zeros_like(x), x0, 4, "euler")
    assert seen == [0.0, 0.25, 0.5, 0.75] == fm.evaluation_times(4, "euler")
    seen.clear()
    fm.integrate(lambda x, t: seen.append(float(t[0])) or torch.zeros_like(x), x0, 2, "midpoint")
    assert seen == [0.0, 0.25, 0.5, 0.75] == fm.evaluation_times(2, "midpoint")
    with pytest.raises(ValueError, match="integrator"):
        fm.integrate(field, x0, 4, "rk4")
    with pytest.raises(ValueError, match="steps"):
        fm.integrate(field, x0, 0)


def test_gaussian_flow_with_the_exact_marginal_velocity():
    """For data a ~ N(m, s^2) the marginal velocity is known in closed form; integrating it with
    the convention above maps N(0, 1) onto N(m, s^2)."""
    m, s = 2.0, 0.5

    def velocity(x, t):
        t = t[:, None]
        var = (1 - t) ** 2 + (t * s) ** 2
        # E[a - x0 | x_t = x] for jointly Gaussian (x0, a)
        cov_v_x = -(1 - t) + t * s**2
        return m + cov_v_x / var * (x - t * m)

    x1 = fm.integrate(velocity, torch.randn(20000, 1, generator=torch.Generator().manual_seed(0)), 50, "midpoint")
    assert abs(float(x1.mean()) - m) < 0.02 and abs(float(x1.std()) - s) < 0.02


def _episode(seed: int, length: int = 6, depth=(4, 5)) -> Episode:
    rng = np.random.default_rng(seed)
    obs = {
        "object_pos": rng.normal(size=(length + 1, 3)),
        "target_pos": rng.normal(size=(length + 1, 3)) + 5,
        "arm_qpos": rng.normal(size=(length + 1, 7)),
        "is_grasped": np.zeros((length + 1, 1)),
        "head_depth": rng.uniform(0, 20, size=(length + 1, *depth)),
        "hand_depth": rng.uniform(0, 2, size=(length + 1, *depth)),
    }
    with_spec_keys(obs)
    obs = {k: v.astype(np.float32) for k, v in obs.items()}
    return Episode(
        obs, rng.uniform(-0.5, 0.8, size=(length, ACTION_DIM)).astype(np.float32), np.zeros(length, np.float32), seed
    )


def test_normalisation_fit_and_round_trip():
    eps = [_episode(i) for i in range(3)]
    stats = fit_normalization(eps, "mean_std", "min_max", depth_max_m=10.0)
    norm = Normalizer(depth_max_m=10.0)
    norm.load_stats(stats)
    states = torch.as_tensor(np.concatenate([concat_state(e.obs) for e in eps]))
    z = (states - norm.state_shift) / norm.state_scale
    torch.testing.assert_close(z[:, :13].mean(0), torch.zeros(13), atol=1e-5, rtol=0)
    torch.testing.assert_close(z[:, :13].std(0, unbiased=False), torch.ones(13), atol=1e-4, rtol=0)
    assert float(norm.state_scale[13]) == 1.0  # constant is_grasped: scale 1, not a division by ~0
    acts = torch.as_tensor(np.concatenate([e.actions for e in eps]))
    na = norm.normalize_actions(acts)
    assert float(na.min()) == pytest.approx(-1, abs=1e-5) and float(na.max()) == pytest.approx(1, abs=1e-5)
    torch.testing.assert_close(norm.unnormalize_actions(na), acts)
    obs = {k: torch.as_tensor(v[None, :2]) for k, v in eps[0].obs.items()}
    n = norm.normalize_obs(obs)
    assert n["state"].shape == (1, 2, STATE_DIM) and n["head_depth"].shape == (1, 2, 4, 5)
    clipped = torch.as_tensor(eps[0].obs["head_depth"][:2]).clamp(0, 10)
    torch.testing.assert_close(n["head_depth"][0] * norm.depth_scale[0] + norm.depth_shift[0], clipped)
    assert set(norm.state_dict()) >= {"state_shift", "action_scale", "depth_shift"}  # saved with the module
    shift, scale = affine_stats(np.array([[1.0], [3.0]]), "min_max")
    assert shift[0] == 2.0 and scale[0] == 1.0
    with pytest.raises(ValueError, match="normalisation mode"):
        affine_stats(np.zeros((2, 1)), "zscore")
    with pytest.raises(ValueError, match="depth_max_m"):
        Normalizer(depth_max_m=5.0).load_stats(stats)


def test_checkpoint_atomic_layout_and_optimizer_round_trip(tmp_path):
    model = torch.nn.Linear(3, 2)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    model(torch.randn(4, 3)).sum().backward()
    opt.step()
    for step in (1, 2, 3):
        path = save_checkpoint(
            tmp_path,
            kind="demo",
            step=step,
            config={"width": 2},
            tensors={"model": model.state_dict()},
            optimizer=opt,
            extra={"note": step},
            keep_last=2,
        )
    assert path.name == "step-00000003" and latest_checkpoint(tmp_path) == path
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".")) == [
        "LATEST",
        "step-00000002",
        "step-00000003",
    ]
    assert not list(tmp_path.glob(".tmp-*"))
    ck = load_checkpoint(tmp_path, kind="demo")
    assert ck.step == 3 and ck.config == {"width": 2} and ck.extra == {"note": 3}
    for k, v in model.state_dict().items():
        assert torch.equal(ck.tensors["model"][k], v)
    opt2 = torch.optim.AdamW(torch.nn.Linear(3, 2).parameters(), lr=1.0)
    opt2.load_state_dict(ck.optimizer_state)
    ref, got = opt.state_dict(), opt2.state_dict()
    assert got["param_groups"] == json.loads(json.dumps(ref["param_groups"]))
    for pid in ref["state"]:
        for name, v in ref["state"][pid].items():
            assert torch.equal(got["state"][pid][name], v), name
    # a half-written checkpoint (killed mid-write) is ignored and cleaned up by the next save
    (tmp_path / ".tmp-step-00000004-x").mkdir()
    assert latest_checkpoint(tmp_path) == path
    save_checkpoint(tmp_path, kind="demo", step=4, config={}, tensors={"model": model.state_dict()})
    assert not (tmp_path / ".tmp-step-00000004-x").exists()
    with pytest.raises(ValueError, match="kind 'demo', expected 'flow_policy'"):
        load_checkpoint(tmp_path, kind="flow_policy")
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        resolve_checkpoint(tmp_path / "nothing")
