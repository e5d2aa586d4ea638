"""The house's rules that a grep can check: no import circle among the package's modules, and
``import workbench`` (or any of its modules) leaves the process environment as it found it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import import_cycles  # noqa: E402


def test_no_import_circle():
    graph = import_cycles.import_graph()
    assert len(graph) > 50 and sum(map(len, graph.values())) > 200  # the graph is really read
    assert import_cycles.cycles(graph) == []


def test_a_circle_would_be_found():
    graph = import_cycles.import_graph()
    graph["workbench.vocabulary"].add("workbench.experiments.run")  # experiments.run imports vocabulary
    assert any("workbench.vocabulary" in c for c in import_cycles.cycles(graph))


def test_importing_the_package_changes_no_environment_variable():
    code = (
        "import json, os; before = dict(os.environ); "
        "import workbench, workbench.cli, workbench.experiments, workbench.runners.evaluation, workbench.panels.server; "
        "print(json.dumps({k: v for k, v in os.environ.items() if before.get(k) != v}))"
    )
    env = {k: v for k, v in __import__("os").environ.items() if k not in ("LP_NUM_THREADS", "OMP_WAIT_POLICY")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env, timeout=120)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {}


def test_every_preset_has_exactly_the_three_scales():
    from workbench import presets
    from workbench.vocabulary import SCALES

    tables = {name: getattr(presets, name) for name in presets.__all__ if name.endswith("_PRESETS")}
    assert len(tables) >= 6
    for name, table in tables.items():
        assert tuple(table) == SCALES, name
    # a cpu eval cell is a cpu table cell: one meaning of "cpu" (1 seed x 50 episodes, the task limits)
    cpu = presets.EXPERIMENT_PRESETS["cpu"]
    assert (cpu.seeds, cpu.episodes) == (1, 50) and cpu.step_limit("nav-place") == presets.STEP_LIMITS["nav-place"]
    assert cpu.step_limit("pick") == presets.MODE_MAX_STEPS and cpu.step_limit("nav-pick-nav-place", 5) == 5000
