"""In-sample planning: which reward a sample gets, the return recursion, candidate weights,
batched gathering, candidate selection, and return stitching across demonstrations."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from spec_keys import with_spec_keys

from workbench.data.episodes import Episode
from workbench.data.samples import build_sample_index, chunk_reward_and_done, gather
from workbench.models.critic import Critic, CriticConfig, select_candidate
from workbench.models.planning import (
    aggregate_value,
    bootstrap_discounts,
    candidate_weights,
    gather_chunks,
    gather_contexts,
    plan_returns,
    unique_next_contexts,
)
from workbench.models.train_critic import read_returns, returns_path, train_critic

torch.set_num_threads(1)  # tiny models: threads only add overhead on the 2 shared cores


# --------------------------------------------------------------------------------------------
# Synthetic data shared with test_critic.py
# --------------------------------------------------------------------------------------------
def stitching_episodes(replicas: int = 3, length: int = 12) -> list[Episode]:
    """Three chained demos per replica: ``nav_a`` (progress 0 -> 1), ``nav_b`` (1 -> 2) and
    ``place`` (2 -> 3, reward 1 on its last step). Each demo starts exactly at the observation
    the previous one ends at (the overlap that lets the critic stitch them); only ``place``
    reaches the reward. Episode ids: 3 * replica + stage."""
    eps = []
    for j in range(replicas):
        y = -0.3 + 0.3 * j
        for stage in range(3):
            p = stage + np.arange(length + 1) / length
            obs = {
                "object_pos": np.stack([p, np.full_like(p, y), np.zeros_like(p)], 1).astype(np.float32),
                "target_pos": np.stack([3 - p, np.full_like(p, -y), np.zeros_like(p)], 1).astype(np.float32),
                "arm_qpos": np.zeros((length + 1, 7), np.float32),
                "is_grasped": np.ones((length + 1, 1), np.float32),
            }
            with_spec_keys(obs)
            actions = np.zeros((length, 10), np.float32)
            rewards = np.zeros(length, np.float32)
            if stage == 2:  # placing: arm moves, gripper opens, task reward at the end
                obs["arm_qpos"][:, 1] = np.arange(length + 1) / length
                actions[:, 3], actions[:, 9] = 0.5, -1.0
                rewards[-1] = 1.0
            else:  # navigating: drive forward holding the object
                actions[:, 0], actions[:, 9] = 1.0, 1.0
            eps.append(Episode(obs, actions, rewards, episode_id=3 * j + stage))
    return eps


class DatasetChunkSampler:
    """TEST-ONLY candidate sampler: returns the dataset's own chunks whose context's last
    observation is nearest to the query's (all ties, drawn uniformly with ``generator``).

    It stands in for a trained flow-matching policy so that these tests check the planning
    mechanics, not policy quality: at an overlapped context (a demo's end = the next demo's
    start) it proposes the next demo's chunk exactly as a well-trained multi-modal policy would.
    """

    KEYS = ("object_pos", "target_pos", "arm_qpos")

    def __init__(self, episodes: list[Episode], context: int, horizon: int):
        index = build_sample_index(episodes, context, horizon)
        ctx = gather_contexts(episodes, index.episode, index.t, context, self.KEYS)
        self.keys = np.concatenate([ctx[k][:, -1] for k in self.KEYS], -1)
        self.chunks = gather_chunks(episodes, index.episode, index.t, horizon)

    def sample(self, obs, num_samples, generator=None):
        q = torch.cat([obs[k][:, -1] for k in self.KEYS], -1).cpu().numpy()
        d = np.linalg.norm(q[:, None] - self.keys[None], axis=-1)
        out = []
        for row in d:
            near = np.flatnonzero(row <= row.min() + 1e-5)
            pick = near[torch.randint(len(near), (num_samples,), generator=generator).numpy()]
            out.append(self.chunks[pick])
        return torch.as_tensor(np.stack(out))


def tiny_config(**kw) -> CriticConfig:
    base = dict(
        context=2,
        horizon=4,
        depth_keys=(),
        d_model=32,
        hidden_dim=64,
        num_candidates=8,
        mc_passes=8,
        iterations=2,
        epochs_per_iteration=40,
        batch_size=36,
        value_batch_size=32,
        lr=1e-3,
        gamma=0.99,
    )
    base.update(kw)
    return CriticConfig(**base)


# --------------------------------------------------------------------------------------------
# Which reward a sample gets, and at which index
# --------------------------------------------------------------------------------------------
def test_chunk_reward_and_done_credits_the_steps_the_chunk_executes():
    g = 0.9
    rewards = np.array([0, 0, 0, 1, 0], np.float32)  # reward received after action 3
    assert chunk_reward_and_done(rewards, 0, 3, g) == (0.0, False)  # actions 0..2: before the reward
    r, done = chunk_reward_and_done(rewards, 1, 3, g)  # actions 1..3: reward at chunk step k=2
    assert done and r == pytest.approx(g**2)
    r, done = chunk_reward_and_done(rewards, 3, 3, g)  # actions 3..4 (truncated chunk): k=0
    assert done and r == pytest.approx(1.0)
    assert chunk_reward_and_done(rewards, 4, 3, g) == (0.0, False)  # after the reward
    # the index applies the same function to every sample
    ep = Episode({"x": np.zeros((6, 1), np.float32)}, np.zeros((5, 10), np.float32), rewards)
    idx = build_sample_index([ep], context=2, horizon=3, gamma=g)
    np.testing.assert_allclose(idx.reward, [0, g**2, g, 1, 0], rtol=1e-6)
    np.testing.assert_array_equal(idx.done, [False, True, True, True, False])


# --------------------------------------------------------------------------------------------
# Return recursion
# --------------------------------------------------------------------------------------------
def _episode(length: int, reward_at: int | None) -> Episode:
    rewards = np.zeros(length, np.float32)
    if reward_at is not None:
        rewards[reward_at] = 1.0
    return Episode({"x": np.zeros((length + 1, 1), np.float32)}, np.zeros((length, 10), np.float32), rewards)


def _reference_returns(index, gamma, v):
    """Per-sample loop over each episode backwards: the slow, obvious version."""
    R = np.zeros(len(index))
    for n in range(len(index) - 1, -1, -1):
        g = gamma ** (index.next_t[n] - index.t[n])
        nxt = index.next_sample[n]
        if index.done[n]:
            boot = 0.0
        elif v is None:
            boot = R[nxt] if nxt >= 0 else 0.0
        else:
            boot = max(R[nxt], v[n]) if nxt >= 0 else v[n]
        R[n] = index.reward[n] + g * boot
    return R


@pytest.mark.parametrize("stride,horizon", [(1, 4), (2, 4), (4, 4), (1, 1)])
def test_plain_returns_are_the_per_step_discounted_returns(stride, horizon):
    gamma = 0.95
    eps = [_episode(13, 12), _episode(9, None), _episode(7, 6), _episode(3, None)]
    index = build_sample_index(eps, context=2, horizon=horizon, stride=stride, gamma=gamma)
    R = plan_returns(index, gamma)
    expected = [
        sum(gamma**k * eps[e].rewards[t + k] for k in range(eps[e].length - t)) for e, t in zip(index.episode, index.t)
    ]
    np.testing.assert_allclose(R, expected, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(bootstrap_discounts(index, gamma), gamma ** (index.next_t - index.t), rtol=1e-6)


@pytest.mark.parametrize("stride,horizon", [(1, 4), (2, 6), (3, 3)])
def test_vectorised_recursion_matches_a_per_sample_loop(stride, horizon):
    rng = np.random.default_rng(0)
    eps = [_episode(int(n), int(n) - 1 if rng.random() < 0.4 else None) for n in rng.integers(1, 30, 12)]
    index = build_sample_index(eps, context=2, horizon=horizon, stride=stride, gamma=0.9)
    v = rng.random(len(index)).astype(np.float32)
    np.testing.assert_allclose(plan_returns(index, 0.9, v), _reference_returns(index, 0.9, v), rtol=1e-5)
    np.testing.assert_allclose(plan_returns(index, 0.9), _reference_returns(index, 0.9, None), rtol=1e-5)


def test_recursion_by_hand_on_two_chunks():
    g = 0.9
    index = build_sample_index([_episode(8, None)], context=1, horizon=4, stride=4, gamma=g)
    assert list(index.next_sample) == [1, -1] and list(index.next_t) == [4, 8]
    v = np.array([0.2, 0.5], np.float32)  # V at s_{0+} (t=4) and at s_{1+} (the final obs, t=8)
    R1 = g**4 * 0.5  # no n+: the value of the final context is the only bootstrap
    R0 = g**4 * max(R1, 0.2)
    np.testing.assert_allclose(plan_returns(index, g, v), [R0, R1], rtol=1e-6)
    v = np.array([0.9, 0.5], np.float32)  # a better continuation from s_{0+} than the demo's own
    np.testing.assert_allclose(plan_returns(index, g, v)[0], g**4 * 0.9, rtol=1e-6)
    # a done sample ignores V entirely
    solved = build_sample_index([_episode(8, 7)], context=1, horizon=4, stride=4, gamma=g)
    assert plan_returns(solved, g, np.array([5.0, 5.0], np.float32))[1] == pytest.approx(g**3)


def test_next_contexts_are_deduplicated_and_end_where_the_chunk_ends():
    eps = [_episode(10, None), _episode(6, 5)]
    index = build_sample_index(eps, context=2, horizon=4)
    ctx = unique_next_contexts(index)
    np.testing.assert_array_equal(ctx.episode[ctx.inverse], index.episode)
    np.testing.assert_array_equal(ctx.t_end[ctx.inverse], index.next_t)
    assert len(ctx) == len(set(zip(index.episode.tolist(), index.next_t.tolist())))
    assert len(ctx) < len(index)  # the last chunks of an episode share its final context


def test_batched_gather_matches_the_sample_convention():
    rng = np.random.default_rng(1)
    eps = []
    for i, n in enumerate([5, 9, 3]):
        obs = {
            "object_pos": rng.normal(size=(n + 1, 3)).astype(np.float32),
            "head_depth": rng.random((n + 1, 4, 5)).astype(np.float32),
        }
        eps.append(Episode(obs, rng.normal(size=(n, 10)).astype(np.float32), np.zeros(n, np.float32), i))
    index = build_sample_index(eps, context=3, horizon=4)
    rows = rng.permutation(len(index))
    ref = gather(eps, index, rows)
    ours = gather_contexts(eps, index.episode[rows], index.t[rows], 3, ["object_pos", "head_depth"])
    for k in ours:
        np.testing.assert_array_equal(ours[k], ref["obs"][k])
    np.testing.assert_array_equal(gather_chunks(eps, index.episode[rows], index.t[rows], 4), ref["actions"])
    ref_next = gather(eps, index, rows, next_context=True)
    ours_next = gather_contexts(eps, index.episode[rows], index.next_t[rows], 3, ["object_pos"])
    np.testing.assert_array_equal(ours_next["object_pos"], ref_next["obs"]["object_pos"])


# --------------------------------------------------------------------------------------------
# Candidate weights
# --------------------------------------------------------------------------------------------
def test_uncertainty_weights_follow_the_paper_equation():
    g = torch.Generator().manual_seed(0)
    q_mc = torch.randn(8, 3, 5, generator=g) * torch.rand(1, 3, 5, generator=g)
    q = q_mc.mean(0)
    w = candidate_weights(q, q_mc, "uncertainty", variance_eps=0.0)
    inv = 1.0 / q_mc.var(0, unbiased=True)
    torch.testing.assert_close(w, inv / inv.sum(-1, keepdim=True))
    torch.testing.assert_close(aggregate_value(q, q_mc, "uncertainty", variance_eps=0.0), (w * q).sum(-1))


def test_high_value_high_variance_candidate_weighs_less_under_uncertainty_than_softmax():
    g = torch.Generator().manual_seed(0)
    q = torch.tensor([[0.9, 0.4, 0.4, 0.4]])  # candidate 0 looks best ...
    spread = torch.tensor([0.3, 0.02, 0.02, 0.02])  # ... but its MC-dropout passes disagree
    q_mc = q + spread * torch.randn(8, 1, 4, generator=g)
    w_unc = candidate_weights(q, q_mc, "uncertainty")
    w_soft = candidate_weights(q, q_mc, "softmax", temperature=1.0, return_std=0.2)
    assert w_soft[0, 0] > 0.5 > w_unc[0, 0]
    assert w_unc[0, 0] < w_soft[0, 0]
    v_unc = aggregate_value(q, q_mc, "uncertainty")
    v_soft = aggregate_value(q, q_mc, "softmax", temperature=1.0, return_std=0.2)
    assert v_unc.item() < v_soft.item()  # the unsupported high value barely lifts V
    with pytest.raises(ValueError, match="aggregation"):
        candidate_weights(q, q_mc, "none")


# --------------------------------------------------------------------------------------------
# Decision-time selection
# --------------------------------------------------------------------------------------------
def _obs(b: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(3)
    return with_spec_keys(
        {
            "object_pos": torch.randn(b, 2, 3, generator=g),
            "target_pos": torch.randn(b, 2, 3, generator=g),
            "arm_qpos": torch.randn(b, 2, 7, generator=g),
            "is_grasped": torch.ones(b, 2, 1),
        }
    )


def test_select_candidate_executes_the_argmax_of_q():
    critic = Critic(tiny_config(aggregation="uncertainty")).eval()
    obs, cand = _obs(3), torch.randn(3, 6, 4, 10, generator=torch.Generator().manual_seed(4))
    idx, scores = select_candidate(critic, obs, cand, "uncertainty")
    torch.testing.assert_close(scores, critic(obs, cand))
    torch.testing.assert_close(idx, scores.argmax(-1))
    critic.train()  # scores never depend on the module mode (no dropout at decision time)
    torch.testing.assert_close(select_candidate(critic, obs, cand, "max")[1], scores)
    r1, _ = select_candidate(critic, obs, cand, "random", torch.Generator().manual_seed(7))
    r2, _ = select_candidate(None, obs, cand, "random", torch.Generator().manual_seed(7))
    torch.testing.assert_close(r1, r2)
    assert select_candidate(None, obs, cand, "single")[0].tolist() == [0, 0, 0]
    with pytest.raises(ValueError, match="trained with aggregation 'uncertainty'"):
        select_candidate(critic, obs, cand, "softmax")
    with pytest.raises(ValueError, match="needs a critic"):
        select_candidate(None, obs, cand, "max")


class _GivenQ:
    """A critic stand-in with given deterministic Q (B, K) and MC-dropout Q (M, B, K)."""

    class config:
        mc_passes, dropout = 4, 0.1

    def __init__(self, q: torch.Tensor, q_mc: torch.Tensor):
        self.q, self.q_mc = q, q_mc

    def scores(self, obs, candidates, passes=0):
        return self.q, self.q_mc[:passes]


def test_a_pessimistic_critic_overrides_the_policys_sample_only_where_it_is_sure():
    cand = torch.zeros(1, 3, 4, 10)
    # candidate 0 (the policy's own sample): 1.0 on average, the dropout passes disagree (std ~1.15);
    # candidate 1: 0.8 on every pass; candidate 2: 0.5 on every pass
    q_mc = torch.tensor([[[2.0, 0.8, 0.5]], [[0.0, 0.8, 0.5]], [[2.0, 0.8, 0.5]], [[0.0, 0.8, 0.5]]])
    critic = _GivenQ(torch.tensor([[1.0, 0.8, 0.5]]), q_mc)
    obs = _obs(1)
    gen = lambda: torch.Generator().manual_seed(0)  # noqa: E731
    assert select_candidate(critic, obs, cand, "max")[0].tolist() == [0]  # pessimism 0: the paper's argmax
    std0 = q_mc[:, 0, 0].std().item()
    idx, scores = select_candidate(critic, obs, cand, "max", generator=gen(), pessimism=1.0)
    torch.testing.assert_close(scores, torch.tensor([[1.0 - std0, 0.8, 0.5]]))  # the lower bounds, shown
    # candidate 1 has the best lower bound (0.8) but it does not clear candidate 0's upper one (2.15)
    assert idx.tolist() == [0]
    # where one does (3.0 on every pass > 2.15), the critic's pick is executed
    q_mc[:, 0, 2] = 3.0
    critic = _GivenQ(torch.tensor([[1.0, 0.8, 3.0]]), q_mc)
    assert select_candidate(critic, obs, cand, "max", generator=gen(), pessimism=1.0)[0].tolist() == [2]
    # ... by the margin the page shows: the best lower bound over candidate 0's upper bound
    idx, scores, bar = select_candidate(critic, obs, cand, "max", generator=gen(), pessimism=1.0, return_threshold=True)
    torch.testing.assert_close(bar, torch.tensor([1.0 + std0]))
    from workbench.panels.candidates import override_line
    from workbench.runners.agent import Decision

    decision = Decision({}, cand[0].numpy(), scores[0].numpy(), int(idx[0]), "max", float(bar[0]))
    assert decision.overrode and decision.margin == pytest.approx(3.0 - 1.0 - std0, abs=1e-5)
    assert "critic overrode" in override_line(decision) and f"{decision.margin:+.4f}" in override_line(decision)
    kept = Decision({}, cand[0].numpy(), np.array([1.0, 0.8, 0.5], np.float32), 0, "max", 1.0)
    assert not kept.overrode and "stood" in override_line(kept)
    # a wider interval (2 std) keeps the policy's sample again: 3.0 < 1.0 + 2 x 1.15
    assert select_candidate(critic, obs, cand, "max", generator=gen(), pessimism=2.0)[0].tolist() == [0]
    # random and single ignore it (their scores stay Q, for display)
    _, shown = select_candidate(critic, obs, cand, "single", pessimism=1.0)
    torch.testing.assert_close(shown, critic.q)


def test_pessimistic_picks_are_seeded_by_the_agent_not_the_global_rng():
    critic = Critic(tiny_config(aggregation="uncertainty")).eval()
    obs, cand = _obs(3), torch.randn(3, 6, 4, 10, generator=torch.Generator().manual_seed(4))
    state = torch.get_rng_state()
    a = select_candidate(critic, obs, cand, "uncertainty", torch.Generator().manual_seed(11), pessimism=1.0)
    assert torch.equal(torch.get_rng_state(), state)  # the masks came from a forked RNG
    torch.manual_seed(123)  # whatever else ran in the process
    b = select_candidate(critic, obs, cand, "uncertainty", torch.Generator().manual_seed(11), pessimism=1.0)
    torch.testing.assert_close(a[1], b[1])
    torch.testing.assert_close(a[0], b[0])
    assert all(
        i in (0, j) for i, j in zip(a[0].tolist(), a[1].argmax(-1).tolist())
    )  # the policy's sample or the best bound
    assert not torch.allclose(a[1], critic(obs, cand))  # a bound below the MC mean, not Q


# --------------------------------------------------------------------------------------------
# Stitching: returns propagate from the placing demo back through the navigation demos
# --------------------------------------------------------------------------------------------
def _stage_returns(out_dir, iteration, stage):
    _, eps = read_returns(returns_path(out_dir, iteration))
    return np.stack([eps[eid].returns for eid in sorted(eps) if eid % 3 == stage])


def test_no_planning_leaves_navigation_returns_at_zero(tmp_path):
    eps = stitching_episodes()
    train_critic(eps, None, tiny_config(aggregation="none", epochs_per_iteration=5), tmp_path, progress=False)
    for it in range(3):
        assert np.all(_stage_returns(tmp_path, it, 0) == 0) and np.all(_stage_returns(tmp_path, it, 1) == 0)
        assert np.all(_stage_returns(tmp_path, it, 2) > 0.8)


@pytest.mark.parametrize("discount, exponent", [("per_chunk", 11 / 4), ("per_step", 11)])
def test_the_discount_is_applied_once_a_chunk_or_every_step(tmp_path, discount, exponent):
    """The placing demo's reward arrives at step 11; its first sample (t = 0, H = 4) is worth
    gamma ** (11 / H) with the paper's per-chunk discount, gamma ** 11 with the per-step one."""
    cfg = tiny_config(aggregation="none", iterations=0, epochs_per_iteration=0, discount=discount, gamma=0.9)
    train_critic(stitching_episodes(), None, cfg, tmp_path, progress=False)
    meta, _ = read_returns(returns_path(tmp_path, 0))
    np.testing.assert_allclose(_stage_returns(tmp_path, 0, 2)[:, 0], 0.9**exponent, rtol=2e-3)  # float16 file
    assert meta["gamma"] == pytest.approx(cfg.step_gamma)


