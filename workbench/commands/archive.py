"""`workbench archive`: a run folder's finished work, small enough to commit (workbench.experiments.archive)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass
class ArchiveArgs:
    """Copy a run folder's newest checkpoints (no optimizer state), critic return targets, finished
    eval cells (results.json with every episode record) and tables into DEST, without demos,
    caches or logs (`workbench restore` puts them back)."""

    run_dir: Path
    """Run folder to archive."""
    dest: Path
    """Folder that receives the archive (same layout as the run folder)."""


def run(args: ArchiveArgs) -> None:
    from workbench.experiments.archive import archive_run

    if args.dest.resolve() == args.run_dir.resolve():
        raise ValueError(f"--dest {args.dest}: is the run folder itself")
    files = archive_run(args.run_dir, args.dest)
    size = sum((args.dest / f).stat().st_size for f in files)
    print(f"archive: {len(files)} files, {size / 2**20:.1f} MiB -> {args.dest}")
