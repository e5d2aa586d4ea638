"""Every probe script under scripts/probes/ imports without running (a ``main`` to call, nothing done
at import) and answers ``--help`` without a run folder. The probes themselves need run folders or
minutes of the two cores; each says in its docstring what it needs."""

from __future__ import annotations

import importlib.util
import json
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


#: Runs every probe's ``--help`` in one fresh interpreter (each as ``__main__``, from an empty folder),
#: so torch and the simulator are imported once for all of them, not once a probe; prints one json
#: line per probe: its exit code and what it printed.
HELP_ALL = """
import contextlib, io, json, runpy, sys
for path in sys.argv[1:]:
    out, code = io.StringIO(), None
    saved_path = list(sys.path)
    sys.argv = [path, "--help"]
    sys.path.insert(0, path.rsplit("/", 1)[0])
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            runpy.run_path(path, run_name="__main__")
    except SystemExit as exc:
        code = exc.code
    except BaseException as exc:
        code = repr(exc)
    sys.path[:] = saved_path
    print(json.dumps({"path": path, "code": code, "out": out.getvalue()[:2000]}), flush=True)
"""


@pytest.fixture(scope="module")
def help_outputs(tmp_path_factory) -> dict[str, dict]:
    proc = subprocess.run(
        [sys.executable, "-c", HELP_ALL, *map(str, PROBES)],
        cwd=tmp_path_factory.mktemp("empty"),  # --help must not read runs/ or results/
        capture_output=True,
        text=True,
        timeout=300,
    )
    lines = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    return {d["path"]: d for d in lines}


@pytest.mark.parametrize("path", PROBES, ids=IDS)
def test_a_probe_answers_help_without_a_run_folder(path: Path, help_outputs):
    got = help_outputs.get(str(path))
    assert got is not None, f"{path} --help: no answer (the interpreter stopped before it)"
    assert got["code"] in (0, None), f"{path} --help: exit {got['code']}\n{got['out']}"
    assert "usage" in got["out"].lower(), f"{path} --help printed no usage:\n{got['out']}"
