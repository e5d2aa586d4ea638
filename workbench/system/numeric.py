"""The numeric mode of runs of record, and the machine fingerprint that tells two numeric paths apart.

Why: a learned episode is chaotic. A 1e-5 difference in one chunk's floats moves the robot's end
pose, and over 2,700 steps it can flip the outcome. The physics replays bit for bit (the experts'
cells do on any machine), but the policy's and the critic's math follows

* the thread count (parallel reductions split the work differently), and
* the CPU's code path: MKL, ATen's vectorised kernels and oneDNN's convolutions each dispatch to
  AVX2 or AVX-512 by what the CPU has.

Each of these changes the bits on its own, and the thread count does too (docs/findings.md,
"Numeric mode", has the measurements).

The ``record`` mode (the default; ``WORKBENCH_NUMERIC=native`` turns it off):

* pins the three libraries, and numpy's SIMD loops and OpenBLAS, to their AVX2 path (any x86-64
  CPU of the last decade has it), set in the environment by :func:`workbench.system.environment.prepare`, before the
  libraries read it; a value the user already set wins (this is how a test stands in for another
  machine);
* runs the policy's and the critic's math in an episode on :data:`EPISODE_THREADS` torch thread,
  whatever ``--workers`` is, and training on :data:`TRAINING_THREADS`, whatever the load;
* asks torch for deterministic algorithms where it has them (``warn_only``: CPU ops without a
  deterministic twin still run).

:func:`fingerprint` hashes the outputs of a fixed reference computation (and, given an actor,
of its models on a fixed input) together with the mode. Two processes with one fingerprint
compute the same bits; :mod:`workbench.experiments.archive` replays a cell bitwise then, and judges its
outcomes statistically otherwise. :func:`weights_digest` is the machine-independent hash of the
weights, which tells "another machine" from "other weights".
"""

from __future__ import annotations

import hashlib
import os
import sys
from typing import Any

import numpy as np

#: The environment variable that selects the mode.
MODE_ENV = "WORKBENCH_NUMERIC"
MODES = ("record", "native")
#: The code paths the record mode pins (environment variable -> value).
RECORD_PATHS = {
    "MKL_CBWR": "AVX2",
    "ATEN_CPU_CAPABILITY": "avx2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    # numpy's own SIMD loops and its OpenBLAS (the experts' IK, the observation maps):
    # the expert demos re-collected on an AVX-512 machine differed from another's in 3
    # of 600 episodes (docs/findings.md, "Numeric mode")
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    "OPENBLAS_CORETYPE": "Haswell",
    # cuBLAS needs a fixed workspace for deterministic matrix products on a GPU
    "CUBLAS_WORKSPACE_CONFIG": ":4096:8",
}
#: torch threads of the policy's and the critic's math in an episode (record mode).
EPISODE_THREADS = 1
#: torch threads of training (record mode): fixed, so that the load at start does not choose them.
TRAINING_THREADS = 2

#: the code-path variables the user gave (told apart from what :func:`prepare_environment` set)
_GIVEN: dict[str, str] = {}


def mode() -> str:
    """``record`` or ``native`` (from ``WORKBENCH_NUMERIC``; a bad value is a one-line error)."""
    value = (os.environ.get(MODE_ENV) or "record").strip().lower()
    if value not in MODES:
        raise ValueError(f"environment variable {MODE_ENV}: expected one of {MODES}, got {value!r}")
    return value


def prepare_environment() -> None:
    """Set the record mode's code paths in the environment (before torch's libraries start);
    values the user set are kept. Called by :func:`workbench.system.environment.prepare`."""
    for key in RECORD_PATHS:
        if os.environ.get(key):
            _GIVEN[key] = os.environ[key]
    try:
        record = mode() == "record"
    except ValueError:
        return  # reported by the first mode() call of a verb
    if record:
        for key, value in RECORD_PATHS.items():
            os.environ.setdefault(key, value)


def threads_for(role: str, default: int) -> int:
    """torch threads for ``role`` (``episode`` or ``training``): the mode's fixed count, or
    ``default`` (the thread policy's share) in native mode. ``WORKBENCH_TORCH_THREADS`` (or a
    verb's ``--threads``) wins in both: the fingerprint then says which count made the bits."""
    given = os.environ.get("WORKBENCH_TORCH_THREADS")
    if given:
        return max(1, int(given))
    if mode() != "record":
        return default
    return {"episode": EPISODE_THREADS, "training": TRAINING_THREADS}[role]


def configure_torch(role: str, default: int | None = None) -> int:
    """Set torch's threads for ``role`` (see :func:`threads_for`) and, in record mode, its
    deterministic algorithms; returns the thread count."""
    import torch

    n = threads_for(role, default if default is not None else torch.get_num_threads())
    torch.set_num_threads(n)
    if mode() == "record":
        torch.use_deterministic_algorithms(True, warn_only=True)
    return n


def describe() -> dict:
    """The mode and the code paths in effect (for the ``threads:`` line and the records)."""
    paths = {k: os.environ.get(k) for k in RECORD_PATHS if k != "CUBLAS_WORKSPACE_CONFIG"}
    out: dict[str, Any] = {"mode": mode(), "paths": paths, "given": dict(_GIVEN)}
    if "torch" in sys.modules:
        import torch

        out.update(
            torch=torch.__version__,
            cpu_capability=torch.backends.cpu.get_cpu_capability(),
            threads=torch.get_num_threads(),
        )
    return out


