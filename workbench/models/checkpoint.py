"""Generic atomic checkpoints: named tensor sets (safetensors) + JSON config + optimizer + step.

Layout of a checkpoint root (the policy uses ``<run>/policy``, the critic its own)::

    <root>/LATEST                      name of the newest complete checkpoint folder
    <root>/step-00001000/config.json   {"format", "kind", "step", "config", "extra", "tensors": [...], "numeric"}
    <root>/step-00001000/<name>.safetensors        one per tensor set, e.g. model, ema
    <root>/step-00001000/optimizer.safetensors     optimizer tensors (when saved)
    <root>/step-00001000/optimizer.json            optimizer param groups and scalars

Atomicity: a checkpoint is written into ``<root>/.tmp-...``, flushed to disk and renamed to
its final name; ``LATEST`` is then replaced with ``os.replace``. An existing checkpoint is
never written in place, so a kill at any moment leaves the previous one readable. Only
after ``LATEST`` points at the new folder are the oldest beyond ``keep_last`` deleted.

Normalisation statistics travel as buffers inside a module's ``state_dict`` (see
:class:`workbench.models.normalization.Normalizer`), i.e. inside ``model.safetensors``.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from workbench.system import numeric

FORMAT_VERSION = 1
LATEST = "LATEST"
CONFIG_FILE = "config.json"
_PREFIX = "step-"


@dataclass
class Checkpoint:
    """What :func:`load_checkpoint` returns."""

    path: Path
    kind: str
    step: int
    config: dict
    tensors: dict[str, dict[str, torch.Tensor]]
    optimizer_state: dict | None = None
    extra: dict = field(default_factory=dict)
    numeric: dict | None = None  # the fingerprint of the process that saved it (None before fingerprints)


def _fsync_file(path: Path) -> None:
    with open(path, "rb") as f:
        os.fsync(f.fileno())


def _write_json(path: Path, obj: dict) -> None:
    path.write_text(json.dumps(obj, indent=1, sort_keys=True))


def optimizer_state_to_files(state_dict: dict) -> tuple[dict[str, torch.Tensor], dict]:
    """Split ``optimizer.state_dict()`` into flat tensors (``state.<param id>.<name>``) and a
    JSON-able rest (param groups, non-tensor per-param values)."""
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict] = {}
    for pid, pstate in state_dict["state"].items():
        for name, value in pstate.items():
            if isinstance(value, torch.Tensor):
                tensors[f"state.{pid}.{name}"] = value.detach().contiguous().cpu()
            else:
                scalars.setdefault(str(pid), {})[name] = value
    return tensors, {"param_groups": state_dict["param_groups"], "scalars": scalars}


def optimizer_state_from_files(tensors: dict[str, torch.Tensor], meta: dict) -> dict:
    state: dict[int, dict] = {}
    for key, value in tensors.items():
        _, pid, name = key.split(".", 2)
        state.setdefault(int(pid), {})[name] = value
    for pid, values in meta.get("scalars", {}).items():
        state.setdefault(int(pid), {}).update(values)
    return {"state": state, "param_groups": meta["param_groups"]}


def save_checkpoint(
    root: Path | str,
    *,
    kind: str,
    step: int,
    config: dict,
    tensors: dict[str, dict[str, torch.Tensor]],
    optimizer: torch.optim.Optimizer | None = None,
    extra: dict | None = None,
    keep_last: int = 2,
) -> Path:
    """Write ``<root>/step-<step>`` atomically and point ``LATEST`` at it; returns its path.

    ``tensors`` maps a set name (``model``, ``ema``, ...) to a flat ``state_dict``. ``config``
    and ``extra`` must be JSON-serialisable. Saving twice at the same step replaces the
    older folder only after the new one is complete.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    for stale in root.glob(".tmp-*"):  # left by a kill mid-write
        shutil.rmtree(stale, ignore_errors=True)
    name = f"{_PREFIX}{step:08d}"
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{name}-", dir=root))
    try:
        for set_name, sd in tensors.items():
            if "/" in set_name or set_name in ("optimizer", "config"):
                raise ValueError(f"tensor set name '{set_name}' is reserved or not a plain name")
            save_file({k: v.detach().contiguous().cpu() for k, v in sd.items()}, str(tmp / f"{set_name}.safetensors"))
        if optimizer is not None:
            opt_tensors, opt_meta = optimizer_state_to_files(optimizer.state_dict())
            save_file(opt_tensors, str(tmp / "optimizer.safetensors"))
            _write_json(tmp / "optimizer.json", opt_meta)
        # "numeric": the mode and reference digest of the process that trained these weights
        # (workbench/numeric.py): a checkpoint re-trained elsewhere with other bits says where
        _write_json(
            tmp / CONFIG_FILE,
            {
                "format": FORMAT_VERSION,
                "kind": kind,
                "step": int(step),
                "config": config,
                "extra": extra or {},
                "tensors": sorted(tensors),
                "numeric": numeric.fingerprint(),
            },
        )
        for f in tmp.iterdir():
            _fsync_file(f)
        final = root / name
        if final.exists():  # same step saved again: move the old one aside first, then drop it
            old = Path(tempfile.mkdtemp(prefix=f".tmp-old-{name}-", dir=root))
            final.rename(old / name)
            tmp.rename(final)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    latest_tmp = root / f".tmp-{LATEST}-{os.getpid()}"
    latest_tmp.write_text(name + "\n")
    _fsync_file(latest_tmp)
    os.replace(latest_tmp, root / LATEST)
    if keep_last > 0:
        for old in step_folders(root)[:-keep_last]:
            if old != final:
                shutil.rmtree(old, ignore_errors=True)
    return final


