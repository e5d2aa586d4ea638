"""Writes that a kill cannot tear: a temporary file beside the target, then ``os.replace``.

Every file the workbench writes goes through here: :func:`atomic_write_text` /
:func:`atomic_write_json` for text, :func:`atomic_path` for writers that want a path of their own
(h5py, safetensors, numpy, matplotlib, ffmpeg). Dependency-free, so the job runner, the trainers
and the evaluation share it without importing one another."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def atomic_write_text(path: Path | str, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file and a rename: a kill mid-write leaves the
    old file (or none), never a torn one. The temp name carries the pid, so concurrent writers
    do not share one."""
    with atomic_path(path) as tmp:  # a failed write or rename leaves nothing behind
        tmp.write_text(text)


def atomic_write_json(path: Path | str, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=1))


def temp_path(path: Path | str, suffix: str = "") -> Path:
    """The temporary name a write to ``path`` goes through (beside it, carrying the pid, so
    concurrent writers do not share one; ``suffix`` keeps an extension a writer insists on)."""
    path = Path(path)
    return path.with_name(f"{path.name}.tmp{os.getpid()}{suffix}")


@contextmanager
def atomic_path(path: Path | str, suffix: str = "") -> Iterator[Path]:
    """``with atomic_path(out) as tmp: writer(tmp)``: ``tmp`` replaces ``out`` when the block ends
    cleanly and is removed when it raises (or a kill ends it first, then it is a stray temp file
    that no reader opens). Nest two to land a pair in order: the inner one lands first."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(path, suffix)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextmanager
def atomic_trajectory(path: Path | str) -> Iterator[Path]:
    """A ManiSkill trajectory pair (``x.h5`` and ``x.json``): the block writes ``tmp`` and
    ``tmp.with_suffix(".json")`` (as ``merge_trajectories`` does); the json lands first, then the
    h5, so an h5 in place means the pair is complete. A failed block leaves neither."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # "<stem>.tmp<pid>.h5": no ".h5" inside the name, since merge_trajectories derives the json
    # name by replacing ".h5" in it
    tmp = path.with_name(f"{path.stem}.tmp{os.getpid()}.h5")
    try:
        yield tmp
        os.replace(tmp.with_suffix(".json"), path.with_suffix(".json"))
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        tmp.with_suffix(".json").unlink(missing_ok=True)
        raise


__all__ = ["atomic_path", "atomic_trajectory", "atomic_write_json", "atomic_write_text", "temp_path"]
