"""Input checks every verb shares: one-line errors that name the flag and what was expected,
raised before any work starts."""

from __future__ import annotations

import os
from pathlib import Path


def check_output_file(path: Path | str, flag: str) -> Path:
    """Validate an output file path before any work starts: one-line errors for a folder, a
    parent that is a file, or a parent that cannot be written."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{flag} {path}: is a folder, expected a file path")
    probe = path.parent  # the nearest existing folder above the file decides
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise ValueError(f"{flag} {path}: {probe} is a file, expected a folder")
    if probe.exists() and not os.access(probe, os.W_OK):
        raise ValueError(f"{flag} {path}: {probe} is not writable")
    return path


def check_run_dir(path: Path | str, flag: str = "--run-dir", must_exist: bool = True) -> Path:
    """A run folder flag: one-line errors for a file in its place, or a missing folder."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{flag} {path}: is a file, expected a run folder")
    if must_exist and not path.exists():
        raise FileNotFoundError(f"{flag} {path}: no such folder")
    return path


def check_positive(flag: str, value, minimum: int = 1, allow_none: bool = True):
    """A count flag where 0 (or less) is meaningless: a one-line error instead of a default. None
    (a flag not given) passes unless ``allow_none`` is False (a value that must be there)."""
    if (value is None and not allow_none) or (value is not None and value < minimum):
        raise ValueError(f"{flag} must be >= {minimum}, got {value}")
    return value


__all__ = ["check_output_file", "check_positive", "check_run_dir"]
