"""ChunkAgent (context padding, one batched sample per decision, every chunk action executed in
order) and run_episode on a real env."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from eval_fixtures import DEPTH, make_tiny_run
from spec_keys import with_spec_keys

from workbench.runners.agent import ChunkAgent

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    return make_tiny_run(tmp_path_factory.mktemp("run"))


@pytest.fixture(scope="module")
def models(tiny_run):
    from workbench.models.critic import Critic
    from workbench.models.policy import FlowMatchingPolicy

    return FlowMatchingPolicy.from_checkpoint(tiny_run), Critic.from_checkpoint(tiny_run / "critic-uncertainty")


def fake_obs(step: int) -> dict:
    """An env-like obs (batch dim 1, torch) whose values encode the step number."""
    v = float(step)
    return with_spec_keys(
        {
            "object_pos": torch.full((1, 3), v),
            "target_pos": torch.full((1, 3), -v),
            "arm_qpos": torch.full((1, 7), v / 10),
            "is_grasped": torch.zeros(1, 1),
            "head_depth": torch.full((1, DEPTH, DEPTH), 1 + v / 100),
            "hand_depth": torch.full((1, DEPTH, DEPTH), 2.0),
        }
    )


class CountingPolicy:
    """The real policy, counting its sample calls (to prove one batched call per decision)."""

    def __init__(self, policy):
        self.policy, self.config, self.calls = policy, policy.config, []

    def sample(self, obs, num_samples, generator=None, **kw):
        self.calls.append((obs["object_pos"].shape, num_samples))
        return self.policy.sample(obs, num_samples, generator=generator, **kw)


@pytest.mark.parametrize("execute_horizon", [None, 3])
def test_every_chunk_action_runs_in_order(models, execute_horizon):
    policy, critic = models
    counting = CountingPolicy(policy)
    agent = ChunkAgent(counting, critic, selector="uncertainty", num_candidates=5, execute_horizon=execute_horizon)
    h = agent.execute_horizon
    assert h == (policy.config.horizon if execute_horizon is None else 3)
    agent.reset(fake_obs(0))
    executed, decisions = [], []
    for t in range(3 * h):
        a = agent.act(fake_obs(t))
        if t % h == 0:  # a decision just happened
            decisions.append(agent.last_decision)
        executed.append(a)
    assert len(counting.calls) == 3 and all(c == ((1, policy.config.context, 3), 5) for c in counting.calls)
    for i, dec in enumerate(decisions):
        assert dec.candidates.shape == (5, policy.config.horizon, 10)
        # the best lower bound is executed where it clears the policy's own sample, else candidate 0
        assert dec.chosen in (0, int(np.argmax(dec.scores)))
        np.testing.assert_array_equal(np.stack(executed[i * h : (i + 1) * h]), dec.chunk[:h])
    # context padding: at t=0 both frames are the reset obs; later the last C observations
    c = policy.config.context
    np.testing.assert_array_equal(decisions[0].context["object_pos"][:, 0], [0.0] * c)
    np.testing.assert_array_equal(decisions[1].context["object_pos"][:, 0], np.arange(h - c + 1, h + 1))


def test_skipped_observations_and_rescore(models):
    policy, critic = models
    agent = ChunkAgent(policy, critic, selector="uncertainty", num_candidates=4, seed=3)
    agent.reset(fake_obs(0))
    h, c = agent.execute_horizon, agent.context
    needed = []
    for t in range(2 * h):
        obs = fake_obs(t) if (t == 0 or needed[-1]) else None
        agent.act(obs)
        needed.append(agent.needs_observation())
    # only the C observations before each decision are read
    assert needed[:h] == [False] * (h - c) + [True] * c
    dec = agent.last_decision
    other = agent.rescore(dec, "random")
    np.testing.assert_array_equal(other.candidates, dec.candidates)
    assert other.selector == "random" and other.scores is not None
    with pytest.raises(ValueError, match="softmax"):
        agent.rescore(dec, "softmax")  # the critic was trained with uncertainty aggregation


def test_seed_reproducible_and_single(models):
    policy, _ = models
    outs = []
    for _ in range(2):
        agent = ChunkAgent(policy, None, selector="single", num_candidates=1, seed=7)
        agent.reset(fake_obs(0))
        outs.append(np.stack([agent.act(fake_obs(t)) for t in range(10)]))
    np.testing.assert_array_equal(outs[0], outs[1])
    with pytest.raises(ValueError, match="needs a critic"):
        ChunkAgent(policy, None, selector="uncertainty")


def test_run_episode_renders_only_needed_steps(models):
    from workbench.runners.rollout import AgentActor, run_episode
    from workbench.scenes.make import make_env

    policy, critic = models
    env = make_env("nav-place", layout_seed=0, obs_mode="depth", depth_resolution=DEPTH)
    try:
        actor = AgentActor(ChunkAgent(policy, critic, selector="uncertainty", num_candidates=4))
        rec = run_episode(
            env,
            actor,
            task="nav-place",
            method="ours",
            seed=0,
            episode_index=0,
            layout_seed=0,
            episode_seed=5,
            max_steps=16,
        )
        c = policy.config.context
        assert rec.steps == 16 and not rec.success and rec.failure_reason.startswith("step limit 16")
        assert rec.actor["decisions"] == 2
        assert rec.rendered_steps == 1 + 2 * c  # the reset obs + C before each later decision (incl. step 16)
        assert env.unwrapped.obs_mode_struct.visual.depth  # switched back on
    finally:
        env.close()
