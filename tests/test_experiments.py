"""Table writers (paper layout, mean ± std, CSV) and the pipeline's stage skipping."""

from __future__ import annotations

import csv
import io
import json

import pytest

from workbench.experiments.tables import table_markdown, task_cell, write_table
from workbench.presets import EXPERIMENT_PRESETS
from workbench.reporting.rates import mcnemar_exact, paired_comparison
from workbench.vocabulary import TASKS


def results(successes, seeds=(0,), task="nav-place", targets=None, **kw):
    """A results.json of one cell: episode j of seed s succeeds where successes[s][j]."""
    eps = [
        {
            "seed": s,
            "episode_index": j,
            "success": bool(ok),
            "targets_done": (targets or {}).get(j, int(ok)),
            "failure_reason": None if ok else "step limit 900: base 0.31 m from the goal",
            "steps": 10,
        }
        for s, row in zip(seeds, successes)
        for j, ok in enumerate(row)
    ]
    rates = [100.0 * sum(r) / len(r) for r in successes]
    import numpy as np

    n_t = 5 if targets else 1
    tr = [
        [100.0 * np.mean([e["targets_done"] >= k + 1 for e in eps if e["seed"] == s]) for k in range(n_t)]
        for s in seeds
    ]
    return {
        "task": task,
        "num_targets": n_t,
        "episode_seed_start": 100_000_000,
        "unseen_layouts": False,
        "num_layouts": 12,
        "max_steps": 900,
        "seeds": list(seeds),
        "episodes_per_seed": len(successes[0]),
        "success_rate_mean": float(np.mean(rates)),
        "success_rate_std": float(np.std(rates, ddof=1)) if len(rates) > 1 else 0.0,
        "targets_rate_mean": list(np.mean(tr, 0)),
        "targets_rate_std": [0.0] * n_t,
        "episodes": eps,
        **kw,
    }


def test_mcnemar_exact_matches_the_binomial_tail():
    assert mcnemar_exact(0, 0) == 1.0
    assert abs(mcnemar_exact(10, 2) - 2 * (1 + 12 + 66) / 2**12) < 1e-12
    assert mcnemar_exact(2, 10) == mcnemar_exact(10, 2)
    assert mcnemar_exact(5, 5) == 1.0  # capped at 1


def test_paired_comparison_counts_the_discordant_episodes():
    a = results([[1, 1, 1, 0, 1, 0]])
    b = results([[1, 0, 0, 0, 1, 1]])
    c = paired_comparison("ours", a, "single", b)
    assert (c.episodes, c.a_successes, c.b_successes, c.only_a, c.only_b) == (6, 4, 3, 2, 1)
    assert abs(c.difference - 100 / 6) < 1e-9 and c.p_value == 1.0
    with pytest.raises(ValueError, match="max_steps"):
        paired_comparison("ours", a, "other", {**b, "max_steps": 1800})


def test_cells_print_the_wilson_interval_and_seed_spread():
    one = task_cell(results([[1] * 45 + [0] * 5]))
    assert (one["successes"], one["episodes"], one["seeds"]) == (45, 50, 1)
    assert one["failure_reasons"] == {"step limit #: base # m from the goal": 5}
    md = table_markdown("table2", {"single": one}, "cpu")
    assert "| Single candidate, no critic | 90 [79, 96] (45/50) | 61.5 ± 2.4 |" in md
    three = task_cell(results([[1, 1], [1, 0], [0, 0]], seeds=(0, 1, 2)))
    assert table_markdown("table2", {"ours": three}, "cpu").count("50.0 ± 50.0; 50 [19, 81] (3/6)") == 1


def test_table1_has_a_block_per_split_and_the_paper_beside_it():
    cell = task_cell(results([[1] * 10]))
    cells = {
        ("seen", "oracle-expert", "nav-place"): cell,
        ("seen", "skill-transformer", "nav-pick-nav-place"): cell,
        ("unseen", "ours", "nav-open-pick-nav-place"): cell,
    }
    lines = table_markdown("table1", cells, "cpu").splitlines()
    assert lines[0].startswith("### training layouts") and any(x.startswith("### unseen layouts") for x in lines)
    assert (
        "| Oracle Planner + Expert Skills | Oracle plan + scripted expert skills | 100 [72, 100] (10/10) | -- | -- |"
        in lines
    )
    # one ST row per task, filled on its own task only (the paper's diagonal)
    assert (
        "| ST<sub>Nav-Pick-Nav-Place</sub> | Skill-labeled full-task demos | -- | 100 [72, 100] (10/10) | -- |" in lines
    )
    assert "| Ours | Unlabeled sub-task demos | -- | -- | 100 [72, 100] (10/10) |" in lines
    assert "| Ours | 89.3 ± 2.0 | 75.3 ± 2.5 | 68.5 ± 2.4 |" in lines  # the paper's row


