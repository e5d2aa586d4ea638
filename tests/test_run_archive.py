"""`workbench archive` / `restore`: what an archive keeps, and that a restored cell is replayed before
its records are seeded (tiny models, a 12-step cell: seconds)."""

from __future__ import annotations

import json
import shutil

import pytest
import torch
from eval_fixtures import make_tiny_baselines, make_tiny_run

from workbench.experiments.archive import archive_run, restore_run
from workbench.runners.evaluation import EvalSpec, episode_path, evaluate_method, read_record

torch.set_num_threads(1)
SPEC = EvalSpec(task="nav-place", method="single", seeds=[0], episodes=2, max_steps=12, num_layouts=1, scale="smoke")


@pytest.fixture(scope="module")
def archived(tmp_path_factory):
    run = make_tiny_baselines(make_tiny_run(tmp_path_factory.mktemp("run")))
    res = evaluate_method(SPEC, run, progress=False)
    (run / "demos").mkdir(exist_ok=True)
    (run / "demos" / "trajectory.h5").write_bytes(b"demos stay behind")
    step = run / "policy" / (run / "policy" / "LATEST").read_text().strip()
    (step / "optimizer.safetensors").write_bytes(b"resume-only state")
    critic = run / "critic-uncertainty"
    (critic / "state.json").write_text("{}")
    for name in ("returns/iter_0.npz", "candidates/iter_1.npy"):
        (critic / name).parent.mkdir(exist_ok=True)
        (critic / name).write_bytes(b"0")
    dest = tmp_path_factory.mktemp("archive")
    return run, dest, archive_run(run, dest), res


def test_archive_keeps_the_newest_weights_and_the_cells_not_demos_or_optimizer_state(archived):
    run, dest, files, _ = archived
    parts = {p for f in files for p in f.parts}
    assert "demos" not in parts and "episodes" not in parts and "tb" not in parts
    assert not any(f.name.startswith("optimizer") for f in files) and "candidates" not in parts
    step = (run / "policy" / "LATEST").read_text().strip()
    assert (dest / "policy" / step / "model.safetensors").is_file()
    assert (dest / "eval" / SPEC.name / "results.json").is_file()
    assert (dest / "critic-uncertainty" / "state.json").is_file()
    assert (dest / "critic-uncertainty" / "returns" / "iter_0.npz").is_file()
    assert (dest / "critic-softmax" / "checkpoints" / "LATEST").is_file()
    st = run / "baselines" / "skill-transformer" / "nav-place"
    assert (dest / st.relative_to(run) / (st / "LATEST").read_text().strip() / "model.safetensors").is_file()
    assert any((run / "baselines" / "oracle-bc").rglob("LATEST"))
    assert "oracle-bc" not in parts  # the BC skills are re-trained, not carried


def test_archiving_again_after_more_training_drops_the_older_step(archived):
    run, dest, _, _ = archived
    step = (run / "policy" / "LATEST").read_text().strip()
    older = dest / "policy" / "step-00000000"  # archived mid-training, before the newest step
    older.mkdir()
    (older / "model.safetensors").write_bytes(b"superseded weights")
    archive_run(run, dest)
    assert not older.exists() and (dest / "policy" / step / "model.safetensors").is_file()
    assert (dest / "policy" / "LATEST").read_text().strip() == step


def test_restore_replays_a_cell_then_seeds_its_records_so_a_rerun_runs_nothing(archived, tmp_path):
    _, dest, _, res = archived
    new = tmp_path / "new"
    outcomes = restore_run(dest, new, verify=1)
    assert [(o.name, o.outcome) for o in outcomes] == [(SPEC.name, "seeded")]
    seeded = [read_record(episode_path(new / "eval" / SPEC.name, 0, j)) for j in range(2)]
    assert [r["steps"] for r in seeded] == [r["steps"] for r in res["episodes"]]
    assert all(r["carried"]["verified_episodes"] == 1 for r in seeded)
    again = evaluate_method(SPEC, new, progress=False)
    assert [r["end_state"] for r in again["episodes"]] == [r["end_state"] for r in res["episodes"]]
    assert [o.outcome for o in restore_run(dest, new, verify=1)] == ["present"]


