"""Carry a run folder's finished work to a fresh checkout (another machine or session), through git.

A run folder resumes after a kill, but it is not small: its demos (~180 MB at ``cpu`` scale),
candidate caches and optimizer states are what let a killed stage continue. :func:`archive_run`
keeps what a later stage or table reads and what costs more than minutes to make again:

* every checkpoint root's newest step (``LATEST`` and that ``step-*`` folder, weights and config,
  no optimizer state) of the agents (the main one, task-specific ones), so ``policy_done`` /
  ``critic_done`` hold and the evals load the same weights; an older step the archive holds (a
  root archived mid-training) is removed once a newer one is in;
* the critics' ``state.json`` and return targets (``returns/``: the figure and ``critic_done`` read them);
* every finished eval cell's ``spec.json`` and ``results.json`` (its per-episode records); an
  archived cell whose records a later invocation only carried is left as it was made (that
  invocation writes its own ``wall_s``, ~0 s, and run folder);
* the experiment tables.

Left out: demos (re-collected from their seeds: collection is deterministic), candidate caches,
optimizer states, TensorBoard logs, videos, older checkpoints, and the oracle-BC skills' weights:
at ``cpu`` scale each BC skill is the main policy's size (29 MB of weights), six of them ~175 MB,
re-trained in about half an hour (docs/benchmarks.md, "Timings behind the presets and defaults").
A skill re-trained on the same machine has the same bytes, but not one re-trained in another
session, so their cells are replayed against the re-trained weights like any other, and every
oracle-BC cell of a table is made in the session that trained its skills. The Skill Transformers
are kept (2.7 MB each, and one re-trained in another session did not replay its cells). Evidence:
docs/findings.md, "Weights the archive keeps and leaves out".

:func:`restore_run` copies an archive into a run folder without replacing anything there, then
seeds each cell's per-episode records from its ``results.json``, so a resumed experiment runs
only what is missing. A cell is seeded only after its first ``verify`` episodes are replayed with the
run folder's checkpoints. Where the cell's numeric fingerprint (workbench/numeric.py) is this
process's, the replay must give the same records (steps, success, targets done, failure, end
state to 1e-5 m). Where it is another's (another CPU or numeric mode, or a cell made before
fingerprints), a learned episode's floats, and with them a chaotic episode's course, differ, so
the cell is carried when the replayed successes agree with its rate within its 95 % interval
(:func:`workbench.reporting.rates.replay_consistent`), and its records say so (``carried.across_machines``).
A cell whose weights digest differs from the run folder's is never carried. A cell whose
checkpoints are not in the run folder yet is left for a later restore (after that training).
"""

from __future__ import annotations

import filecmp
import json
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from workbench.models.checkpoint import LATEST, latest_checkpoint, step_folders
from workbench.presets import EXPERIMENT_PRESETS
from workbench.system.atomic import atomic_path, atomic_write_json

#: Files of a checkpoint folder that stay behind (resume-only state).
_OPTIMIZER_FILES = ("optimizer.safetensors", "optimizer.json")
#: Folder names never archived, wherever they are.
_SKIPPED_DIRS = {"demos", "candidates", "tb", "videos", "episodes", "exports"}
#: Checkpoint roots under these folders stay behind (size; see the module docstring).
_UNARCHIVED_WEIGHTS = {"oracle-bc"}
#: Record fields that must agree for a replayed episode to verify a cell.
_RECORD_KEYS = ("steps", "success", "targets_done", "failure_reason", "end_state")


def _checkpoint_roots(run_dir: Path) -> list[Path]:
    """Every checkpoint root but the oracle-BC skills' (see the module docstring)."""
    return sorted(
        p.parent
        for p in run_dir.rglob(LATEST)
        if not (_SKIPPED_DIRS | _UNARCHIVED_WEIGHTS) & set(p.relative_to(run_dir).parts)
    )


