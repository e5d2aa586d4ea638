"""The `workbench` console script: one subcommand per verb (tyro dataclass CLIs).

Each verb lives in ``workbench/commands/<verb>.py`` as a dataclass of its flags plus a
``run(args)`` function; heavy imports happen inside ``run`` so ``--help`` stays fast.
"""

from __future__ import annotations

import dataclasses
import importlib
import sys

import tyro

from workbench.system import environment

#: verb -> (module under workbench.commands, dataclass name)
VERBS = {
    "scene": ("scene", "SceneArgs"),
    "collect": ("collect", "CollectArgs"),
    "replay": ("replay", "ReplayArgs"),
    "data": ("data", "DataArgs"),
    "train-policy": ("train_policy", "TrainPolicyArgs"),
    "train-critic": ("train_critic", "TrainCriticArgs"),
    "eval": ("eval", "EvalArgs"),
    "experiment": ("experiment", "ExperimentArgs"),
    "serve": ("serve", "ServeArgs"),
    "export": ("export", "ExportArgs"),
    "pipeline": ("pipeline", "PipelineArgs"),
    "archive": ("archive", "ArchiveArgs"),
    "restore": ("restore", "RestoreArgs"),
    "critic-report": ("critic_report", "CriticReportArgs"),
    "rollouts": ("rollouts", "RolloutsArgs"),
}


def _available() -> dict[str, tuple[object, type]]:
    out = {}
    for verb, (mod_name, cls_name) in VERBS.items():
        try:
            mod = importlib.import_module(f"workbench.commands.{mod_name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"workbench.commands.{mod_name}":
                continue  # verb not built yet
            raise
        out[verb] = (mod, getattr(mod, cls_name))
    return out


def verb_fields(verb: str) -> set[str] | None:
    """The dataclass field names of a verb's CLI (its flags), or None when the verb is not built yet."""

    mod_name, cls_name = VERBS[verb]
    try:
        mod = importlib.import_module(f"workbench.commands.{mod_name}")
    except ModuleNotFoundError:
        return None
    return {f.name for f in dataclasses.fields(getattr(mod, cls_name))}


def _one_line(exc: BaseException) -> str:
    text = str(exc) or exc.__class__.__name__
    return " ".join(text.split())


def main(argv: list[str] | None = None) -> int:
    environment.prepare()  # before any verb imports torch, OpenMP or SAPIEN
    verbs = _available()
    args = tyro.extras.subcommand_cli_from_dict({v: cls for v, (_, cls) in verbs.items()}, args=argv, prog="workbench")
    for verb, (mod, cls) in verbs.items():
        if isinstance(args, cls):
            try:
                from workbench.system import threads

                threads.apply(verb)  # before torch, OpenMP or lavapipe start (see workbench/system/threads.py)
                mod.run(args)
            except (ValueError, OSError) as exc:
                # every bad file or flag is raised as one of these with the file or flag named
                # (OSError: FileNotFoundError, FileExistsError, IsADirectoryError, PermissionError, ...)
                print(f"workbench: error: {_one_line(exc)}", file=sys.stderr)
                return 2
            return 0
    raise AssertionError("unreachable: tyro returned an unknown dataclass")


if __name__ == "__main__":
    sys.exit(main())
