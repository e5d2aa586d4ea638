"""Imported by pytest before any test module: :func:`workbench.system.environment.prepare` first sets
the thread defaults and the numeric mode's code paths (workbench/system/numeric.py) in the environment,
before a test module's numpy or torch reads them, so the test process computes on the same paths as
the workbench's own processes."""

from workbench.system import environment

environment.prepare()

#: the modules that take the longest (`pytest --durations=0`; figures in docs/benchmarks.md, "The
#: test suite"), slowest first. They are marked ``slow`` (``-m "not slow"`` gives a quick loop)
#: and collected first: ``make test`` runs pytest-xdist with ``--dist loadfile
#: --no-loadscope-reorder``, which hands whole modules to its two workers in collection order, so
#: the longest two start at once and no worker is left with a long module at the end (xdist's
#: default orders them by their number of tests, which started the crash tests last).
SLOWEST_FIRST = (
    "test_ui_browser.py",
    "test_crash.py",
    "test_eval.py",
    "test_envs.py",
    "test_experts.py",
    "test_skills.py",
    "test_numeric.py",
    "test_policy.py",
    "test_collect.py",
    "test_planning.py",
)


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: one of the modules in tests/conftest.py's SLOWEST_FIRST")


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(SLOWEST_FIRST)}
    for item in items:
        if item.path.name in rank:
            item.add_marker("slow")
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: file order within a module
