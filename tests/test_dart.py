"""DART-perturbed collection: executed actions and the expert's labels are recorded apart."""

from __future__ import annotations

import numpy as np

from workbench.scenes.experts.base import ExpertBase, NoiseConfig


class _Still(ExpertBase):
    """A fake expert that drives the arm with one constant command."""

    def act(self, env):
        return self.noisy(np.r_[0.0, 0.0, np.full(7, 0.2), 1.0].astype(np.float32), base_moving=False, arm_moving=True)


def test_perturbation_bursts_touch_only_driven_channels_and_leave_the_label_clean():
    ex = _Still(NoiseConfig(perturb_std=0.3, perturb_rate=0.1, perturb_steps=4), seed=3)
    ex.reset(None, seed=11)
    executed, labels = [], []
    for _ in range(400):
        executed.append(ex.act(None))
        labels.append(ex.label)
    executed, labels = np.array(executed), np.array(labels)
    assert np.all(labels == labels[0])  # the label is the clean command, every step
    diff = np.abs(executed - labels) > 1e-6
    assert not diff[:, 0:2].any() and not diff[:, 9].any()  # base idle, gripper never perturbed
    perturbed = diff[:, 2:9].any(axis=1)
    assert 0.2 < perturbed.mean() < 0.5  # bursts of 4 steps starting at 0.1 a step
    # the same seeds give the same bursts; the perturbation stream leaves the speed draw alone
    again = _Still(NoiseConfig(perturb_std=0.3, perturb_rate=0.1, perturb_steps=4), seed=3)
    again.reset(None, seed=11)
    assert np.array_equal(np.array([again.act(None) for _ in range(400)]), executed)
    clean = _Still(NoiseConfig(), seed=3)
    clean.reset(None, seed=11)
    assert clean.speed == ex.speed


def test_perturbed_collection_trains_on_labels_and_replays_what_ran(tmp_path):
    from workbench.data.collect import CollectConfig, collect
    from workbench.data.demos import load_episodes, write_episodes

    path = collect(
        CollectConfig(
            run_dir=tmp_path,
            modes=("place",),
            per_mode=1,
            num_layouts=1,
            shard_size=1,
            workers=1,
            depth=False,
            perturb=0.3,
        ),
        progress=False,
    )
    ep = load_episodes(path)[0]
    assert ep.executed_actions is not None and not np.array_equal(ep.executed_actions, ep.actions)
    assert np.array_equal(ep.executed_actions[:, 9], ep.actions[:, 9])  # the gripper command is never perturbed
    # the executed actions reproduce the recorded run (what ManiSkill's replay does with `actions`)
    import json

    import gymnasium as gym

    from workbench.scenes.experts import ANY_EPISODE_ENV_ID  # noqa: F401 - registers the env

    meta = json.loads(path.with_suffix(".json").read_text())
    env = gym.make(
        meta["env_info"]["env_id"],
        **{
            k: v
            for k, v in meta["env_info"]["env_kwargs"].items()
            if k in ("obs_mode", "grasp_mode", "robot_uids", "depth_resolution")
        },
    )
    rk = meta["episodes"][0]["reset_kwargs"]
    env.reset(seed=rk["seed"], options=rk["options"])
    info = {}
    for a in ep.executed_actions:
        _, _, _, _, info = env.step(a)
    assert bool(info["success"][0])
    # a split copy (the oracle-BC baseline writes one) keeps both
    copy = write_episodes(tmp_path / "copy" / path.name, [ep])
    back = load_episodes(copy)[0]
    assert np.array_equal(back.actions, ep.actions) and np.array_equal(back.executed_actions, ep.executed_actions)


def test_pre_pose_offset_lies_across_the_axis_within_its_radius_and_is_seeded():
    ex = _Still(NoiseConfig(approach_offset=0.08), seed=2)
    radii = []
    for s in range(20):
        ex.reset(None, seed=s)
        for axis in (np.array([0.0, 0.0, -1.0]), np.array([0.6, 0.8, 0.0])):
            off = ex.pre_pose_offset(axis)
            assert abs(off @ axis) < 1e-9 and np.linalg.norm(off) <= 0.08 + 1e-12
        radii.append(np.linalg.norm(off))
        again = _Still(NoiseConfig(approach_offset=0.08), seed=2)
        again.reset(None, seed=s)
        assert np.array_equal(again.pre_pose_offset(axis), off)
    assert np.ptp(radii) > 0.03  # radii spread over the disc, not one fixed offset
    none = _Still(NoiseConfig(), seed=2)
    none.reset(None, seed=3)
    assert not none.pre_pose_offset(np.array([0.0, 0.0, 1.0])).any()
    # the offset stream leaves the speed draw (and so every clean demo) alone
    assert none.speed == _speed_after_reset(NoiseConfig(approach_offset=0.08), 2, 3)


def _speed_after_reset(noise, seed, episode_seed):
    ex = _Still(noise, seed=seed)
    ex.reset(None, seed=episode_seed)
    return ex.speed