def test_a_critic_saved_before_the_discount_was_selectable_reads_as_per_step():
    saved = tiny_config().to_json()
    del saved["discount"]
    assert CriticConfig.from_json(saved).discount == "per_step"
    with pytest.raises(ValueError, match="discount"):
        tiny_config(discount="per_episode")


@pytest.mark.parametrize("aggregation", ["uncertainty", "softmax"])
def test_planning_stitches_returns_backwards_across_demos(tmp_path, aggregation):
    eps = stitching_episodes()
    cfg = tiny_config(aggregation=aggregation)
    train_critic(eps, DatasetChunkSampler(eps, cfg.context, cfg.horizon), cfg, tmp_path, progress=False)
    place0 = _stage_returns(tmp_path, 0, 2)
    nav_b = [_stage_returns(tmp_path, i, 1) for i in range(3)]
    nav_a = [_stage_returns(tmp_path, i, 0) for i in range(3)]
    assert np.all(nav_a[0] == 0) and np.all(nav_b[0] == 0)  # iteration 0: plain returns
    # iteration 1: nav_b ends where place starts -> non-zero along all of nav_b
    assert nav_b[1].min() > 0.3 * place0[:, 0].min()
    # ... and, within a demo, larger the closer to its end (propagated backwards, discounted)
    assert np.all(np.diff(nav_b[1], axis=1) >= -0.02)
    # iteration 2: one link further back, nav_a picks up what nav_b got in iteration 1
    assert nav_a[2].min() > 0.3 * nav_b[1][:, 0].min()
    assert nav_a[1].max() < 0.5 * nav_a[2].min()  # ... which it had not yet in iteration 1
    # the placing demo keeps its own returns
    np.testing.assert_allclose(_stage_returns(tmp_path, 2, 2), place0, atol=0.1)