def _copy_file(src: Path, dst: Path) -> None:
    """Copy via a temporary name and a rename (an interrupted archive leaves no torn file); a
    destination with the same bytes is left alone."""
    if dst.is_file() and filecmp.cmp(src, dst, shallow=False):
        return
    dst.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)


def _same_records(src: Path, dst: Path) -> bool:
    """Whether two cells' ``results.json`` hold the same episode records (but each record's
    ``carried``): then ``src`` was written by an invocation that only carried them, with its own
    ``wall_s`` (~0) and run folder, and ``dst`` is the cell as it was made."""
    if not dst.is_file():
        return False

    def records(path: Path) -> list[dict]:
        episodes = json.loads(path.read_text()).get("episodes", [])
        return [{k: v for k, v in r.items() if k != "carried"} for r in episodes]

    return records(src) == records(dst)


def archive_files(run_dir: Path | str) -> list[Path]:
    """The files :func:`archive_run` keeps, relative to ``run_dir``."""
    run_dir = Path(run_dir)
    keep: list[Path] = []
    for root in _checkpoint_roots(run_dir):
        step = latest_checkpoint(root)  # a pointer to an incomplete folder is a one-line error
        keep.append(root / LATEST)
        keep += [f for f in sorted(step.iterdir()) if f.is_file() and f.name not in _OPTIMIZER_FILES]
    for critic in sorted(run_dir.rglob("critic-*")):
        if critic.is_dir() and not _SKIPPED_DIRS & set(critic.relative_to(run_dir).parts):
            keep += [
                p for p in [critic / "state.json", *sorted((critic / "returns").glob("iter_*.npz"))] if p.is_file()
            ]
    for cell in sorted((run_dir / "eval").glob("*/results.json")):
        keep += [cell, *([cell.parent / "spec.json"] if (cell.parent / "spec.json").is_file() else [])]
    keep += sorted(p for p in (run_dir / "tables").glob("*") if p.is_file())
    return [p.relative_to(run_dir) for p in keep]


def archive_run(run_dir: Path | str, dest: Path | str) -> list[Path]:
    """Copy :func:`archive_files` of ``run_dir`` into ``dest`` (same relative layout); returns them."""
    run_dir, dest = Path(run_dir), Path(dest)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: no run folder to archive")
    files = archive_files(run_dir)
    for rel in files:
        if rel.name == "results.json" and rel.parts[0] == "eval" and _same_records(run_dir / rel, dest / rel):
            continue
        _copy_file(run_dir / rel, dest / rel)
    for root in (dest / rel.parent for rel in files if rel.name == LATEST):
        newest = latest_checkpoint(root)  # a root archived mid-training keeps only its newest step
        for old in step_folders(root):
            if old != newest:
                shutil.rmtree(old)
    return files


@dataclass
class CellRestore:
    name: str
    outcome: str  # "seeded", "present", "deferred" (checkpoints missing), "mismatch"
    detail: str = ""


def _same_record(a: dict, b: dict) -> str:
    """'' when the two episode records agree on :data:`_RECORD_KEYS`, else what differs."""
    for k in _RECORD_KEYS:
        x, y = a.get(k), b.get(k)
        if k == "end_state" and isinstance(x, dict) and isinstance(y, dict):
            for name in sorted(set(x) | set(y)):
                u, v = x.get(name), y.get(name)
                if u is None or v is None or len(u) != len(v) or any(abs(p - q) > 1e-5 for p, q in zip(u, v)):
                    return f"end_state.{name}: {u} vs {v}"
        elif x != y:
            return f"{k}: {x!r} vs {y!r}"
    return ""


def _policy_source(results: dict, run_dir: Path) -> Path:
    """Where the cell's actor reads its checkpoints, inside ``run_dir`` (the cell recorded it in its
    own run folder: the run itself or a task-specific agent under it)."""
    src, own = results.get("actor", {}).get("policy_run_dir"), results.get("run_dir")
    if not src or not own or Path(src) == Path(own):
        return run_dir
    try:
        return run_dir / Path(src).relative_to(own)
    except ValueError:
        raise ValueError(f"{results.get('eval_dir')}: its actor read {src}, outside its run folder {own}") from None


