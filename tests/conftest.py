"""Imported by pytest before any test module: :func:`workbench.system.environment.prepare` first sets
the thread defaults and the numeric mode's code paths (workbench/system/numeric.py) in the environment,
before a test module's numpy or torch reads them, so the test process computes on the same paths as
the workbench's own processes."""

from workbench.system import environment

environment.prepare()
