"""`workbench data stats`: counts, lengths, expert success and the stitching diagnostic."""

from __future__ import annotations

import json

import numpy as np
import pytest
from eval_fixtures import synthetic_episodes

from workbench.cli import main
from workbench.data.demos import write_episodes
from workbench.data.stats import dataset_stats, mode_pairs
from workbench.obs_spec import PAPER_STATE_KEYS

TRAJ = "trajectory.depth.pd_joint_delta_pos.physx_cpu.h5"


def _dataset(run, stitched: bool):
    """nav_to_place demos end where place demos start (stitched) or far from them."""
    eps = synthetic_episodes(8, length=6, seed=3)
    labels = ["nav_to_place"] * 4 + ["place"] * 4
    rng = np.random.default_rng(0)
    for i in range(4):
        # the keys the synthetic data fills (the others are constant zeros: no spread to compare by)
        start_of_place = {k: v[0] for k, v in eps[4 + i].obs.items() if k in PAPER_STATE_KEYS}
        for k, v in start_of_place.items():
            eps[i].obs[k][-1] = v + (0.01 * rng.normal(size=v.shape) if stitched else 25.0)
    path = write_episodes(run / "demos" / TRAJ, eps, labels)
    (run / "demos" / "episode_seeds.json").write_text(json.dumps({"expert_stats": {"place": [4, 5]}}))
    return path


def test_overlap_ratio_separates_stitched_from_disjoint(tmp_path):
    good = dataset_stats(_dataset(tmp_path / "a", stitched=True))[1]
    bad = dataset_stats(_dataset(tmp_path / "b", stitched=False))[1]
    pick = lambda ov: next(o for o in ov if (o.before, o.after) == ("nav_to_place", "place"))  # noqa: E731
    assert pick(good).pairs == 4
    assert pick(good).ratio < 0.1 < 10 < pick(bad).ratio


def test_key_separation_names_a_key_that_tells_the_modes_apart(tmp_path):
    """A key that differs between A's ends and B's starts while the state matches (a stale path
    reading, say) tops the per-key separation; the stitched keys stay near 0."""
    path = _dataset(tmp_path, stitched=True)
    import h5py

    with h5py.File(path, "r+") as f:  # a cue: 5 at every place start, 0 at every nav_to_place end
        for i in range(4, 8):
            f[f"traj_{i}"]["obs"]["pick_waypoint"][0] = 5.0
    sep = next(o for o in dataset_stats(path)[1] if (o.before, o.after) == ("nav_to_place", "place")).key_separation
    assert next(iter(sep)) == "pick_waypoint" and sep["pick_waypoint"] > 1.0
    assert all(sep[k] < 0.5 for k in PAPER_STATE_KEYS)


def test_modes_and_pairs(tmp_path):
    modes, _ = dataset_stats(_dataset(tmp_path, stitched=True), {"place": [4, 5]})
    by = {m.mode: m for m in modes}
    assert by["place"].demos == 4 and by["place"].mean_length == 6 and by["place"].expert_success_rate == 80.0
    assert by["nav_to_place"].expert_success_rate is None
    pairs = mode_pairs()
    assert len(pairs) == len(set(pairs))
    assert ("open_drawer", "pick_from_drawer") in pairs and ("pick", "nav_to_place") in pairs


def test_cli_prints_table_and_refuses_bad_input(tmp_path, capsys):
    _dataset(tmp_path, stitched=True)
    assert main(["data", "stats", "--run-dir", str(tmp_path), "--json-out", str(tmp_path / "s.json")]) == 0
    out = capsys.readouterr().out
    assert "nav_to_place -> place" in out and "4/5 (80%)" in out
    assert json.loads((tmp_path / "s.json").read_text())["modes"][0]["mode"] == "nav_to_place"
    assert main(["data", "stats", "--run-dir", str(tmp_path), "--json-out", str(tmp_path / "s.json")]) == 2
    assert main(["data", "stats", "--run-dir", str(tmp_path / "missing")]) == 2
    err = "\n".join(ln for ln in capsys.readouterr().err.splitlines() if not ln.startswith("threads:"))
    assert err.count("\n") == 1 and "s.json" in err and "missing" in err  # one line each
    with pytest.raises(SystemExit):
        main(["data", "nonsense", "--run-dir", str(tmp_path)])


def test_full_task_flag_reads_the_full_task_file_only_once_complete(tmp_path, capsys):
    full = tmp_path / "demos" / "full_task"
    write_episodes(full / TRAJ, synthetic_episodes(3, length=6, seed=4), ["nav_to_place"] * 3)
    assert main(["data", "stats", "--run-dir", str(tmp_path), "--full-task"]) == 0
    assert str(full / TRAJ) in capsys.readouterr().out
    (full / TRAJ).with_suffix(".json").unlink()  # an h5 without its json is an unfinished collection
    assert main(["data", "stats", "--run-dir", str(tmp_path), "--full-task"]) == 2
    assert "full_task" in capsys.readouterr().err