def _spec_of(results: dict, episodes: int):
    from workbench.runners.evaluation import EvalSpec

    label = results.get("label")
    return EvalSpec(
        task=results["task"],
        method=results["method"],
        seeds=list(results["seeds"]),
        episodes=episodes,
        num_targets=int(results["num_targets"]),
        episode_seed_start=int(results["episode_seed_start"]),
        unseen_layouts=bool(results["unseen_layouts"]),
        num_layouts=int(results["num_layouts"]),
        max_steps=int(results["max_steps"]),
        scale=results.get("scale", "cpu"),
        label=None if label == results["method"] else label,
    )


def _eval_workers(results: dict) -> int:
    """Worker processes the experiments run a cell of this scale in (the thread count of an
    episode's matrix products must match for its floats, and so its record, to)."""

    scale = EXPERIMENT_PRESETS.get(results.get("scale", ""))
    return scale.eval_workers if scale is not None else 1


def _replay_verdict(
    results: dict, replayed: list[dict], here: dict | None, by_key: dict, seed: int
) -> tuple[str, str, dict]:
    """``(outcome, detail, carried)`` of a cell whose first episodes were replayed here.

    * Other weights (their digests differ): refused, whatever the outcomes.
    * The same fingerprint: the replay must be bitwise; a difference means stale weights or code.
    * Another fingerprint (another CPU or numeric mode), or none (a cell made before fingerprints):
      bitwise agreement is reported as such; otherwise the cell is carried when the replayed
      successes are consistent with its rate (:func:`workbench.reporting.rates.replay_consistent`)."""
    from workbench.reporting.rates import replay_consistent

    made = results.get("actor", {}).get("numeric") or {}
    here = here or {}
    if made.get("weights") and here.get("weights") and made["weights"] != here["weights"]:
        differ = [
            k
            for k in sorted(set(made["weights"]) | set(here["weights"]))
            if made["weights"].get(k) != here["weights"].get(k)
        ]
        return (
            "mismatch",
            (
                "made with other weights: "
                + ", ".join(
                    f"{k} {made['weights'].get(k)} (archive) vs {here['weights'].get(k)} (here)" for k in differ
                )
            ),
            {},
        )
    diffs = [(j, _same_record(rec, by_key[(seed, j)])) for j, rec in enumerate(replayed)]
    diffs = [(j, d) for j, d in diffs if d]
    n = len(replayed)
    if made.get("id") and made.get("id") == here.get("id"):
        if diffs:
            j, d = diffs[0]
            return "mismatch", f"same fingerprint {here.get('id')} but episode {j}: {d} (stale weights or code)", {}
        return "seeded", f"{n} replayed bitwise", {"replay": "bitwise", "fingerprint": here.get("id")}
    where = (
        f"another numeric path: fingerprint {made.get('id')} (archive) vs {here.get('id')} (here)"
        if made.get("id")
        else f"made before fingerprints, {here.get('id')} here"
    )
    carried = {"across_machines": True, "fingerprint_made": made.get("id"), "fingerprint_here": here.get("id")}
    if not diffs:
        return "seeded", f"{where}; {n} replayed alike", {**carried, "replay": "alike"}
    records = results.get("episodes") or []
    total, wins = len(records), sum(bool(r["success"]) for r in records)
    k = sum(bool(r.get("success")) for r in replayed)
    alike = sum(bool(r.get("success")) == bool(by_key[(seed, j)]["success"]) for j, r in enumerate(replayed))
    stats = f"{k}/{n} replayed successes against the cell's {wins}/{total}, {alike}/{n} ended alike"
    if not replay_consistent(k, n, wins, total):
        return "mismatch", f"{where}: {stats}: outside the cell's 95 % interval", {}
    return (
        "seeded",
        f"carried statistically ({where}; {stats})",
        {**carried, "replay": "statistical", "replayed_successes": k, "replayed_alike": alike},
    )


