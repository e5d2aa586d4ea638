"""Fast tests of the UI's pieces that need no browser and no simulator: name sanitising, the
run-folder rule, job persistence across a "server restart", result tables, figure builders,
ghost colouring and the base-path integration."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from workbench.panels.export import sanitize_name
from workbench.panels.server import check_run_dir
from workbench.reporting.markdown import results_markdown
from workbench.system.jobs import JobManager, JobRecord, build_argv


# ------------------------------------------------------------------------------------ sanitising
@pytest.mark.parametrize(
    "raw, expected",
    [
        ("fig_candidates", "fig_candidates"),
        ("../../etc/passwd", "etc_passwd"),
        ("my figure (final).pdf", "my_figure_final_.pdf"),
        (".hidden", "hidden"),
        ("a/b\\c:d*e?f", "a_b_c_d_e_f"),
        ("", "export"),
        ("....", "export"),
        ("$(rm -rf ~)", "rm_-rf"),
    ],
)
def test_sanitize_name(raw, expected):
    out = sanitize_name(raw)
    assert out == expected
    assert "/" not in out and "\\" not in out and not out.startswith(".")


def test_sanitize_name_length_and_charset():
    out = sanitize_name("é" * 10 + "x" * 500)
    assert len(out) <= 80 and set(out) <= set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-")


# ------------------------------------------------------------------------------------ run folders
def test_run_dir_inside_runs_is_accepted_resolved_and_never_created(tmp_path):
    runs = tmp_path / "runs"
    (runs / "a").mkdir(parents=True)
    assert check_run_dir(runs / "a", runs_root=runs) == (runs / "a").resolve()
    with pytest.raises(ValueError, match="no such folder"):  # a visitor cannot create folders
        check_run_dir(runs / "new" / "deeper", runs_root=runs)
    assert not (runs / "new").exists()
    # the resolved folder is what the page keeps: re-pointing the link afterwards changes nothing
    (runs / "b").mkdir()
    (runs / "link").symlink_to(runs / "a")
    opened = check_run_dir(runs / "link", runs_root=runs)
    (runs / "link").unlink()
    (runs / "link").symlink_to(tmp_path)
    assert opened == (runs / "a").resolve()


def test_run_dir_outside_runs_is_refused(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    for bad in (tmp_path / "elsewhere", runs / ".." / "elsewhere", Path("/etc"), runs):
        with pytest.raises(ValueError, match="outside"):
            check_run_dir(bad, runs_root=runs)
    # a symlink inside runs/ that points out is still outside
    (runs / "link").symlink_to(tmp_path)
    with pytest.raises(ValueError, match="outside"):
        check_run_dir(runs / "link" / "x", runs_root=runs)


def test_run_dir_from_command_line_may_be_anywhere(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    cli = tmp_path / "elsewhere"
    assert check_run_dir(cli, cli_run_dir=cli, runs_root=runs) == cli.resolve()
    with pytest.raises(ValueError):
        check_run_dir(tmp_path / "other", cli_run_dir=cli, runs_root=runs)


# ------------------------------------------------------------------------------------ jobs
def _python_job(manager: JobManager, code: str) -> JobRecord:
    """Run a python snippet through the job machinery (the verb is only the record's name)."""
    manager.exe = [sys.executable, "-c", code]
    return manager.start(["eval"])


def _wait_status(manager, job_id, statuses, timeout=120):  # generous: a loaded machine
    deadline = time.time() + timeout
    while time.time() < deadline:
        rec = manager.refresh(manager.load(job_id))
        if rec.status in statuses:
            return rec
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} stayed {rec.status}")


