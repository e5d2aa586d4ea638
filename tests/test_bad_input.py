"""Every verb turns bad files and bad flags into one line, `workbench: error: <file or flag>:
<what was expected>`, exit code 2, and leaves every input file byte-identical."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from workbench.cli import main
from workbench.data.demos import write_episodes
from workbench.data.episodes import ACTION_DIM, Episode
from workbench.obs_spec import STATE_DIMS

STATE_TRAJ = "trajectory.state_dict.pd_joint_delta_pos.physx_cpu"


def _episode(i: int, t: int = 12) -> Episode:
    rng = np.random.default_rng(i)
    obs = {k: rng.normal(size=(t + 1, d)).astype(np.float32) for k, d in STATE_DIMS.items()}
    rewards = np.zeros(t, np.float32)
    rewards[-1] = 1.0
    return Episode(
        obs=obs, actions=rng.uniform(-1, 1, (t, ACTION_DIM)).astype(np.float32), rewards=rewards, episode_id=i
    )


def _policy_checkpoint(run: Path) -> Path:
    from workbench.models.checkpoint import save_checkpoint
    from workbench.models.policy import FlowPolicyConfig
    from workbench.models.policy.model import CHECKPOINT_KIND

    cfg = FlowPolicyConfig(d_model=32, num_heads=2, denoiser_layers=1, depth_keys=())
    return save_checkpoint(
        run / "policy", kind=CHECKPOINT_KIND, step=1, config=cfg.to_dict(), tensors={"model": {"w": torch.zeros(2)}}
    )


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> Path:
    return build_world(tmp_path_factory.mktemp("bad_input"))


def build_world(root: Path) -> Path:
    """good/ (a state dataset), a file in place of a folder, corrupt datasets and checkpoints
    (also used by scripts/fault_injection.py)."""
    good = root / "good"
    write_episodes(good / "demos" / f"{STATE_TRAJ}.h5", [_episode(0), _episode(1)], ["pick", "place"])
    (root / "a_file").write_text("not a folder")
    trunc = root / "truncated_h5"
    (trunc / "demos").mkdir(parents=True)
    data = (good / "demos" / f"{STATE_TRAJ}.h5").read_bytes()
    (trunc / "demos" / f"{STATE_TRAJ}.h5").write_bytes(data[: len(data) // 3])
    (trunc / "demos" / f"{STATE_TRAJ}.json").write_text((good / "demos" / f"{STATE_TRAJ}.json").read_text())
    noeps = root / "no_episodes"
    (noeps / "demos").mkdir(parents=True)
    (noeps / "demos" / f"{STATE_TRAJ}.h5").write_bytes(data)
    (noeps / "demos" / f"{STATE_TRAJ}.json").write_text(json.dumps({"env_info": {}}))
    badjson = root / "bad_json"
    (badjson / "demos").mkdir(parents=True)
    (badjson / "demos" / f"{STATE_TRAJ}.h5").write_bytes(data)
    (badjson / "demos" / f"{STATE_TRAJ}.json").write_text("{ not json")
    for name in ("ckpt_truncated", "ckpt_no_tensors", "ckpt_not_json", "ckpt_missing_tensor"):
        run = root / name
        (run / "demos").mkdir(parents=True)
        ckpt = _policy_checkpoint(run)
        cfg = json.loads((ckpt / "config.json").read_text())
        if name == "ckpt_truncated":
            blob = (ckpt / "model.safetensors").read_bytes()
            (ckpt / "model.safetensors").write_bytes(blob[: len(blob) // 2])
        elif name == "ckpt_no_tensors":
            cfg.pop("tensors")
            (ckpt / "config.json").write_text(json.dumps(cfg))
        elif name == "ckpt_not_json":
            (ckpt / "config.json").write_text("{ truncated")
        else:
            (ckpt / "model.safetensors").unlink()
    (root / "out_dir").mkdir()
    return root


def _hashes(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


E = "{root}"
CASES = [
    # (id, argv, fragment of the message)
    ("eval-missing-run", ["eval", "--run-dir", f"{E}/nope"], "--run-dir {root}/nope: no such folder"),
    ("eval-run-is-file", ["eval", "--run-dir", f"{E}/a_file"], "is a file, expected a run folder"),
    ("eval-episodes-0", ["eval", "--run-dir", f"{E}/good", "--episodes", "0"], "--episodes must be >= 1, got 0"),
    ("eval-max-steps-0", ["eval", "--run-dir", f"{E}/good", "--max-steps", "0"], "--max-steps must be >= 1"),
    ("eval-seeds-0", ["eval", "--run-dir", f"{E}/good", "--seeds", "0"], "--seeds must be >= 1"),
    ("eval-workers-0", ["eval", "--run-dir", f"{E}/good", "--workers", "0"], "--workers must be >= 1"),
    ("eval-k-0", ["eval", "--run-dir", f"{E}/good", "--num-candidates", "0"], "--num-candidates must be >= 1"),
    ("eval-horizon-0", ["eval", "--run-dir", f"{E}/good", "--execute-horizon", "0"], "--execute-horizon must be >= 1"),
    ("eval-layouts-0", ["eval", "--run-dir", f"{E}/good", "--num-layouts", "0"], "--num-layouts must be >= 1"),
    (
        "eval-seed-start-neg",
        ["eval", "--run-dir", f"{E}/good", "--episode-seed-start", "-1"],
        "--episode-seed-start must be >= 0",
    ),
    ("eval-out-is-dir", ["eval", "--run-dir", f"{E}/good", "--out", f"{E}/out_dir"], "is a folder, expected a file"),
    (
        "eval-out-under-file",
        ["eval", "--run-dir", f"{E}/good", "--out", f"{E}/a_file/r.json"],
        "is a file, expected a folder",
    ),
    (
        "eval-ckpt-truncated",
        [
            "eval",
            "--run-dir",
            f"{E}/ckpt_truncated",
            "--task",
            "pick",
            "--method",
            "single",
            "--episodes",
            "1",
            "--seeds",
            "1",
            "--out",
            f"{E}/out_dir/r1.json",
        ],
        "unreadable safetensors file",
    ),
    (
        "eval-ckpt-no-tensors",
        [
            "eval",
            "--run-dir",
            f"{E}/ckpt_no_tensors",
            "--task",
            "pick",
            "--method",
            "single",
            "--episodes",
            "1",
            "--seeds",
            "1",
            "--out",
            f"{E}/out_dir/r2.json",
        ],
        "checkpoint config lacks 'tensors'",
    ),
    (
        "eval-ckpt-not-json",
        [
            "eval",
            "--run-dir",
            f"{E}/ckpt_not_json",
            "--task",
            "pick",
            "--method",
            "single",
            "--episodes",
            "1",
            "--seeds",
            "1",
            "--out",
            f"{E}/out_dir/r3.json",
        ],
        "not valid JSON",
    ),
    (
        "eval-ckpt-missing-tensor",
        [
            "eval",
            "--run-dir",
            f"{E}/ckpt_missing_tensor",
            "--task",
            "pick",
            "--method",
            "single",
            "--episodes",
            "1",
            "--seeds",
            "1",
            "--out",
            f"{E}/out_dir/r4.json",
        ],
        "tensor file of the checkpoint missing",
    ),
    ("collect-run-is-file", ["collect", "--run-dir", f"{E}/a_file"], "is a file, expected a run folder"),
    ("collect-per-mode-0", ["collect", "--run-dir", f"{E}/new1", "--per-mode", "0"], "--per-mode must be >= 1"),
    ("collect-layouts-0", ["collect", "--run-dir", f"{E}/new2", "--num-layouts", "0"], "--num-layouts must be >= 1"),
    ("collect-workers-0", ["collect", "--run-dir", f"{E}/new3", "--workers", "0"], "--workers must be >= 1"),
    ("collect-bad-mode", ["collect", "--run-dir", f"{E}/new4", "--modes", "fly"], "--modes: unknown mode 'fly'"),
    ("collect-perturb-2", ["collect", "--run-dir", f"{E}/new5", "--perturb", "2"], "--perturb must be in [0, 1]"),
    (
        "collect-hold-offset-wide",
        ["collect", "--run-dir", f"{E}/new6", "--hold-offset-std", "0.5"],
        "--hold-offset-std must be in [0, 0.03] m",
    ),
    ("collect-finished", ["collect", "--run-dir", f"{E}/good", "--depth", "False"], "the collection is finished"),
    ("train-missing-run", ["train-policy", "--run-dir", f"{E}/nope"], "no such folder"),
    ("train-run-is-file", ["train-policy", "--run-dir", f"{E}/a_file"], "is a file, expected a run folder"),
    ("train-no-demos", ["train-policy", "--run-dir", f"{E}/out_dir"], "run `workbench collect"),
    (
        "train-truncated-h5",
        ["train-policy", "--run-dir", f"{E}/truncated_h5", "--scale", "smoke"],
        "not a readable HDF5 trajectory file",
    ),
    (
        "train-json-no-episodes",
        ["train-policy", "--run-dir", f"{E}/no_episodes", "--scale", "smoke"],
        "with an 'episodes' list",
    ),
    ("train-json-broken", ["train-policy", "--run-dir", f"{E}/bad_json", "--scale", "smoke"], "not valid JSON"),
    ("train-threads-0", ["train-policy", "--run-dir", f"{E}/good", "--threads", "0"], "--threads must be >= 1"),
    (
        "train-max-episodes-0",
        ["train-policy", "--run-dir", f"{E}/good", "--max-episodes", "0", "--scale", "smoke", "--inputs", "state"],
        "--max-episodes must be >= 1",
    ),
    ("critic-run-is-file", ["train-critic", "--run-dir", f"{E}/a_file"], "is a file, expected a run folder"),
    ("critic-no-policy", ["train-critic", "--run-dir", f"{E}/good", "--scale", "smoke"], "policy"),
    ("stats-missing-run", ["data", "stats", "--run-dir", f"{E}/nope"], "no such folder"),
    ("stats-json-no-episodes", ["data", "stats", "--run-dir", f"{E}/no_episodes"], "with an 'episodes' list"),
    (
        "stats-json-out-dir",
        ["data", "stats", "--run-dir", f"{E}/good", "--json-out", f"{E}/out_dir"],
        "is a folder, expected a file",
    ),
    ("serve-port-0", ["serve", "--run-dir", f"{E}/good", "--port", "0"], "--port must be in 1..65535"),
    ("serve-public-host", ["serve", "--run-dir", f"{E}/good", "--host", "0.0.0.0"], "--allow-remote"),
    ("serve-k-0", ["serve", "--run-dir", f"{E}/good", "--num-candidates", "0"], "--num-candidates must be >= 1"),
    ("export-missing-run", ["export", "--run-dir", f"{E}/nope"], "no such folder"),
]


@pytest.mark.parametrize("argv,fragment", [pytest.param(a, f, id=i) for i, a, f in CASES])
def test_bad_input_is_one_line_exit_2_and_changes_nothing(world, argv, fragment, capsys):
    argv = [a.replace(E, str(world)) for a in argv]
    fragment = fragment.replace(E, str(world))
    before = _hashes(world)
    rc = main(argv)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("threads:")]
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith("workbench: error: "), err
    assert fragment in lines[0], lines[0]
    after = _hashes(world)
    assert {k: v for k, v in after.items() if k in before} == before  # every input file byte-identical
    assert not [k for k in after if k not in before and ".tmp" in k]  # and no temporary file left


def test_bad_thread_environment_is_one_line(world, monkeypatch, capsys):
    monkeypatch.setenv("WORKBENCH_TORCH_THREADS", "many")
    assert main(["data", "stats", "--run-dir", str(world / "good")]) == 2
    assert "WORKBENCH_TORCH_THREADS: expected an integer" in capsys.readouterr().err


def test_there_are_at_least_thirty_cases():
    assert len(CASES) >= 30
