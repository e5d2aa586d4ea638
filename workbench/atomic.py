"""Writes that a kill cannot tear: a temporary file beside the target, then ``os.replace``.

Dependency-free so the job runner (``panels/jobs.py``), the trainers and the evaluation share it
without importing one another."""
from __future__ import annotations

import json
import os
from pathlib import Path


def atomic_write_text(path: Path | str, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file and a rename: a kill mid-write leaves the
    old file (or none), never a torn one. The temp name carries the pid, so concurrent writers
    do not share one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def atomic_write_json(path: Path | str, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=1))
