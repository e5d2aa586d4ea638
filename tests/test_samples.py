"""The context-chunk sample convention of workbench/data/samples.py (see its docstring)."""

from __future__ import annotations

import numpy as np
import pytest
from spec_keys import with_spec_keys

from workbench.data.episodes import ACTION_DIM, GRIPPER_INDEX, Episode
from workbench.data.samples import build_sample_index, gather


def _episode(length: int, episode_id: int = 0, reward_at: int | None = None) -> Episode:
    """Observations and actions that encode their own time index, so every gathered row says
    where it came from: obs 'object_pos'[t] = (t, id, 0); action[t] = 0.01 * (t + 1) in every
    delta slot and a gripper that is +1 then -1 from the middle on."""
    obs = {
        "object_pos": np.stack([np.arange(length + 1), np.full(length + 1, episode_id), np.zeros(length + 1)], 1),
        "target_pos": np.zeros((length + 1, 3)),
        "arm_qpos": np.zeros((length + 1, 7)),
        "is_grasped": np.zeros((length + 1, 1)),
        "head_depth": np.arange(length + 1)[:, None, None] * np.ones((1, 2, 2)),
    }
    obs = with_spec_keys({k: v.astype(np.float32) for k, v in obs.items()})
    actions = np.tile(0.01 * (np.arange(length, dtype=np.float32)[:, None] + 1), (1, ACTION_DIM))
    actions[:, GRIPPER_INDEX] = np.where(np.arange(length) < length // 2, 1.0, -1.0)
    rewards = np.zeros(length, np.float32)
    if reward_at is not None:
        rewards[reward_at] = 1.0
    return Episode(obs, actions, rewards, episode_id)


def test_decision_times_and_start_padding():
    ep = _episode(5)
    index = build_sample_index([ep], context=3, horizon=2, stride=1)
    assert index.t.tolist() == [0, 1, 2, 3, 4]
    batch = gather([ep], index, np.arange(len(index)))
    ctx_times = batch["obs"]["object_pos"][..., 0]
    # context t-C+1 .. t, indices below 0 repeat observation 0
    assert ctx_times.tolist() == [[0, 0, 0], [0, 0, 1], [0, 1, 2], [1, 2, 3], [2, 3, 4]]
    assert batch["obs"]["head_depth"].shape == (5, 3, 2, 2)
    assert batch["obs"]["head_depth"][1, :, 0, 0].tolist() == [0, 0, 1]


def test_end_padding_zero_deltas_and_last_gripper():
    ep = _episode(6)
    index = build_sample_index([ep], context=1, horizon=4)
    chunk = gather([ep], index, np.array([4]))["actions"][0]  # steps 4, 5 are real, then 2 padded
    assert chunk.shape == (4, ACTION_DIM)
    np.testing.assert_array_equal(chunk[:2], ep.actions[4:6])
    deltas = np.delete(chunk[2:], GRIPPER_INDEX, axis=1)
    assert np.all(deltas == 0)
    assert np.all(chunk[2:, GRIPPER_INDEX] == ep.actions[-1, GRIPPER_INDEX]) and ep.actions[-1, GRIPPER_INDEX] == -1
    np.testing.assert_array_equal(gather([ep], index, np.array([0]))["actions"][0], ep.actions[0:4])  # no padding


def test_full_chunks_leave_out_the_end_padded_decision_times():
    """The policy's samples: only decision times whose H actions all happened (a short episode
    keeps its first); every chunk then equals the demo's own actions."""
    ep, short = _episode(6), _episode(3, episode_id=1)
    index = build_sample_index([ep, short], context=1, horizon=4, full_chunks=True)
    assert index.t.tolist() == [0, 1, 2, 0] and index.episode.tolist() == [0, 0, 0, 1]
    chunks = gather([ep, short], index, np.arange(3))["actions"]
    for t in range(3):
        np.testing.assert_array_equal(chunks[t], ep.actions[t : t + 4])
    assert build_sample_index([ep], context=1, horizon=4).t.tolist() == [0, 1, 2, 3, 4, 5]  # the critic's: all


def test_stride_next_t_and_next_sample():
    eps = [_episode(7, 0), _episode(4, 1)]
    index = build_sample_index(eps, context=2, horizon=4, stride=2)
    assert index.episode.tolist() == [0, 0, 0, 0, 1, 1]
    assert index.t.tolist() == [0, 2, 4, 6, 0, 2]
    assert index.next_t.tolist() == [4, 6, 7, 7, 4, 4]  # min(t + H, T)
    # the sample at next_t of the same episode, or -1 past the end / off the stride grid
    assert index.next_sample.tolist() == [2, 3, -1, -1, -1, -1]
    for n, m in enumerate(index.next_sample):
        if m >= 0:
            assert index.episode[m] == index.episode[n] and index.t[m] == index.next_t[n]
    odd = build_sample_index([_episode(9)], context=1, horizon=3, stride=2)
    assert odd.t.tolist() == [0, 2, 4, 6, 8] and odd.next_t.tolist() == [3, 5, 7, 9, 9]
    assert odd.next_sample.tolist() == [-1, -1, -1, -1, -1]  # next_t odd: not on the grid
    # s_{n+}: the context ending at next_t, even for the last chunk (final observation)
    nxt = gather(eps, index, np.array([0, 3, 5]), next_context=True)
    assert "actions" not in nxt
    assert nxt["obs"]["object_pos"][..., 0].tolist() == [[3, 4], [6, 7], [3, 4]]
    assert nxt["obs"]["object_pos"][:, 0, 1].tolist() == [0, 0, 1]  # from the right episode


def test_chunk_reward_and_done():
    ep = _episode(6, reward_at=5)
    gamma = 0.9
    index = build_sample_index([ep], context=1, horizon=3, gamma=gamma)
    assert index.done.tolist() == [False, False, False, True, True, True]
    np.testing.assert_allclose(index.reward, [0, 0, 0, gamma**2, gamma, 1.0], rtol=1e-6)
    none = build_sample_index([_episode(6)], context=1, horizon=3)
    assert not none.done.any() and np.all(none.reward == 0)


def test_invalid_arguments_and_empty_batches():
    with pytest.raises(ValueError, match="stride"):
        build_sample_index([_episode(3)], context=1, horizon=2, stride=0)
    index = build_sample_index([], context=2, horizon=8)
    assert len(index) == 0
    assert gather([], index, np.zeros(0, np.int64))["actions"].shape == (0, 8, ACTION_DIM)
