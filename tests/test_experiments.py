"""Table writers (paper layout, mean ± std, CSV) and the pipeline's stage skipping."""
from __future__ import annotations

import csv
import io
import json

from workbench.experiments import SCALES, TASKS, table_csv, table_markdown, write_table


def test_table1_layout_and_format():
    cells = {("oracle-expert", "nav-place"): (100.0, 0.0), ("ours", "nav-open-pick-nav-place"): (41.666, 14.43),
             ("skill-transformer", "nav-pick-nav-place"): (25.0, 0.0)}
    md = table_markdown("table1", cells, "cpu")
    lines = md.splitlines()
    assert lines[0] == "| Method | Coordination / Supervision | Nav-Place | Nav-Pick-Nav-Place | Nav-Open-Pick-Nav-Place |"
    assert "| Oracle Planner + Expert Skills | Oracle plan + scripted expert skills | 100.0 ± 0.0 | -- | -- |" in lines
    assert "| Ours | Unlabeled sub-task demos | -- | -- | 41.7 ± 14.4 |" in lines
    # one ST row per task, filled on its own task only (the paper's diagonal)
    assert "| ST<sub>Nav-Pick-Nav-Place</sub> | Skill-labeled full-task demos | -- | 25.0 ± 0.0 | -- |" in lines
    assert "| Ours | 89.3 ± 2.0 | 75.3 ± 2.5 | 68.5 ± 2.4 |" in lines  # the paper's row beside ours


def test_table2_3_4_and_csv(tmp_path):
    md2 = table_markdown("table2", {"single": (8.333, 14.434), "ours": (50.0, 0.0)}, "smoke")
    assert "| Single candidate, no critic | 8.3 ± 14.4 | 61.5 ± 2.4 |" in md2
    assert "| Multiple candidates, random selection | -- | 62.0 ± 2.6 |" in md2
    md3 = table_markdown("table3", {("task-specific", "nav-place"): (75.0, 25.0), ("full", "nav-place"): (50.0, 0.0)}, "cpu")
    assert "| Nav-Place | 2 | 75.0 ± 25.0 | 50.0 ± 0.0 | 87.5 ± 2.1 / 89.3 ± 2.0 |" in md3
    cells4 = {("ours", k): (100.0 - 20 * k, 5.0) for k in range(5)}
    md4 = table_markdown("table4", cells4, "cpu")
    assert "| Ours | 100.0 ± 5.0 | 80.0 ± 5.0 | 60.0 ± 5.0 | 40.0 ± 5.0 | 20.0 ± 5.0 |" in md4
    rows = list(csv.reader(io.StringIO(table_csv("table4", cells4, {("ours", 0): {"seeds": 3, "episodes": 4}}))))
    assert rows[0] == ["table", "row", "column", "mean", "std", "seeds", "episodes_per_seed"]
    assert rows[1] == ["table4", "ours", "0", "100.00", "5.00", "3", "4"]
    md = write_table(tmp_path, "table4", cells4, "cpu")
    assert md.read_text() == md4 and (tmp_path / "tables" / "table4.csv").exists()
    assert json.loads((tmp_path / "tables" / "table4.json").read_text())["cells"][0] == [["ours", 0], [100.0, 5.0]]


def test_cpu_scale_is_documented():
    from workbench import experiments

    s = SCALES["cpu"]
    # the statistics paragraph and the scale table must describe the preset in force
    assert f"{s.seeds} seeds x {s.episodes} episodes = {s.seeds * s.episodes} episodes per cell" in experiments.__doc__
    limits = " / ".join(str(s.max_steps[t]) for t in TASKS)
    assert any(line.split()[:3] == ["cpu", str(s.seeds), str(s.episodes)] and limits in line
               and str(s.chained_max_steps) in line for line in experiments.__doc__.splitlines())


def test_pipeline_skips_finished_stages(tmp_path):
    from workbench.stages import critic_done, demos_done, policy_done
    from workbench.data.demos import write_episodes
    from workbench.models.checkpoint import save_checkpoint

    from eval_fixtures import synthetic_episodes

    assert not demos_done(tmp_path) and not policy_done(tmp_path) and not critic_done(tmp_path, "uncertainty")
    write_episodes(tmp_path / "demos" / "trajectory.depth.pd_joint_delta_pos.physx_cpu.h5", synthetic_episodes(1))
    assert demos_done(tmp_path)
    import torch

    t = {"model": {"w": torch.zeros(1)}}
    save_checkpoint(tmp_path / "policy", kind="flow_policy", step=5, config={}, tensors=t,
                    extra={"train_config": {"steps": 10}})
    assert not policy_done(tmp_path)  # interrupted at step 5 of 10: resume, not skip
    save_checkpoint(tmp_path / "policy", kind="flow_policy", step=10, config={}, tensors=t,
                    extra={"train_config": {"steps": 10}})
    assert policy_done(tmp_path)


def test_experiment_video_flag_reaches_every_evaluation(tmp_path, monkeypatch):
    """`workbench experiment ... --video` asks each evaluation for its per-episode mp4s."""
    from workbench import evaluation
    from workbench.experiments import Stages

    seen = []
    monkeypatch.setattr(evaluation, "evaluate_method", lambda spec, run_dir, **kw: seen.append((spec, kw)) or {})
    Stages(tmp_path, "smoke", video=True).evaluate("nav-place", "oracle-expert")
    Stages(tmp_path, "cpu").evaluate("nav-place", "ours", num_targets=5)
    (spec_v, kw_v), (spec_c, kw_c) = seen
    assert kw_v["video"] is True and kw_c["video"] is False
    assert spec_v.max_steps == SCALES["smoke"].max_steps["nav-place"]
    assert spec_c.max_steps == SCALES["cpu"].chained_max_steps and kw_c["workers"] == SCALES["cpu"].eval_workers


def test_returns_figure_draws_every_kind_even_when_one_kind_has_many_demos():
    from workbench.experiments import demos_per_kind

    labels = {i: "nav_to_place" for i in range(10)} | {10: "place", 11: "nav_to_pick", 12: "place"}
    chosen = demos_per_kind(labels, labels, ("nav_to_place", "nav_to_pick", "place"), 3)
    assert chosen == {"nav_to_place": [0, 1, 2], "nav_to_pick": [11], "place": [10, 12]}