def step_folders(root: Path | str) -> list[Path]:
    """The ``step-*`` folders of a checkpoint root, oldest first."""
    return sorted(p for p in Path(root).glob(f"{_PREFIX}*") if p.is_dir())


def latest_checkpoint(root: Path | str) -> Path | None:
    """The folder ``<root>/LATEST`` names, or None when there is no complete checkpoint."""
    pointer = Path(root) / LATEST
    if not pointer.is_file():
        return None
    path = Path(root) / pointer.read_text().strip()
    if not (path / CONFIG_FILE).is_file():
        raise ValueError(f"{pointer}: names '{path.name}', which is not a complete checkpoint")
    return path


def resolve_checkpoint(path: Path | str, subdir: str | None = None) -> Path:
    """Accepts a checkpoint folder, a checkpoint root (with ``LATEST``), or (with ``subdir``)
    a run folder whose ``<subdir>`` is a root; returns the checkpoint folder."""
    path = Path(path)
    if (path / CONFIG_FILE).is_file():
        return path
    for root in [path] + ([path / subdir] if subdir else []):
        found = latest_checkpoint(root)
        if found is not None:
            return found
    raise FileNotFoundError(
        f"{path}: no checkpoint (no {CONFIG_FILE}, no {LATEST}" + (f", no {subdir}/{LATEST}" if subdir else "") + ")"
    )


def load_checkpoint(
    path: Path | str, device: torch.device | str = "cpu", kind: str | None = None, subdir: str | None = None
) -> Checkpoint:
    """Read a checkpoint (see :func:`resolve_checkpoint` for what ``path`` may be): tensor sets
    on ``device``, optimizer state on the CPU. ``kind`` set: a checkpoint of another kind is a
    one-line error."""
    folder = resolve_checkpoint(path, subdir)
    try:
        meta = json.loads((folder / CONFIG_FILE).read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{folder / CONFIG_FILE}: not valid JSON ({exc})") from None
    if meta.get("format") != FORMAT_VERSION:
        raise ValueError(f"{folder / CONFIG_FILE}: checkpoint format {meta.get('format')}, expected {FORMAT_VERSION}")
    if kind is not None and meta.get("kind") != kind:
        raise ValueError(f"{folder}: checkpoint of kind '{meta.get('kind')}', expected '{kind}'")
    missing = [k for k in ("kind", "step", "config", "tensors") if k not in meta]
    if missing:
        raise ValueError(f"{folder / CONFIG_FILE}: checkpoint config lacks {', '.join(repr(k) for k in missing)}")
    dev = str(device)
    tensors = {name: _load_tensors(folder / f"{name}.safetensors", dev) for name in meta["tensors"]}
    opt = None
    if (folder / "optimizer.json").is_file():
        # on the CPU: ``optimizer.load_state_dict`` moves each tensor where its parameter lives
        # (and keeps Adam's step counters on the CPU where the non-fused kernels want them)
        try:
            opt_meta = json.loads((folder / "optimizer.json").read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{folder / 'optimizer.json'}: not valid JSON ({exc})") from None
        opt = optimizer_state_from_files(_load_tensors(folder / "optimizer.safetensors", "cpu"), opt_meta)
    return Checkpoint(
        folder,
        meta["kind"],
        int(meta["step"]),
        meta["config"],
        tensors,
        opt,
        meta.get("extra", {}),
        meta.get("numeric"),
    )


def _load_tensors(path: Path, device: str) -> dict[str, torch.Tensor]:
    """One safetensors file; a missing, truncated or corrupted one is a one-line error naming it."""
    from safetensors import SafetensorError

    if not path.is_file():
        raise FileNotFoundError(f"{path}: tensor file of the checkpoint missing")
    try:
        return load_file(str(path), device=device)
    except (SafetensorError, OSError, RuntimeError) as exc:
        raise ValueError(f"{path}: unreadable safetensors file ({exc})") from None
