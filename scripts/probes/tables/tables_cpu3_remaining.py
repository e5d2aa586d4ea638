"""The cells `results/cpu/tables-cpu3-so-far/` lacks, made in a fresh checkout from the archive (it
holds every cell of the four tables now: a run replays and carries each).

    make setup
    .venv/bin/python scripts/probes/tables/tables_cpu3_remaining.py [--run-dir runs/tables-cpu3]

Why not `workbench experiment all --archive ...`: table 1 and table 4 would train the oracle-BC
skills again (their 175 MB of weights are not archived) and replay each archived oracle-BC cell
with them; re-trained in another session they give other episodes (docs/findings.md "Across sessions"), so
the replay refuses sound cells. This script makes only what is missing, each Skill Transformer's
cells right after it trains (a cut-off session keeps whole rows), then table 3's task-specific
agents; every finished cell and model is archived at once (commit the archive before a session
ends). The archived main agent is restored into --run-dir (created if absent), not trained; the
demos are collected again from their seeds. Then write the four tables from the archived cells:

    .venv/bin/workbench experiment all --scale cpu --run-dir runs/tables-cpu3 \\
        --archive results/cpu/tables-cpu3-so-far --from-archive

Needs only the committed archive (--archive). Hours of the two cores when cells are missing.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from workbench.experiments.archive import archive_run
from workbench.experiments.work import TableWork
from workbench.vocabulary import TASKS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, default=Path("runs/tables-cpu3"), help="run folder (restored into)")
    ap.add_argument("--archive", type=Path, default=Path("results/cpu/tables-cpu3-so-far"))
    a = ap.parse_args()
    run, archive = a.run_dir, a.archive
    if not (archive / "policy").is_dir():
        sys.exit(f"{archive}: no archived agent (run from the repository root, or give --archive)")
    work = TableWork(run, "cpu", archive=archive)
    t0 = time.time()

    def say(what: str) -> None:
        print(f"tables-cpu3-remaining [{(time.time() - t0) / 60:.1f} min]: {what}", file=sys.stderr, flush=True)

    work.main_agent()
    say("main agent ready")
    for task in TASKS:  # an archived cell is replayed (its first episode) and carried, not run again
        work.skill_transformer(task)
        archive_run(run, archive)
        say(f"skill transformer {task} archived")
        for unseen in (False, True):
            work.evaluate(task, "skill-transformer", unseen=unseen)
            say(f"skill-transformer {task} {'unseen' if unseen else 'seen'} done")
        if task == "nav-pick-nav-place":
            work.evaluate(task, "skill-transformer", num_targets=5)
            say("skill-transformer chained done")
    for task in TASKS:  # table 3 ("ours" of each task is table 1's cell, archived)
        sub = work.task_specific_agent(task)
        archive_run(run, archive)
        say(f"task-specific agent {task} trained")
        work.evaluate(task, "ours", label="task-specific", policy_run_dir=sub)
        say(f"task-specific {task} done")
    say("done")


if __name__ == "__main__":  # the eval workers import this module again: nothing runs at import
    main()
