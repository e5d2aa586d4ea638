"""`workbench restore`: put an archive (`workbench archive`) back into a run folder (workbench.experiments.archive)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal


@dataclass
class RestoreArgs:
    """Copy an archive into a run folder (nothing there is replaced) and seed its eval cells'
    episode records, each cell after replaying its first VERIFY episodes with the run folder's
    checkpoints and finding the same records; a resumed experiment then runs only what is missing."""

    archive: Path
    """Archive folder (written by `workbench archive`)."""
    run_dir: Path
    """Run folder to restore into (created if missing)."""
    verify: int = 1
    """Episodes of each cell replayed before its records are seeded (0: trust the archive)."""
    device: Literal["cpu", "cuda"] = "cpu"


def run(args: RestoreArgs) -> None:
    from workbench.experiments.archive import restore_run

    if args.verify < 0:
        raise ValueError(f"--verify {args.verify}: expected >= 0 episodes")
    results = restore_run(args.archive, args.run_dir, args.verify, args.device)
    for r in results:
        print(f"restore: {r.name}: {r.outcome}{' (' + r.detail + ')' if r.detail else ''}")
    bad = [r.name for r in results if r.outcome == "mismatch"]
    if bad:
        raise ValueError(
            f"{args.archive}: {len(bad)} cell(s) did not replay the same episodes with the checkpoints "
            f"of {args.run_dir} ({', '.join(bad)}); their records were not seeded"
        )
