"""Imported by pytest before any test module: ``import workbench`` first sets the numeric mode's
code paths (workbench/numeric.py) in the environment, before a test module's numpy or torch
reads them, so the test process computes on the same paths as the workbench's own processes."""
import workbench  # noqa: F401
