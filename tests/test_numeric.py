"""The numeric mode of runs of record (workbench/numeric.py): the same episode's record whatever
``--workers`` is, a fingerprint in every cell and checkpoint, and a restore that tells another
numeric path (``MKL_CBWR=COMPATIBLE`` standing in for another machine) from other weights
(tiny models, 16-step cells: about a minute)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from eval_fixtures import make_tiny_run

from workbench.experiments.archive import archive_run, restore_run
from workbench.reporting.rates import replay_consistent
from workbench.runners.evaluation import EvalSpec, episode_path, evaluate_method, read_record
from workbench.system import numeric

SPEC = EvalSpec(task="nav-place", method="ours", seeds=[0], episodes=2, max_steps=16, num_layouts=1, scale="smoke")
TESTS = Path(__file__).parent
RECORD_KEYS = ("steps", "success", "targets_done", "failure_reason", "end_state")


def _records(res: dict) -> list[dict]:
    return [{k: r[k] for k in RECORD_KEYS} for r in res["episodes"]]


def _eval_elsewhere(run: Path, env: dict) -> dict:
    """Evaluate SPEC in ``run`` in a fresh process with ``env`` (another numeric path)."""
    code = (
        "import sys; sys.path.insert(0, sys.argv[2]); from pathlib import Path; from test_numeric import SPEC; "
        "from workbench.runners.evaluation import evaluate_method; evaluate_method(SPEC, Path(sys.argv[1]), progress=False)"
    )
    subprocess.run(
        [sys.executable, "-c", code, str(run), str(TESTS)], check=True, env={**os.environ, **env}, timeout=300
    )
    return json.loads((run / "eval" / SPEC.name / "results.json").read_text())


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return make_tiny_run(tmp_path_factory.mktemp("run")), make_tiny_run(tmp_path_factory.mktemp("other"), steps=8)


def test_the_same_ours_episode_gives_identical_records_at_one_and_two_workers(tiny, tmp_path):
    """The one test of ``evaluate_method``'s worker pool (a pool costs two imports of torch and
    ManiSkill): records, numeric fingerprint and wall-time accounting."""
    run, _ = tiny
    one = evaluate_method(SPEC, tmp_path / "one", policy_run_dir=run, progress=False, workers=1)
    two = evaluate_method(SPEC, tmp_path / "two", policy_run_dir=run, progress=False, workers=2)
    strip = lambda rs: [{k: v for k, v in r.items() if k != "wall_s"} for r in rs]  # noqa: E731
    assert strip(two["episodes"]) == strip(one["episodes"])
    # the workers ran the episodes: the invocation's wall time covers them (it was 0 when only the parent was timed)
    assert two["wall_s"] >= max(r["wall_s"] for r in two["episodes"]) > 0
    assert two["episodes_wall_s"] == round(sum(r["wall_s"] for r in two["episodes"]), 2)
    assert one["actor"]["numeric"]["id"] == two["actor"]["numeric"]["id"]
    assert one["actor"]["numeric"]["threads"] == numeric.EPISODE_THREADS
    assert one["actor"]["numeric"]["weights"] == two["actor"]["numeric"]["weights"]


def test_checkpoints_keep_the_fingerprint_of_the_process_that_trained_them(tiny):
    run, _ = tiny
    step = run / "policy" / (run / "policy" / "LATEST").read_text().strip()
    meta = json.loads((step / "config.json").read_text())["numeric"]
    assert meta["mode"] == "record" and meta["paths"]["MKL_CBWR"] == "AVX2" and len(meta["reference"]) == 16


def test_two_mkl_code_paths_give_other_bits_and_another_fingerprint():
    code = "from workbench.system import numeric; print(numeric.reference_digest())"
    digests = {
        subprocess.run(
            [sys.executable, "-c", code],
            check=True,
            capture_output=True,
            text=True,
            env={**os.environ, "MKL_CBWR": cbwr},
        ).stdout.strip()
        for cbwr in ("AVX2", "COMPATIBLE")
    }
    assert len(digests) == 2


def test_a_restore_across_numeric_paths_carries_a_sound_cell_and_refuses_other_weights(tiny, tmp_path):
    run, other = tiny
    elsewhere = tmp_path / "elsewhere"  # "another machine": MKL on its COMPATIBLE path
    shutil.copytree(run, elsewhere)
    made = _eval_elsewhere(elsewhere, {"MKL_CBWR": "COMPATIBLE"})
    assert made["actor"]["numeric"]["paths"]["MKL_CBWR"] == "COMPATIBLE"
    archive = tmp_path / "archive"
    archive_run(elsewhere, archive)

    here = restore_run(archive, tmp_path / "here", verify=2)
    assert [o.outcome for o in here] == ["seeded"], here
    assert "fingerprint" in here[0].detail and made["actor"]["numeric"]["id"] in here[0].detail
    rec = read_record(episode_path(tmp_path / "here" / "eval" / SPEC.name, 0, 1))
    assert rec["carried"]["across_machines"] is True
    assert rec["carried"]["fingerprint_made"] == made["actor"]["numeric"]["id"] != rec["carried"]["fingerprint_here"]

    swapped = tmp_path / "swapped"  # a run folder whose weights are not the ones that made the cell
    shutil.copytree(other, swapped)
    refused = restore_run(archive, swapped, verify=1)
    assert refused[0].outcome == "mismatch" and "made with other weights" in refused[0].detail
    assert read_record(episode_path(swapped / "eval" / SPEC.name, 0, 0)) is None


def test_the_statistical_check_accepts_a_fresh_draw_and_refuses_a_contradicting_rate():
    assert replay_consistent(0, 1, 27, 50) and replay_consistent(1, 1, 27, 50)
    assert replay_consistent(1, 1, 0, 50)  # one success against 0/50 is not yet a contradiction
    assert replay_consistent(0, 1, 47, 50) and replay_consistent(0, 1, 50, 50)  # nor one failure against 94-100 %
    assert not replay_consistent(0, 4, 50, 50) and not replay_consistent(1, 6, 47, 50)
    assert not replay_consistent(0, 10, 50, 50) and not replay_consistent(10, 10, 0, 50)
    with pytest.raises(ValueError, match="replayed successes"):
        replay_consistent(3, 2, 1, 2)


def test_a_bad_numeric_mode_is_a_one_line_error(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "workbench.cli", "eval", "--help"],
        capture_output=True,
        text=True,
        env={**os.environ, "WORKBENCH_NUMERIC": "fast"},
    )
    assert out.returncode == 0  # --help runs nothing
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "workbench.cli",
            "restore",
            "--archive",
            str(tmp_path / "a"),
            "--run-dir",
            str(tmp_path / "r"),
        ],
        capture_output=True,
        text=True,
        env={**os.environ, "WORKBENCH_NUMERIC": "fast"},
    )
    assert out.returncode == 2 and "WORKBENCH_NUMERIC" in out.stderr and len(out.stderr.strip().splitlines()) == 1
