"""Every probe script under scripts/probes/ imports without running (a ``main`` to call, nothing done
at import) and answers ``--help`` without a run folder. The probes themselves need run folders or
minutes of the two cores; each says in its docstring what it needs."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROBES = sorted((ROOT / "scripts" / "probes").rglob("*.py"))
IDS = [str(p.relative_to(ROOT / "scripts" / "probes")) for p in PROBES]


def test_there_are_probes():
    assert PROBES, "no scripts under scripts/probes/"


@pytest.mark.parametrize("path", PROBES, ids=IDS)
def test_a_probe_imports_without_running_and_has_a_main(path: Path, monkeypatch):
    monkeypatch.setattr(sys, "path", list(sys.path))  # a probe may put its own folder first (its siblings)
    monkeypatch.setattr(sys, "argv", [str(path)])
    name = "probe_" + "_".join(path.relative_to(ROOT / "scripts" / "probes").with_suffix("").parts)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, name, module)  # as an import does (a dataclass looks its module up)
    spec.loader.exec_module(module)
    assert callable(getattr(module, "main", None)), f"{path}: no callable main()"
    assert (module.__doc__ or "").strip(), f"{path}: no module docstring saying what it measures and needs"


@pytest.mark.parametrize("path", PROBES, ids=IDS)
def test_a_probe_answers_help_without_a_run_folder(path: Path, tmp_path: Path):
    # from an empty folder: --help must not read runs/ or results/
    proc = subprocess.run(
        [sys.executable, str(path), "--help"], cwd=tmp_path, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, f"{path} --help: exit {proc.returncode}\n{proc.stderr[-2000:]}"
    assert "usage" in proc.stdout.lower(), f"{path} --help printed no usage:\n{proc.stdout[-2000:]}"
