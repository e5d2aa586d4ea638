"""`workbench critic-report` on a tiny run: every labelled mode gets its first-chunk target (the
critic's own return file), its MC-dropout std and the held-out spread of Q over K samples (seconds)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from eval_fixtures import make_tiny_run, synthetic_episodes
from in_process import run_cli

from workbench.data.demos import write_episodes
from workbench.models.critic import Critic
from workbench.models.train_critic import read_returns, return_iterations

LABELS = ["nav_to_pick", "pick", "nav_to_place", "place"]
TRAJ = "demos/trajectory.depth.pd_joint_delta_pos.physx_cpu.h5"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    run = make_tiny_run(tmp_path_factory.mktemp("run"), aggregations=())
    eps = synthetic_episodes(n=8, length=24)
    write_episodes(run / TRAJ, eps, labels=[LABELS[i % 4] for i in range(8)])
    write_episodes(run / "heldout" / TRAJ, synthetic_episodes(n=4, length=24, seed=5), labels=LABELS)
    from workbench.models.critic import CriticConfig
    from workbench.models.policy import FlowMatchingPolicy
    from workbench.models.train_critic import train_critic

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
    return run


def test_the_report_gives_every_mode_its_targets_noise_and_spread(run):
    out = run_cli("critic-report", "--run-dir", str(run), "--heldout", str(run / "heldout"), "--no-progress")
    assert out.returncode == 0, out.stderr[-2000:]
    report = json.loads((run / "critic-report" / "critic-uncertainty" / "critic_report.json").read_text())
    modes = {m["mode"]: m for m in report["modes"]}
    assert set(modes) == set(LABELS) and report["discount"] == "per_chunk"
    critic_dir = run / "critic-uncertainty"
    _, last = read_returns(critic_dir / "returns" / f"iter_{return_iterations(critic_dir)[-1]}.npz")
    place = [last[i].returns[0] for i in range(8) if LABELS[i % 4] == "place"]
    assert modes["place"]["first_target"] == pytest.approx(float(np.mean(place)), rel=1e-5)
    for m in modes.values():
        assert m["demos"] == 2 and m["heldout_contexts"] == 6  # one held-out demo a mode, 6 decision times
        assert m["first_mc_std"] > 0 and m["mc_std"] > 0 and np.isfinite(m["spread_over_std"])
        assert 0.0 <= m["demo_above_median"] <= 1.0
    assert "| place |" in out.stdout and (run / "critic-report" / "critic-uncertainty" / "critic_report.md").is_file()
    Critic.from_checkpoint(critic_dir)  # the report changed nothing it read


def test_a_missing_critic_folder_is_a_one_line_error(run, tmp_path):
    out = run_cli("critic-report", "--run-dir", str(run), "--critic", str(tmp_path / "nope"))
    errors = [line for line in out.stderr.splitlines() if not line.startswith("threads:")]
    assert out.returncode == 2 and len(errors) == 1 and errors[0].startswith("workbench: error: --critic")


def test_missing_heldout_demos_are_collected_from_the_development_block(tmp_path, monkeypatch):
    import workbench.data.collect as collect_module
    from workbench.reporting.critic_report import HELDOUT_SEED_OFFSET, heldout_demos

    seen = []

    def fake_collect(config, progress=True):
        seen.append(config)
        traj = tmp_path / "heldout" / "demos" / "trajectory.state_dict.pd_joint_delta_pos.physx_cpu.h5"
        traj.parent.mkdir(parents=True, exist_ok=True)
        traj.touch()

    monkeypatch.setattr(collect_module, "collect", fake_collect)
    path = heldout_demos(tmp_path / "run", tmp_path / "heldout", per_mode=3, scale="smoke", depth=False)
    (config,) = seen
    assert path.parent.parent == tmp_path / "heldout" and config.resume
    assert config.episode_seed_offset == HELDOUT_SEED_OFFSET and config.per_mode == 3
    assert heldout_demos(tmp_path / "run", tmp_path / "heldout", 3, "smoke", False) == path and len(seen) == 1