def line() -> str:
    """One line for the ``threads:`` print."""
    if mode() != "record":
        return "numeric native (the CPU's own code paths; records may differ on another machine)"
    paths = ", ".join(f"{k}={os.environ.get(k)}" for k in ("MKL_CBWR", "ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA"))
    return (
        f"numeric record ({paths}, numpy on AVX2; {EPISODE_THREADS} torch thread in episodes, "
        f"{TRAINING_THREADS} in training)"
    )


def _digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(a.detach().float().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def reference_digest() -> str:
    """Hash of a fixed, seeded reference computation (convolution, attention, layer norm, GELU,
    matrix products and reductions, the ops the models are made of, and numpy's loops and
    solves) on this process's code path and thread count: the part of the fingerprint that needs
    no weights."""
    import torch
    from torch import nn

    with torch.random.fork_rng(devices=[]), torch.no_grad():
        torch.manual_seed(12345)
        conv = nn.Sequential(nn.Conv2d(2, 8, 3, stride=2), nn.GELU(), nn.Conv2d(8, 16, 3, stride=2), nn.Flatten())
        layer = nn.TransformerEncoderLayer(64, 4, 128, dropout=0.0, batch_first=True).eval()
        x = torch.rand(16, 2, 32, 32)
        feats = conv(x)
        tokens = nn.functional.linear(feats, torch.randn(64 * 6, feats.shape[1]) * 0.05).reshape(16, 6, 64)
        out = layer(tokens)
        return _digest(out, out.sum(1), torch.softmax(out.mean(-1), -1), torch.from_numpy(_numpy_reference()))


def _numpy_reference():
    """numpy's part of the reference: its SIMD loops and its LAPACK (the experts' IK solves)."""

    rng = np.random.default_rng(12345)
    a = rng.normal(size=(64, 64))
    x = rng.normal(size=4096)
    return np.concatenate(
        [np.linalg.solve(a @ a.T + np.eye(64), a[:, 0]), np.exp(x), np.sin(x), np.arctan2(x, x[::-1]), [np.sum(x * x)]]
    ).astype(np.float64)


def _models(actor) -> dict[str, Any]:
    """The torch modules an actor decides with, by name (policy, critic, skills, ...)."""
    from torch import nn

    found: dict[str, Any] = {}
    for holder in [actor] + ([actor.agent] if hasattr(actor, "agent") else []):
        for name, value in vars(holder).items():
            if isinstance(value, nn.Module):
                found[name] = value
            elif isinstance(value, dict):
                found.update({f"{name}.{k}": v for k, v in value.items() if isinstance(v, nn.Module)})
    return dict(sorted(found.items()))


def weights_digest(actor) -> dict[str, str]:
    """Hash of every model's weights (and buffers: the normalisation statistics), by model name;
    the same on every machine."""
    out = {}
    for name, module in _models(actor).items():
        h = hashlib.sha256()
        for key, tensor in sorted(module.state_dict().items()):
            h.update(key.encode())
            h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
        out[name] = h.hexdigest()[:16]
    return out


def _agent_outputs(agent) -> str:
    """Hash of the policy's K = 4 chunks and the critic's Q and MC-dropout Q on a fixed input."""
    import torch

    from workbench.obs_spec import STATE_DIMS

    policy, critic = agent.policy, agent.critic
    cfg = policy.config
    gen = torch.Generator(device=policy.device).manual_seed(7)
    obs = {
        k: torch.randn((1, cfg.context, STATE_DIMS[k]), generator=gen, device=policy.device) * 0.5
        for k in cfg.state_keys
    }
    obs.update(
        {
            k: 0.3 + 3.0 * torch.rand((1, cfg.context, *cfg.depth_shape), generator=gen, device=policy.device)
            for k in cfg.depth_keys
        }
    )
    chunks = policy.sample(obs, 4, generator=gen)
    arrays = [chunks]
    if critic is not None:
        with torch.random.fork_rng(devices=[]), torch.no_grad():
            torch.manual_seed(7)
            q, q_mc = critic.scores(obs, chunks, passes=2)
        arrays += [q, q_mc]
    return _digest(*arrays)


def fingerprint(actor=None) -> dict:
    """The machine fingerprint: the mode, the reference digest, the torch thread count and (given
    an actor with a flow-matching agent) the digest of its models' outputs on a fixed input, with
    ``id`` a hash of them; plus ``weights`` (:func:`weights_digest`), which is not part of ``id``."""
    import torch

    parts = {"mode": mode(), "reference": reference_digest(), "threads": torch.get_num_threads()}
    if actor is not None and hasattr(actor, "agent"):
        parts["outputs"] = _agent_outputs(actor.agent)
    parts["id"] = hashlib.sha256(repr(sorted(parts.items())).encode()).hexdigest()[:16]
    if actor is not None:
        parts["weights"] = weights_digest(actor)
    return {**parts, "paths": describe()["paths"]}


__all__ = [
    "EPISODE_THREADS",
    "MODES",
    "MODE_ENV",
    "RECORD_PATHS",
    "TRAINING_THREADS",
    "configure_torch",
    "describe",
    "fingerprint",
    "line",
    "mode",
    "prepare_environment",
    "reference_digest",
    "threads_for",
    "weights_digest",
]
