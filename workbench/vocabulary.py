"""The project's names, each spelled once: tasks, behaviour modes, methods, critic aggregations,
candidate selectors, scales, the seed blocks that keep training and evaluation apart, and the
layout of a run folder (:class:`RunPaths`).

No imports beyond the standard library, so every layer (scenes, data, models, runners, the CLI's
``--help``) can read it without loading the simulator or torch. ``Literal[...]`` aliases of the
tuples serve the tyro CLIs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

#: The three rearrangement tasks of the paper, shortest first.
TASKS: tuple[str, ...] = ("nav-place", "nav-pick-nav-place", "nav-open-pick-nav-place")
#: The behaviour modes the sub-task demonstrations show (their hidden labels; baselines and
#: diagnostics only), in the order a full task runs them.
MODES: tuple[str, ...] = ("nav_to_pick", "pick", "open_drawer", "pick_from_drawer", "nav_to_place", "place")
#: Every evaluated method: the paper's agent and its ablations, then the baselines.
METHODS: tuple[str, ...] = ("ours", "single", "random", "softmax", "oracle-expert", "oracle-bc", "skill-transformer")
#: How in-sample planning aggregates the K next-context values (``critic-<aggregation>``).
AGGREGATIONS: tuple[str, ...] = ("uncertainty", "softmax", "none")
#: How the decision-time agent picks among its K candidates (``max``: highest Q, any critic).
SELECTORS: tuple[str, ...] = ("uncertainty", "softmax", "random", "single", "max")
#: The selectors the page offers (``max`` is the library's, for scripts).
PAGE_SELECTORS: tuple[str, ...] = tuple(s for s in SELECTORS if s != "max")
#: Experiment scales: minutes (tests, CI), a few hours on 2 CPU cores, a GPU.
SCALES: tuple[str, ...] = ("smoke", "cpu", "paper")

#: Training episode seeds come in blocks of this size, one block per kind (mode or task).
SEED_BLOCK = 1_000_000
#: First episode seed of every evaluation (above all training blocks).
EVAL_EPISODE_SEED_START = 100_000_000
#: First episode seed of the development block: episodes to diagnose on (held-out demos, probes),
#: disjoint from the tables' evaluation episodes, which nobody diagnoses on.
DEV_EPISODE_SEED_START = 200_000_000

Task = Literal[TASKS]
Mode = Literal[MODES]
TaskOrMode = Literal[TASKS + MODES]
Method = Literal[METHODS]
Aggregation = Literal[AGGREGATIONS]
PageSelector = Literal[PAGE_SELECTORS]
Scale = Literal[SCALES]

#: The one default run folder: where ``make run`` puts the smoke pipeline, and what ``serve`` and
#: ``export`` open when no ``--run-dir`` is given (``experiment`` always asks for one: its scale's
#: training would otherwise share a folder with the smoke run's).
DEFAULT_RUN_DIR = "runs/demo"


class RunPaths:
    """Where a run folder keeps each thing (paths only: nothing is created or read)::

    <run>/demos/                      collected demonstrations (full_task/ for the baselines' set)
    <run>/policy/                     flow-matching policy checkpoints (step-*/, LATEST, tb/)
    <run>/critic-<aggregation>/       critic checkpoints, return targets per planning iteration
    <run>/baselines/oracle-bc/<mode>/ one BC skill per behaviour mode
    <run>/baselines/skill-transformer/<task>/
    <run>/eval/<cell>/                per-episode records and results.json of one eval cell
    <run>/tables/                     experiment tables
    <run>/exports/                    figures and pages for papers
    """

    def __init__(self, run_dir):
        self.root = Path(run_dir)

    def __repr__(self) -> str:
        return f"RunPaths({str(self.root)!r})"

    @property
    def demos(self):
        return self.root / "demos"

    @property
    def policy(self):
        return self.root / "policy"

    def critic(self, aggregation: str):
        if aggregation not in AGGREGATIONS:
            raise ValueError(f"aggregation must be one of {AGGREGATIONS}, got {aggregation!r}")
        return self.root / f"critic-{aggregation}"

    @property
    def baselines(self):
        return self.root / "baselines"

    def oracle_bc(self, mode: str | None = None):
        d = self.baselines / "oracle-bc"
        return d if mode is None else d / mode

    def skill_transformer(self, task: str | None = None):
        d = self.baselines / "skill-transformer"
        return d if task is None else d / task

    def eval_cell(self, name: str):
        return self.root / "eval" / name

    @property
    def tables(self):
        return self.root / "tables"

    @property
    def exports(self):
        return self.root / "exports"


__all__ = [
    "AGGREGATIONS",
    "DEFAULT_RUN_DIR",
    "DEV_EPISODE_SEED_START",
    "EVAL_EPISODE_SEED_START",
    "METHODS",
    "MODES",
    "PAGE_SELECTORS",
    "SCALES",
    "SEED_BLOCK",
    "SELECTORS",
    "TASKS",
    "Aggregation",
    "Method",
    "Mode",
    "PageSelector",
    "RunPaths",
    "Scale",
    "Task",
    "TaskOrMode",
]