def test_table4_counts_targets_and_the_files_are_written(tmp_path):
    r = results([[1, 1, 0, 1]], targets={0: 5, 1: 2, 2: 0, 3: 1})
    cells = {("ours", k): task_cell(r, k) for k in range(5)}
    assert [cells[("ours", k)]["successes"] for k in range(5)] == [3, 2, 1, 1, 1]
    md4 = table_markdown("table4", cells, "cpu")
    assert "| Ours | 75 [30, 95] (3/4) | 50 [15, 85] (2/4) | 25 [5, 70] (1/4) |" in md4
    pair = paired_comparison("ours", r, "single", results([[0, 1, 0, 1]], targets={1: 1, 3: 1}))
    md = write_table(tmp_path, "table4", cells, "cpu", [pair])
    assert "| ours | single | 4 | 3 | 2 | 1 | 0 | +25 | 1 |" in md.read_text()
    rows = list(csv.reader(io.StringIO((tmp_path / "tables" / "table4.csv").read_text())))
    assert rows[1][:4] == ["table4", "ours/0", "3", "4"]
    saved = json.loads((tmp_path / "tables" / "table4.json").read_text())
    assert saved["cells"][0]["key"] == ["ours", 0] and saved["comparisons"][0]["only_a"] == 1


def test_scales_are_documented_as_the_presets_in_force():
    from workbench.experiments import run as experiments

    doc = " ".join(experiments.__doc__.split())
    for name in ("smoke", "cpu", "paper"):
        s = EXPERIMENT_PRESETS[name]
        assert f"{name}: {s.seeds} " in doc and f"x {s.episodes}" in doc
    limits = " / ".join(str(EXPERIMENT_PRESETS["cpu"].max_steps[t]) for t in TASKS)
    assert f"step limits {limits} at smoke and cpu" in doc


def test_pipeline_skips_finished_stages(tmp_path):
    from eval_fixtures import synthetic_episodes

    from workbench.data.demos import write_episodes
    from workbench.models.checkpoint import save_checkpoint
    from workbench.stages import critic_done, demos_done, policy_done

    assert not demos_done(tmp_path) and not policy_done(tmp_path) and not critic_done(tmp_path, "uncertainty")
    write_episodes(tmp_path / "demos" / "trajectory.depth.pd_joint_delta_pos.physx_cpu.h5", synthetic_episodes(1))
    assert demos_done(tmp_path)
    import torch

    t = {"model": {"w": torch.zeros(1)}}
    save_checkpoint(
        tmp_path / "policy", kind="flow_policy", step=5, config={}, tensors=t, extra={"train_config": {"steps": 10}}
    )
    assert not policy_done(tmp_path)  # interrupted at step 5 of 10: resume, not skip
    save_checkpoint(
        tmp_path / "policy", kind="flow_policy", step=10, config={}, tensors=t, extra={"train_config": {"steps": 10}}
    )
    assert policy_done(tmp_path)


def test_experiment_video_flag_reaches_every_evaluation(tmp_path, monkeypatch):
    """`workbench experiment ... --video` asks each evaluation for its per-episode mp4s."""
    from workbench.experiments.work import TableWork
    from workbench.runners import evaluation

    seen = []
    monkeypatch.setattr(evaluation, "evaluate_method", lambda spec, run_dir, **kw: seen.append((spec, kw)) or {})
    TableWork(tmp_path, "smoke", video=True).evaluate("nav-place", "oracle-expert")
    TableWork(tmp_path, "cpu").evaluate("nav-place", "ours", num_targets=5)
    (spec_v, kw_v), (spec_c, kw_c) = seen
    assert kw_v["video"] is True and kw_c["video"] is False
    assert spec_v.max_steps == EXPERIMENT_PRESETS["smoke"].max_steps["nav-place"]
    assert (
        spec_c.max_steps == EXPERIMENT_PRESETS["cpu"].chained_max_steps
        and kw_c["workers"] == EXPERIMENT_PRESETS["cpu"].eval_workers
    )


def test_returns_figure_draws_every_kind_even_when_one_kind_has_many_demos():
    from workbench.experiments.run import demos_per_kind

    labels = {i: "nav_to_place" for i in range(10)} | {10: "place", 11: "nav_to_pick", 12: "place"}
    chosen = demos_per_kind(labels, labels, ("nav_to_place", "nav_to_pick", "place"), 3)
    assert chosen == {"nav_to_place": [0, 1, 2], "nav_to_pick": [11], "place": [10, 12]}


def test_experiment_all_runs_every_table_and_the_figure_in_one_folder(tmp_path, monkeypatch):
    from workbench.commands.experiment import ALL_TABLES, ExperimentArgs, run
    from workbench.experiments import run as experiments

    seen = []
    monkeypatch.setattr(
        experiments,
        "run_experiment",
        lambda name, run_dir, *a, **kw: seen.append((name, run_dir)) or tmp_path / f"{name}.md",
    )
    run(ExperimentArgs(name="all", run_dir=tmp_path, progress=False))
    assert [n for n, _ in seen] == list(ALL_TABLES) and {d for _, d in seen} == {tmp_path}
    assert set(ALL_TABLES) == set(experiments.TABLES) - {"skills"}