def restore_cell(results_json: Path, run_dir: Path, verify: int = 1, device: str = "cpu") -> CellRestore:
    """Seed one cell's records into ``run_dir`` (see the module docstring)."""
    from workbench.runners.evaluation import episode_path, evaluate_method, read_record
    from workbench.vocabulary import RunPaths

    results = json.loads(results_json.read_text())
    records = results.get("episodes") or []
    spec = _spec_of(results, int(results["episodes_per_seed"]))
    if len(records) != len(spec.seeds) * spec.episodes:
        raise ValueError(f"{results_json}: {len(records)} episode records, expected {len(spec.seeds) * spec.episodes}")
    cell = RunPaths(run_dir).eval_cell(spec.name)
    by_key = {(int(r["seed"]), int(r["episode_index"])): r for r in records}
    if all(read_record(episode_path(cell, s, j)) is not None for s, j in by_key):
        return CellRestore(spec.name, "present")
    src = _policy_source(results, run_dir)
    outcome, detail, carried = "seeded", "trusted (--verify 0)", {"replay": "none"}
    if verify > 0:
        check = _spec_of(results, min(verify, spec.episodes))
        check.seeds = check.seeds[:1]
        with tempfile.TemporaryDirectory(prefix="restore-") as scratch:
            try:  # in as many worker processes as the cell's scale runs (one torch thread each, as there)
                replay = evaluate_method(
                    check,
                    Path(scratch),
                    device=device,
                    progress=False,
                    policy_run_dir=src,
                    num_candidates=int(results.get("actor", {}).get("num_candidates", 16)),
                    workers=_eval_workers(results) if device == "cpu" else 1,
                )
            except FileNotFoundError as exc:
                return CellRestore(spec.name, "deferred", str(exc).split(":")[0])
            replayed = [
                read_record(episode_path(RunPaths(scratch).eval_cell(check.name), check.seeds[0], j)) or {}
                for j in range(check.episodes)
            ]
        outcome, detail, carried = _replay_verdict(
            results, replayed, replay.get("actor", {}).get("numeric"), by_key, check.seeds[0]
        )
        if outcome != "seeded":
            return CellRestore(spec.name, outcome, detail)
    for (s, j), rec in sorted(by_key.items()):
        path = episode_path(cell, s, j)
        if read_record(path) is None:
            atomic_write_json(
                path, {**rec, "carried": {"from": str(results_json), "verified_episodes": verify, **carried}}
            )
    return CellRestore(spec.name, "seeded", f"{len(by_key)} records, {detail}")


def restore_files(archive: Path | str, run_dir: Path | str) -> None:
    """Copy the archive's files, its cells aside, into ``run_dir``; files already there are kept."""
    archive, run_dir = Path(archive), Path(run_dir)
    if not archive.is_dir():
        raise FileNotFoundError(f"{archive}: no archive folder")
    for src in sorted(p for p in archive.rglob("*") if p.is_file()):
        rel = src.relative_to(archive)
        if rel.parts[0] == "eval" or rel.name == "README.md":
            continue  # cells go through restore_cell; the archive's README describes the archive
        if not (run_dir / rel).exists():
            _copy_file(src, run_dir / rel)


def restore_run(archive: Path | str, run_dir: Path | str, verify: int = 1, device: str = "cpu") -> list[CellRestore]:
    """Copy ``archive`` into ``run_dir`` (files already there are kept) and seed its eval cells."""
    restore_files(archive, run_dir)
    return [restore_cell(p, Path(run_dir), verify, device) for p in sorted(Path(archive).glob("eval/*/results.json"))]


__all__ = ["CellRestore", "archive_files", "archive_run", "restore_cell", "restore_files", "restore_run"]