@pytest.fixture(scope="module")
def stitching_policy(tmp_path_factory):
    """A real (state-only, tiny) FlowMatchingPolicy trained 600 steps on the stitching demos (at 300
    one of the three nav_b demos' returns after one iteration came out 0.15 or 0.74 depending on
    the initialisation: the policy's candidates there had not yet learned where that demo goes;
    at 600 all three reach 0.77-0.79 with either aggregation)."""
    from workbench.models.policy import FlowMatchingPolicy, FlowPolicyConfig
    from workbench.models.train_policy import PolicyTrainConfig, train_policy

    out = tmp_path_factory.mktemp("policy")
    cfg = FlowPolicyConfig(
        context=2,
        horizon=4,
        depth_keys=(),
        depth_shape=(1, 1),
        d_model=32,
        num_heads=2,
        denoiser_layers=1,
        integration_steps=4,
    )
    train_policy(
        stitching_episodes(),
        out,
        cfg,
        PolicyTrainConfig(
            steps=600, batch_size=32, warmup_steps=20, ema_decay=0.9, checkpoint_every=600, val_fraction=0.0
        ),
        progress=False,
    )
    return FlowMatchingPolicy.from_checkpoint(out)


@pytest.mark.parametrize("aggregation", ["uncertainty", "softmax"])
def test_planning_stitches_with_a_trained_flow_matching_policy(tmp_path, stitching_policy, aggregation):
    """The same propagation with the policy's own candidates (noisy, multi-modal) instead of
    the dataset's chunks."""
    eps = stitching_episodes()
    train_critic(eps, stitching_policy, tiny_config(aggregation=aggregation), tmp_path, progress=False)
    nav_b = [_stage_returns(tmp_path, i, 1) for i in range(3)]
    nav_a = [_stage_returns(tmp_path, i, 0) for i in range(3)]
    assert np.all(nav_a[0] == 0) and np.all(nav_b[0] == 0)
    assert nav_b[1].min() > 0.25  # one iteration: the demo ending where placing starts
    assert nav_a[2].min() > max(0.1, 3 * nav_a[1].max())  # the next iteration: one demo further back


