"""`workbench eval`: every method end-to-end on 2 episodes, the results schema, resume, aggregation."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch
from eval_fixtures import DEPTH, make_tiny_baselines, make_tiny_run, synthetic_episodes

from workbench.runners.evaluation import (
    EvalSpec,
    aggregate,
    episode_path,
    evaluate_method,
    load_results,
    validate_results,
)

torch.set_num_threads(1)
TASK = "nav-place"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = make_tiny_run(tmp_path_factory.mktemp("run"))
    return make_tiny_baselines(d)


@pytest.fixture(scope="module")
def depth_env():
    from workbench.scenes.make import make_env

    env = make_env(TASK, layout_seed=0, obs_mode="depth", depth_resolution=DEPTH)
    yield env
    env.close()


def spec(method, **kw):
    return EvalSpec(
        task=TASK,
        method=method,
        seeds=kw.pop("seeds", [0, 1]),
        episodes=2,
        max_steps=kw.pop("max_steps", 12),
        num_layouts=1,
        scale="smoke",
        **kw,
    )


@pytest.mark.parametrize("method", ["ours", "single", "random", "softmax", "oracle-bc", "skill-transformer"])
def test_learned_methods_end_to_end(run_dir, depth_env, method, tmp_path):
    out = tmp_path / "results.json"
    res = evaluate_method(spec(method), run_dir, out=out, progress=False, num_candidates=4, env=depth_env)
    validate_results(load_results(out))
    assert res["method"] == method and res["seeds"] == [0, 1] and res["episodes_per_seed"] == 2
    assert len(res["episodes"]) == 4 and len(res["per_seed"]) == 2
    for rec in res["episodes"]:
        assert rec["steps"] <= 12 and rec["success"] in (False, True)
        assert rec["success"] or rec["failure_reason"]
        assert (rec["layout_seed"], rec["episode_seed"]) == (0, 100_000_000 + rec["episode_index"])
    if method == "skill-transformer":  # deterministic: evaluated once, copied to seed 1
        assert all(r.get("copied_from_seed") == 0 for r in res["episodes"] if r["seed"] == 1)


def test_oracle_expert_succeeds_on_easy_episodes(run_dir, tmp_path):
    res = evaluate_method(
        spec("oracle-expert", seeds=[0], max_steps=1500), run_dir, out=tmp_path / "r.json", progress=False
    )
    assert res["success_rate_mean"] == 100.0, res["failure_reasons"]
    assert all(r["steps"] < 1500 for r in res["episodes"])


def test_resume_skips_finished_episodes(run_dir, depth_env, tmp_path):
    s = spec("single")
    first = evaluate_method(s, run_dir, out=tmp_path / "a.json", progress=False, env=depth_env)
    eval_dir = Path(first["eval_dir"])
    kept = episode_path(eval_dir, 0, 0)
    redo = episode_path(eval_dir, 1, 1)
    os.utime(kept, (1, 1))  # mark: a rerun that rewrote it would change the mtime
    redo.unlink()
    (redo.parent / (redo.name + ".tmp123")).write_text("{half a reco")  # a kill mid-write
    second = evaluate_method(s, run_dir, out=tmp_path / "b.json", progress=False, env=depth_env)
    assert os.stat(kept).st_mtime == 1
    assert redo.exists() and json.loads(redo.read_text())["seed"] == 1
    strip = lambda rs: [{k: v for k, v in r.items() if k != "wall_s"} for r in rs]  # noqa: E731
    assert strip(first["episodes"]) == strip(second["episodes"])  # seeded: the re-run episode is identical


def test_aggregation_and_schema():
    s = EvalSpec(task="nav-pick-nav-place", method="ours", seeds=[0, 1, 2], episodes=4, num_targets=3)
    recs = []
    done = {0: [3, 1, 0, 2], 1: [3, 3, 0, 1], 2: [1, 0, 0, 0]}
    for seed, ds in done.items():
        for j, d in enumerate(ds):
            recs.append(
                {
                    "seed": seed,
                    "episode_index": j,
                    "steps": 10,
                    "success": d == 3,
                    "targets_done": d,
                    "failure_reason": None if d == 3 else "step limit 9: object never grasped",
                }
            )
    agg = aggregate(s, recs)
    rates = [25.0, 50.0, 0.0]
    assert [p["success_rate"] for p in agg["per_seed"]] == rates
    assert agg["success_rate_mean"] == pytest.approx(25.0)
    assert agg["success_rate_std"] == pytest.approx(np.std(rates, ddof=1))
    assert agg["targets_rate_mean"] == pytest.approx([np.mean([75, 75, 25]), np.mean([50, 50, 0]), 25.0])
    assert agg["failure_reasons"] == {"object never grasped": 9}
    with pytest.raises(ValueError, match="success_rate_std"):
        validate_results(
            {
                "schema": "workbench.eval/1",
                "task": "x",
                "method": "ours",
                "scale": "cpu",
                "seeds": [0],
                "episodes_per_seed": 1,
                "success_rate_mean": 1.0,
                "per_seed": [],
                "episodes": [],
            }
        )
    with pytest.raises(ValueError, match=r"EvalSpec\.num_targets must be in 1\.\.5"):  # the library names its field
        EvalSpec(task="nav-place", method="ours", num_targets=6)
    from workbench.commands.flags import field_to_flag

    assert (
        field_to_flag("EvalSpec.num_targets must be in 1..5, got 6", "EvalSpec")
        == "--num-targets must be in 1..5, got 6"
    )


def test_cli_exit_zero(run_dir, tmp_path):
    from workbench.cli import main

    out = tmp_path / "cli.json"
    rc = main(
        [
            "eval",
            "--run-dir",
            str(run_dir),
            "--task",
            TASK,
            "--method",
            "oracle-expert",
            "--seeds",
            "1",
            "--episodes",
            "1",
            "--max-steps",
            "5",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert rc == 0 and load_results(out)["success_rate_mean"] == 0.0
    assert main(["eval", "--run-dir", str(tmp_path / "nope"), "--task", TASK, "--out", str(out)]) == 2


def test_video_writes_one_mp4_per_episode(run_dir, tmp_path):
    res = evaluate_method(
        spec("single", seeds=[0], max_steps=6, label="video"),
        run_dir,
        out=tmp_path / "v.json",
        progress=False,
        video=True,
    )
    videos = [Path(r["video"]) for r in res["episodes"]]
    assert len(videos) == 2 and all(v.suffix == ".mp4" and v.stat().st_size > 1000 for v in videos)


def test_the_page_session_makes_the_decisions_eval_makes(run_dir, depth_env):
    """One agent: the Scene page's session drives the evaluation's ChunkAgent, so on the same
    episode and seed it sees the same contexts, samples the same candidates and picks the same."""
    from workbench.panels.session import EpisodeSettings, SceneSession
    from workbench.runners.actors import ActorOptions, build_actor
    from workbench.runners.rollout import run_episode

    layout, episode_seed, agent_seed, decisions = 0, 100_000_000, 1, 3
    actor = build_actor("ours", run_dir, TASK, ActorOptions(num_candidates=4))
    horizon = actor.agent.execute_horizon
    eval_decisions = []
    act = actor.act

    def recording_act(env, obs):
        a = act(env, obs)
        if not eval_decisions or actor.agent.last_decision is not eval_decisions[-1]:
            eval_decisions.append(actor.agent.last_decision)
        return a

    actor.act = recording_act
    run_episode(
        depth_env,
        actor,
        task=TASK,
        method="ours",
        seed=agent_seed,
        episode_index=0,
        layout_seed=layout,
        episode_seed=episode_seed,
        max_steps=decisions * horizon,
    )

    session = SceneSession(
        run_dir,
        num_candidates=4,
        selector="uncertainty",
        settings=EpisodeSettings(TASK, layout, episode_seed, agent_seed=agent_seed),
    )
    shown = []
    session.add_listener(type("Rec", (), {"on_decision": lambda self, s, view: shown.append(view.raw)})())
    session.start()
    try:
        assert session.wait_ready(600) and session.agent_ready, session.state.message
        for _ in range(decisions - 1):
            session.call(lambda s: s.run_to_next_decision())
    finally:
        session.stop()
    assert len(eval_decisions) == len(shown) == decisions
    for mine, theirs in zip(shown, eval_decisions):
        for key in theirs.context:
            np.testing.assert_allclose(mine.context[key], theirs.context[key], atol=1e-6)
        np.testing.assert_array_equal(mine.candidates, theirs.candidates)
        assert mine.chosen == theirs.chosen and mine.selector == theirs.selector == "uncertainty"


@pytest.mark.parametrize("method", ["ours", "single"])
def test_an_episode_opened_from_its_record_replays_to_the_recorded_end(run_dir, depth_env, method, tmp_path):
    """The page's episode browser: open an eval record in the scene session and step it to the
    end; steps, success and the end state (base pose, object position) are the recorded ones."""
    from workbench.panels.session import SceneSession

    res = evaluate_method(
        spec(method, seeds=[1], max_steps=20),
        run_dir,
        out=tmp_path / "r.json",
        progress=False,
        num_candidates=4,
        env=depth_env,
    )
    record = res["episodes"][0]
    assert record["end_state"]["base_pose"] and record["end_state"]["object"]
    session = SceneSession(run_dir, num_candidates=16, selector="random").start()
    try:
        assert session.wait_ready(600), session.state.message
        session.call(lambda s: s.open_episode(record))
        report = session.call(lambda s: s.replay_to_end(), timeout=600)
    finally:
        session.stop()
    assert report["matches"], report
    assert report["steps"] == (record["steps"], record["steps"]) and report["base_pose_diff_m"] < 1e-3
    with pytest.raises(ValueError, match="replays the agent methods"):
        SceneSession(run_dir).open_episode({**record, "method": "oracle-expert"})


def test_skill_transformer_resumes_after_a_kill_to_the_same_weights(tmp_path, monkeypatch):
    """A Skill Transformer killed after a checkpoint continues from it (weights, optimizer, batch
    sampler) and ends where an uninterrupted training ends; only the final one counts as done."""
    import torch

    from workbench.models.baselines import skill_transformer as st

    eps = synthetic_episodes(2, length=10)
    labels = {ep.episode_id: np.array(["nav_to_place"] * 5 + ["place"] * 5) for ep in eps}
    cfg = st.SkillTransformerConfig(
        context=2,
        depth_keys=(),
        d_model=16,
        num_heads=2,
        layers=1,
        steps=4,
        batch_size=8,
        state_keys=("object_pos", "base_scan", "place_waypoint"),
    )
    monkeypatch.setattr(st, "CHECKPOINT_EVERY", 2)
    st.train_skill_transformer(eps, labels, cfg, tmp_path / "ref", progress=False)
    original = st.save_checkpoint

    def save_then_die(*a, **kw):
        original(*a, **kw)
        raise KeyboardInterrupt

    monkeypatch.setattr(st, "save_checkpoint", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        st.train_skill_transformer(eps, labels, cfg, tmp_path / "run", progress=False)
    assert not st.skill_transformer_done(tmp_path / "run")
    monkeypatch.setattr(st, "save_checkpoint", original)
    st.train_skill_transformer(eps, labels, cfg, tmp_path / "run", progress=False)
    assert st.skill_transformer_done(tmp_path / "run")
    a, b = st.load_skill_transformer(tmp_path / "ref"), st.load_skill_transformer(tmp_path / "run")
    for k, v in a.state_dict().items():
        torch.testing.assert_close(b.state_dict()[k], v, msg=k)
