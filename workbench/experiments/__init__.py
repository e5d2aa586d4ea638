"""The paper's tables, end to end: what each table needs (:mod:`.work`), running and writing them
(:mod:`.run`), their markdown/csv layout (:mod:`.tables`), the skills table (:mod:`.skills`), and
carrying finished work between sessions and machines (:mod:`.archive`)."""

from workbench.experiments.run import TABLES, returns_figure, run_experiment, run_table

__all__ = ["TABLES", "returns_figure", "run_experiment", "run_table"]