def test_restore_refuses_a_cell_other_weights_made_and_defers_one_without_weights(archived, tmp_path):
    _, dest, _, _ = archived
    forged = tmp_path / "forged"
    shutil.copytree(dest, forged)
    path = forged / "eval" / SPEC.name / "results.json"
    res = json.loads(path.read_text())
    res["episodes"][0]["end_state"]["base_pose"][0] += 0.01
    path.write_text(json.dumps(res))
    out = restore_run(forged, tmp_path / "a", verify=1)
    assert out[0].outcome == "mismatch" and "end_state.base_pose" in out[0].detail
    assert read_record(episode_path(tmp_path / "a" / "eval" / SPEC.name, 0, 1)) is None
    shutil.rmtree(forged / "policy")
    assert restore_run(forged, tmp_path / "b", verify=1)[0].outcome == "deferred"


def test_an_experiment_with_an_archive_archives_each_cell_and_a_fresh_run_takes_it_back(tmp_path):
    from workbench.experiments.work import TableWork

    archive = tmp_path / "archive"
    first = TableWork(tmp_path / "a", "smoke", progress=False, archive=archive).evaluate("nav-place", "oracle-expert")
    cell = archive / "eval" / first["eval_dir"].split("/")[-1] / "results.json"
    assert cell.is_file()
    made = cell.read_bytes()
    # the same run again carries every record: the archive keeps the seconds that made the cell
    assert (
        TableWork(tmp_path / "a", "smoke", progress=False, archive=archive).evaluate("nav-place", "oracle-expert")[
            "wall_s"
        ]
        < 1
    )
    assert cell.read_bytes() == made
    again = TableWork(tmp_path / "b", "smoke", progress=False, archive=archive).evaluate("nav-place", "oracle-expert")
    assert [r["end_state"] for r in again["episodes"]] == [r["end_state"] for r in first["episodes"]]
    assert all("carried" in r for r in again["episodes"])
    assert cell.read_bytes() == made  # a fresh run that carried the cell leaves it as it was made


def test_tables_from_an_archive_read_its_cells_without_training_or_replay_and_name_a_missing_one(tmp_path):
    from workbench.experiments import run_experiment
    from workbench.experiments.work import ArchivedTableWork, TableWork

    archive = tmp_path / "archive"
    first = TableWork(tmp_path / "a", "smoke", progress=False, archive=archive).evaluate("nav-place", "oracle-expert")
    st = ArchivedTableWork(tmp_path / "b", "smoke", archive)
    st.main_agent(), st.bc_skills("nav-place"), st.skill_transformer("nav-place")  # train nothing
    assert st.evaluate("nav-place", "oracle-expert")["episodes"] == first["episodes"]
    assert not (tmp_path / "b" / "eval").exists() and not (tmp_path / "b" / "policy").exists()
    with pytest.raises(FileNotFoundError, match="nav-place_ours_t1_seen.*lacks this cell"):
        st.evaluate("nav-place", "ours")
    with pytest.raises(FileNotFoundError, match="lacks this cell"):  # table 1 needs every method's cells
        run_experiment("table1", tmp_path / "b", "smoke", archive=archive, from_archive=True)
    with pytest.raises(ValueError, match="needs --archive"):
        run_experiment("table2", tmp_path / "b", "smoke", from_archive=True)
    # table 2's four cells, each an archived copy of that cell's records: the table is written from them
    from workbench.experiments.tables import TABLE2_ROWS

    for m in TABLE2_ROWS:
        name = st._spec("nav-open-pick-nav-place", m, 1, None, False).name
        (archive / "eval" / name).mkdir(parents=True)
        (archive / "eval" / name / "results.json").write_text(json.dumps({**first, "method": m}))
    out = run_experiment("table2", tmp_path / "b", "smoke", archive=archive, from_archive=True)
    k = sum(bool(e["success"]) for e in first["episodes"])
    assert out.read_text().count(f"({k}/{len(first['episodes'])})") == len(TABLE2_ROWS)
    assert (archive / "tables" / out.name).is_file()  # the table travels with the archive