def _demo_and_flipped_q(critic, eps, stage: int) -> tuple[np.ndarray, np.ndarray]:
    from workbench.models.critic.negatives import corrupt

    rows = [e for e, ep in enumerate(eps) if ep.episode_id % 3 == stage]
    ep_idx, t = np.repeat(rows, 8), np.tile(np.arange(8), len(rows))
    keys = tuple(critic.config.state_keys)
    obs = {k: torch.as_tensor(v) for k, v in gather_contexts(eps, ep_idx, t, critic.config.context, keys).items()}
    demo = torch.as_tensor(gather_chunks(eps, ep_idx, t, critic.config.horizon))
    with torch.no_grad():
        q = critic(obs, torch.stack([demo, corrupt(demo, ("gripper",))], 1)).numpy()
    return q[:, 0], q[:, 1]


def test_graded_negatives_teach_the_critic_that_a_flipped_gripper_is_worse(tmp_path):
    """Trained on demos alone, the critic has never seen the placing chunk with its gripper
    flipped (a hold where the demo releases); with the gripper negatives it scores it below the
    demo's chunk by about the graded gap (beta 3: d = 0.32, so ~95 % of the target)."""
    eps = stitching_episodes()
    gaps = {}
    for name, negatives in (("plain", ()), ("negatives", ("gripper",))):
        cfg = tiny_config(aggregation="none", iterations=0, epochs_per_iteration=60, negatives=negatives)
        critic = train_critic(eps, None, cfg, tmp_path / name, progress=False)
        demo, flipped = _demo_and_flipped_q(critic, eps, stage=2)
        gaps[name] = float(np.mean(demo - flipped) / np.mean(demo))
    assert gaps["negatives"] > 0.6, gaps
    assert gaps["negatives"] > gaps["plain"] + 0.3, gaps


def test_negative_kinds_corrupt_what_they_name():
    from workbench.models.critic.negatives import chunk_distance, corrupt, graded_targets

    demo = torch.full((6, 4, 10), 0.5)
    demo[..., 9] = -1.0
    gen = torch.Generator().manual_seed(0)
    flipped = corrupt(demo, ("gripper",), gen)
    assert torch.all(flipped[..., 9] == 1.0) and torch.equal(flipped[..., :9], demo[..., :9])
    noisy = corrupt(demo, ("noise",), gen)
    assert torch.equal(noisy[..., 9], demo[..., 9]) and not torch.equal(noisy, demo) and noisy.abs().max() <= 1.0
    cut = corrupt(demo, ("truncate",), gen)
    assert torch.all(cut[:, 2:, :9] == 0) and torch.equal(cut[:, :2], demo[:, :2]) and torch.all(cut[..., 9] == -1.0)
    assert torch.allclose(chunk_distance(demo, demo), torch.zeros(6))
    r = torch.ones(6)
    assert torch.all(graded_targets(r, demo, flipped, beta=3.0) < graded_targets(r, demo, demo, beta=3.0))
    with pytest.raises(ValueError, match="negative kinds"):
        corrupt(demo, ("shuffle",))