def test_job_survives_restart_and_reports_progress_and_results(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    code = (
        "import sys, time, json, pathlib\n"
        "for i in range(0, 101, 25):\n"
        "    sys.stderr.write(f'\\rtrain: {i:3d}%|##| {i}/100'); sys.stderr.flush(); time.sleep(0.15)\n"
        "print('\\nfinished')\n"
        f"pathlib.Path({str(run)!r}, 'eval_results.json').write_text(json.dumps([{{'task': 'nav-place', 'success': 0.5}}]))\n"
    )
    rec = _python_job(JobManager(run), code)
    assert (run / "jobs" / f"{rec.id}.json").exists()
    # a "restarted server": a fresh manager that never saw the process
    fresh = JobManager(run)
    listed = fresh.list()
    assert [r.id for r in listed] == [rec.id] and listed[0].status == "running"
    done = _wait_status(fresh, rec.id, {"done", "failed"})
    assert done.status == "done" and done.returncode == 0
    assert fresh.progress(done) == 100.0
    assert "finished" in fresh.log_tail(done)
    assert "train: 100%" in fresh.log_tail(done)  # the last tqdm state of the \r-redrawn line
    assert [Path(p).name for p in done.results] == ["eval_results.json"]
    table = results_markdown(done.results[0])
    assert "| task | success |" in table and "nav-place" in table


def test_job_progress_from_tqdm_and_cancel(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    manager = JobManager(run)
    rec = _python_job(
        manager, "import sys, time\nsys.stderr.write('\\r 42%|####| 42/100'); sys.stderr.flush()\ntime.sleep(60)"
    )
    deadline = time.time() + 20
    while manager.progress(manager.load(rec.id)) is None and time.time() < deadline:
        time.sleep(0.1)
    assert manager.progress(manager.load(rec.id)) == 42.0
    manager.cancel(rec.id)
    rec = _wait_status(JobManager(run), rec.id, {"cancelled"})
    assert rec.returncode is not None and rec.returncode != 0


def test_failed_job_and_lost_job(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    manager = JobManager(run)
    rec = _python_job(manager, "raise SystemExit(3)")
    rec = _wait_status(manager, rec.id, {"failed"})
    assert rec.returncode == 3
    # a record whose process vanished without an exit status (machine rebooted) reads as lost
    lost = JobRecord(
        id="old-eval",
        verb="eval",
        argv=["eval"],
        run_dir=str(run),
        started=time.time(),
        pid=2**22 + 7,
        status="running",
    )
    manager.save(lost)
    assert manager.refresh(manager.load("old-eval")).status == "lost"


def test_job_ids_cannot_escape(tmp_path):
    with pytest.raises(ValueError):
        JobManager(tmp_path).load("../../etc/passwd")


def test_build_argv_uses_only_existing_flags(tmp_path):
    fields = {"run_dir", "scale", "aggregation", "num_targets"}
    assert build_argv("eval", tmp_path, "cpu", "softmax", 3, fields=fields) == [
        "eval",
        "--run-dir",
        str(tmp_path),
        "--scale",
        "cpu",
        "--aggregation",
        "softmax",
        "--num-targets",
        "3",
    ]
    assert build_argv("train-policy", tmp_path, fields={"run_dir"}) == ["train-policy", "--run-dir", str(tmp_path)]
    with pytest.raises(ValueError):
        build_argv("rm", tmp_path, fields=fields)
    with pytest.raises(ValueError):
        build_argv("eval", tmp_path, "huge", fields=fields)


def test_build_argv_eval_task_method_and_out_inside_run(tmp_path):
    argv = build_argv(
        "eval",
        tmp_path,
        "smoke",
        num_targets=2,
        task="nav-place",
        method="random",
        fields={"run_dir", "scale", "task", "method", "num_targets", "out"},
    )
    assert argv == [
        "eval",
        "--run-dir",
        str(tmp_path),
        "--scale",
        "smoke",
        "--task",
        "nav-place",
        "--method",
        "random",
        "--num-targets",
        "2",
        "--out",
        str(tmp_path / "eval" / "results_nav-place_random_t2.json"),
    ]
    with pytest.raises(ValueError):
        build_argv("eval", tmp_path, task="nav-fly", fields={"task"})


def _eval_results(tmp_path, num_targets=2):
    """A results.json exactly as ``workbench.runners.evaluation.evaluate`` writes it (same keys and
    aggregation code), from hand-made episode records."""
    from workbench.runners.evaluation import SCHEMA, EvalSpec, aggregate, atomic_write_json, validate_results

    spec = EvalSpec(
        task="nav-pick-nav-place",
        method="ours",
        seeds=[0, 1],
        episodes=3,
        num_targets=num_targets,
        scale="smoke",
        max_steps=400,
    )
    records = []
    for s in spec.seeds:
        for j in range(spec.episodes):
            done = (j + s) % (num_targets + 1)
            records.append(
                {
                    "task": spec.task,
                    "method": spec.method,
                    "seed": s,
                    "episode_index": j,
                    "layout_seed": spec.episode(j)[0],
                    "episode_seed": spec.episode(j)[1],
                    "num_targets": num_targets,
                    "max_steps": 400,
                    "steps": 100 + 10 * j,
                    "success": done == num_targets,
                    "targets_done": done,
                    "failure_reason": None if done == num_targets else "step limit 400: in skill pick",
                    "wall_s": 1.0,
                    "rendered_steps": 0,
                    "actor": {},
                    "video": None,
                }
            )
    results = {
        "schema": SCHEMA,
        "task": spec.task,
        "method": spec.method,
        "label": spec.method,
        "scale": spec.scale,
        "run_dir": str(tmp_path),
        "eval_dir": str(tmp_path / "eval" / spec.name),
        "num_targets": num_targets,
        "unseen_layouts": False,
        "max_steps": 400,
        "episode_seed_start": spec.episode_seed_start,
        "num_layouts": spec.num_layouts,
        "seeds": spec.seeds,
        "episodes_per_seed": spec.episodes,
        **aggregate(spec, records),
        "wall_s": 12.3,
        "actor": {},
        "episodes": records,
    }
    validate_results(results)
    path = tmp_path / "eval" / spec.name / "results.json"
    atomic_write_json(path, results)
    return path, results


def test_results_markdown_eval_results_json(tmp_path):
    from workbench.runners.evaluation import format_rate

    path, res = _eval_results(tmp_path)
    md = results_markdown(path)
    assert "**nav-pick-nav-place · ours**" in md and "2 seeds × 3 episodes" in md and "2 targets" in md
    # the headline number is the schema's mean ± std over seeds, per-target rates follow
    assert format_rate(res["success_rate_mean"], res["success_rate_std"]) + " %" in md
    assert "| success (mean ± std over seeds) | ≥ 1 target | ≥ 2 targets | mean steps | wall |" in md
    for p in res["per_seed"]:
        assert f"| {p['seed']} | 3 | {p['success_rate']:.1f} % |" in md
    assert "| in skill pick |" in md  # failure reasons with the step-limit prefix stripped
    assert md.count("| ✓ |") + md.count("| ✗ |") == 6  # one row per episode
    assert "[{" not in md  # no raw JSON dumps of the episode list


def test_eval_results_listed_once(tmp_path):
    """eval writes eval/<name>/results.json and an identical --out copy: the job shows one table."""
    path, _ = _eval_results(tmp_path)
    (tmp_path / "eval" / "results_nav-pick-nav-place_ours_t2.json").write_bytes(path.read_bytes())
    rec = JobRecord(id="e", verb="eval", argv=["eval"], run_dir=str(tmp_path), started=time.time() - 60)
    assert JobManager(tmp_path).result_files(rec) == [path]


def test_results_markdown_csv(tmp_path):
    p = tmp_path / "results.csv"
    p.write_text("method,success\nours,0.8\nrandom,0.3\n")
    md = results_markdown(p)
    assert "| method | success |" in md and "| ours | 0.8 |" in md


# ------------------------------------------------------------------------------------ figures
def _view(k=6, h=8, scores=True):
    from workbench.panels.session import DecisionView, EpisodeSettings
    from workbench.runners.kinematics import integrate_base

    rng = np.random.default_rng(0)
    cands = rng.uniform(-1, 1, (k, h, 10)).astype(np.float32)
    base = integrate_base(np.array([1.0, 2.0, 0.3]), cands)
    base_xyz = np.concatenate([base[..., :2], np.zeros((k, h + 1, 1))], -1)
    ee = base_xyz + np.array([0.3, 0.0, 0.9])
    return DecisionView(
        number=1,
        t=0,
        candidates=cands,
        scores=rng.normal(size=k).astype(np.float32) if scores else None,
        chosen=2,
        selector="uncertainty",
        context={},
        base_pose=np.array([1.0, 2.0, 0.3]),
        arm_qpos=np.zeros(7),
        base_paths=base_xyz,
        ee_paths=ee,
        object_world=np.array([1.5, 2.2, 0.7]),
        target_world=np.array([0.5, 1.0, 0.7]),
        layout=None,
        settings=EpisodeSettings(),
        decide_ms=1.0,
    )


@pytest.mark.parametrize("scores", [True, False])
def test_candidates_figure_writes_three_formats(tmp_path, scores):
    from workbench.reporting.figures import candidates_figure, save_figure

    paths = save_figure(candidates_figure(_view(scores=scores)), tmp_path, "cand")
    assert [p.suffix for p in paths] == [".png", ".svg", ".pdf"]
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and paths[2].read_bytes()[:4] == b"%PDF"
    svg = paths[1].read_text()
    assert "critic score" in svg if scores else "no critic" in svg  # text stays text (svg.fonttype none)
    assert not list(tmp_path.glob(".*tmp"))


def test_returns_figure_line_and_heatmap(tmp_path):
    from workbench.models.train_critic import EpisodeReturns
    from workbench.reporting.figures import figure_to_rgb, returns_figure

    t = np.arange(0, 30)
    its = {i: EpisodeReturns(t, (0.99 ** (29 - t)) * (0.2 * i + (i == 0)), np.full(30, np.nan)) for i in range(3)}
    line = figure_to_rgb(returns_figure(its, 7, "line", label="nav_to_pick"))
    heat = figure_to_rgb(returns_figure(its, 7, "heatmap", upto=1))
    assert line.ndim == 3 and line.shape[2] == 3 and heat.shape[2] == 3
    assert line.std() > 0 and heat.std() > 0
    with pytest.raises(ValueError):
        returns_figure(its, 7, "pie")
    with pytest.raises(ValueError):
        returns_figure({}, 7)


def test_returns_panel_data_reads_return_files(tmp_path):
    """The returns panel lists demos from the trajectory JSON (length, hidden label) and finds
    the critic folders with return files; filters by label and length."""
    from workbench.panels.returns import load_episode_iterations, load_returns_data

    run = tmp_path / "run"
    (run / "demos").mkdir(parents=True)
    meta = {
        "episodes": [
            {"episode_id": 0, "elapsed_steps": 30, "behavior": "pick"},
            {"episode_id": 1, "elapsed_steps": 80, "behavior": "nav_to_place"},
        ]
    }
    (run / "demos" / "trajectory.depth.pd_joint_delta_pos.physx_cpu.h5").write_bytes(b"")
    (run / "demos" / "trajectory.depth.pd_joint_delta_pos.physx_cpu.json").write_text(json.dumps(meta))
    rd = run / "critic-uncertainty" / "returns"
    rd.mkdir(parents=True)
    for it in (0, 1):
        np.savez(
            rd / f"iter_{it}.npz",
            episode_ids=np.array([0, 1]),
            iteration=np.int64(it),
            aggregation=np.str_("uncertainty"),
            gamma=np.float64(0.99),
            horizon=np.int64(8),
            context=np.int64(2),
            stride=np.int64(1),
            return_0=np.full(30, it, np.float16),
            t_0=np.arange(30, dtype=np.int32),
            next_value_0=np.zeros(30, np.float16),
            return_1=np.zeros(80, np.float16),
            t_1=np.arange(80, dtype=np.int32),
            next_value_1=np.zeros(80, np.float16),
        )
    data = load_returns_data(run)
    assert data.aggregations == ["uncertainty"] and data.iterations["uncertainty"] == [0, 1]
    assert [d.episode_id for d in data.filtered("pick")] == [0]
    assert [d.episode_id for d in data.filtered(min_len=50)] == [1]
    per_it = load_episode_iterations(run, "uncertainty", 0, [0, 1])
    assert sorted(per_it) == [0, 1] and float(per_it[1].returns[0]) == 1.0


# ------------------------------------------------------------------------------------ ghosts
def test_score_colors_and_segments():
    from workbench.panels.candidates import path_segments, score_colors

    cols = score_colors(np.array([0.0, 0.5, 1.0]), 3)
    assert cols.shape == (3, 3) and cols.dtype == np.uint8
    assert not np.array_equal(cols[0], cols[2])
    assert np.array_equal(score_colors(np.ones(4), 4)[0], score_colors(np.ones(4), 4)[3])
    paths = np.random.default_rng(0).normal(size=(4, 9, 3))
    seg, col = path_segments(paths, score_colors(np.arange(4.0), 4), z_offset=0.1)
    assert seg.shape == (32, 2, 3) and col.shape == (32, 2, 3)
    np.testing.assert_allclose(seg[0, 1], seg[1, 0])  # segments chain
    np.testing.assert_allclose(seg[0, 0, 2], paths[0, 0, 2] + 0.1, rtol=1e-6)


def test_integrate_base_straight_and_turn():
    from workbench.runners.kinematics import integrate_base

    c = np.zeros((2, 20, 10))
    c[0, :, 0] = 1.0  # 1 m/s for 1 s along yaw 0
    c[1, :, 1] = 0.5  # turn in place at 1.57 rad/s for 1 s
    out = integrate_base(np.array([0.0, 0.0, 0.0]), c)
    np.testing.assert_allclose(out[0, -1], [1.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(out[1, -1], [0.0, 0.0, 0.5 * 3.14], atol=1e-9)


# ------------------------------------------------------------------------------------ candidates camera
def test_candidates_camera_frames_robot_and_ghosts_at_working_distance():
    from workbench.panels.server import candidates_camera

    base = np.array([2.0, 3.0, np.pi / 2])  # facing +y
    ghosts = np.array([[2.0, 3.0, 0.8], [2.1, 3.25, 0.9], [1.9, 3.2, 0.7]])  # a few centimetres of arm motion
    pos, look = candidates_camera(base, ghosts)
    pos, look = np.array(pos), np.array(look)
    assert pos[1] < base[1] and pos[2] > look[2]  # behind the robot (it faces +y) and above
    assert np.linalg.norm(pos - look) >= 1.4  # never a few centimetres from the chunk
    view = (look - pos) / np.linalg.norm(look - pos)
    for p in np.concatenate([ghosts, [[2.0, 3.0, 0.0], [2.0, 3.0, 1.1]]]):
        d = p - pos
        assert np.degrees(np.arccos(d @ view / np.linalg.norm(d))) < 25.0  # inside a 50-degree view
    far = np.array([[2.0, 6.0, 0.0]])  # a long base chunk moves the camera out
    assert np.linalg.norm(np.subtract(*candidates_camera(base, far))) > np.linalg.norm(pos - look)


def test_episode_list_reads_results_files_failed_first(tmp_path):
    from workbench.panels.episodes import episode_label, find_results, load_episode_records, report_markdown

    cell = tmp_path / "eval" / "pick_single_t1_seen_max20_s100000000"
    cell.mkdir(parents=True)
    recs = [
        dict(
            task="pick",
            method="single",
            seed=0,
            episode_index=i,
            layout_seed=i,
            episode_seed=100_000_000 + i,
            num_targets=1,
            max_steps=20,
            steps=20 if i else 7,
            success=i == 0,
            targets_done=0,
            failure_reason=None if i == 0 else "step limit 20: object never grasped (hand 0.09 m from it)",
            actor={"num_candidates": 1, "selector": "single", "execute_horizon": 8},
        )
        for i in range(3)
    ]
    from workbench.runners.evaluation import SCHEMA, EvalSpec, aggregate

    res = {
        "schema": SCHEMA,
        "task": "pick",
        "method": "single",
        "scale": "cpu",
        "seeds": [0],
        "episodes_per_seed": 3,
        **aggregate(EvalSpec(task="pick", method="single", seeds=[0], episodes=3, max_steps=20), recs),
        "episodes": recs,
    }
    (cell / "results.json").write_text(json.dumps(res))
    (tmp_path / "notes.json").write_text("{}")
    assert find_results(tmp_path) == [cell / "results.json"]
    listed = load_episode_records(cell / "results.json")
    assert [r["success"] for r in listed] == [False, False, True]
    assert "✗" in episode_label(listed[0]) and "object never grasped" in episode_label(listed[0])
    with pytest.raises(ValueError, match="not a readable results file"):
        load_episode_records(tmp_path / "notes.json")
    md = report_markdown(
        {
            "steps": (20, 20),
            "success": (False, False),
            "targets_done": (0, 0),
            "finished": True,
            "base_pose_diff_m": 0.0,
            "matches": True,
        }
    )
    assert "matches the record" in md and "0.00 mm" in md


def test_boot_page_carries_the_status_and_never_stays_behind_it():
    from workbench.panels.boot_page import BANNER_ID, BootPage, client_index

    page = BootPage(client_index(), "runs/a", "`runs/a` · starting the simulator ...", min_interval_s=0.2)
    try:
        html = (page.root / "index.html").read_text()
        assert html.index(f'id="{BANNER_ID}"') < html.index('<div id="root"')  # painted in front of the client
        assert "runs/a · starting the simulator ..." in html
        assert page.read() == {"status": "runs/a · starting the simulator ...", "run": "runs/a"}
        page.set_status("`runs/a` · policy ✓ · **driven by the expert**  \n<small>built</small>")
        page.set_status("`runs/a` · t 8")  # inside the interval: held back ...
        assert page.read()["status"] == "runs/a · starting the simulator ..."
        time.sleep(0.4)
        assert page.read()["status"] == "runs/a · t 8"  # ... and written when it ends
        page.set_status("`runs/b` · t 0", run="runs/b")  # another run: at once
        assert page.read() == {"status": "runs/b · t 0", "run": "runs/b"}
    finally:
        page.close()
    assert not page.root.exists()
