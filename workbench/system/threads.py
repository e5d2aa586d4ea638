"""One thread policy for every verb and every worker, applied before torch, OpenMP or lavapipe start.

Why: on a 2-core machine, torch's default (one OpenMP thread per core, spin-waiting between
parallel regions) beside one other busy process kept far less of its quiet training throughput
than a fair share (docs/benchmarks.md, "Timings behind the presets and defaults"): the spinning
threads take the cores the others need. The policy:

- ``OMP_WAIT_POLICY=PASSIVE``: OpenMP threads sleep instead of spinning between regions;
- torch intra-op threads = the cores this process may use (``os.sched_getaffinity``) divided
  among the live workbench processes (the page's simulator, page jobs, eval workers register
  here), and no more than the cores left idle by everything else (``/proc/stat`` sampled for
  0.1 s at start);
- ``LP_NUM_THREADS`` (lavapipe's threads) = the same share: a rendered 64x64 step costs about the
  same with 1 or 2, but the first picture of a process, where lavapipe builds its pipelines, is
  much faster with 2 (the page's first scene waits for it; docs/benchmarks.md, "Rendering threads");
  collection and eval workers, each one process of several, get 1;
- pool workers: at most the usable cores.

Overrides, in this order of precedence: a verb's own flag (``train-policy --threads``), then
``WORKBENCH_TORCH_THREADS``, ``OMP_WAIT_POLICY``, ``LP_NUM_THREADS``, ``WORKBENCH_WORKERS`` in
the environment. The chosen values are printed as one ``threads:`` line (so they land in every
job's log) and :func:`as_dict` gives them to the results files.
Dependency-free; torch is configured only if something already imported it.
"""

from __future__ import annotations

import atexit
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from workbench.system.procs import pid_alive

#: how long the CPU load is sampled at start (s)
LOAD_SAMPLE_S = 0.1


@dataclass(frozen=True)
class ThreadPolicy:
    cores: int  # cores this process may run on
    peers: int  # other live workbench processes on this machine
    busy_cores: float  # cores kept busy by everything else when this process started
    torch_threads: int
    omp_wait_policy: str
    lavapipe_threads: int
    max_workers: int
    overrides: tuple[str, ...]  # which values came from the environment

    def line(self) -> str:
        over = f"; from the environment: {', '.join(self.overrides)}" if self.overrides else ""
        from workbench.system import numeric

        return (
            f"threads: torch {self.torch_threads}, OMP_WAIT_POLICY {self.omp_wait_policy}, "
            f"LP_NUM_THREADS {self.lavapipe_threads}, workers <= {self.max_workers} "
            f"({self.cores} cores, {self.busy_cores:.1f} busy, {self.peers} other workbench "
            f"process{'es' if self.peers != 1 else ''}{over}); {numeric.line()}"
        )


_current: ThreadPolicy | None = None


def usable_cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _cpu_times() -> tuple[int, int] | None:
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    except OSError:
        return None
    values = [int(v) for v in fields]
    idle = values[3] + (values[4] if len(values) > 4 else 0)  # idle + iowait
    return idle, sum(values[:8])


def busy_cores(sample_s: float = LOAD_SAMPLE_S) -> float:
    """Cores kept busy by other processes, from the machine's CPU counters over ``sample_s``."""
    a = _cpu_times()
    if a is None:
        return 0.0
    time.sleep(sample_s)
    b = _cpu_times()
    total = b[1] - a[1]
    if total <= 0:
        return 0.0
    return (os.cpu_count() or 1) * (1.0 - (b[0] - a[0]) / total)


def _registry() -> Path:
    return Path(os.environ.get("WORKBENCH_PROC_DIR") or f"/tmp/workbench-{os.getuid()}-procs")


def _live_peers(registry: Path) -> int:
    n = 0
    for entry in registry.glob("*"):
        try:
            pid = int(entry.name)
        except ValueError:
            continue
        if pid == os.getpid():
            continue
        if pid_alive(pid):
            n += 1
        else:
            entry.unlink(missing_ok=True)  # left by a kill
    return n


def _register(registry: Path, role: str) -> None:
    try:
        registry.mkdir(parents=True, exist_ok=True)
        mine = registry / str(os.getpid())
        mine.write_text(role)
    except OSError:
        return
    atexit.register(lambda: mine.unlink(missing_ok=True))


def _env_int(name: str, minimum: int = 1) -> int | None:
    raw = os.environ.get(name)
    if raw is None or raw == "":
        return None
    try:
        value = int(raw)
    except ValueError:
        raise ValueError(f"environment variable {name}: expected an integer, got {raw!r}") from None
    if value < minimum:
        raise ValueError(f"environment variable {name}: must be >= {minimum}, got {value}")
    return value


def _given() -> frozenset:
    """The thread variables the user set (not :func:`workbench.system.environment.prepare`'s defaults)."""
    from workbench.system import environment

    return environment.given()


def choose(sample_s: float = LOAD_SAMPLE_S) -> ThreadPolicy:
    """The policy for a new process (nothing is applied or registered)."""
    cores = usable_cores()
    peers = _live_peers(_registry())
    busy = busy_cores(sample_s) if sample_s > 0 else 0.0
    overrides = []
    share = max(1, cores // (1 + peers))
    idle = max(1, int(round(cores - min(busy, cores))))
    fair = max(1, min(share, idle))  # this process's cores: its share, no more than what lies idle
    torch_threads = _env_int("WORKBENCH_TORCH_THREADS")
    if torch_threads is None:
        torch_threads = fair
    else:
        overrides.append("WORKBENCH_TORCH_THREADS")
    given = _given()
    wait = os.environ.get("OMP_WAIT_POLICY") if "OMP_WAIT_POLICY" in given else None
    if wait:
        overrides.append("OMP_WAIT_POLICY")
    lp = _env_int("LP_NUM_THREADS", minimum=0) if "LP_NUM_THREADS" in given else None
    if lp is None:
        lp = fair
    else:
        overrides.append("LP_NUM_THREADS")
    workers = _env_int("WORKBENCH_WORKERS")
    if workers is None:
        workers = cores
    else:
        overrides.append("WORKBENCH_WORKERS")
    return ThreadPolicy(
        cores=cores,
        peers=peers,
        busy_cores=round(busy, 2),
        torch_threads=torch_threads,
        omp_wait_policy=(wait or "PASSIVE").upper(),
        lavapipe_threads=lp,
        max_workers=workers,
        overrides=tuple(overrides),
    )


def apply(role: str = "main", announce: bool = True, sample_s: float = LOAD_SAMPLE_S) -> ThreadPolicy:
    """Choose the policy, set it in this process's environment (inherited by spawned workers and
    page jobs), configure torch if it is already loaded, and register this process (as ``role``:
    the verb) as a peer of the processes that start after it."""
    global _current
    from workbench.system import numeric

    numeric.mode()  # a bad WORKBENCH_NUMERIC is a one-line error before anything starts
    policy = choose(sample_s)
    os.environ["OMP_WAIT_POLICY"] = policy.omp_wait_policy
    os.environ["OMP_NUM_THREADS"] = str(policy.torch_threads)
    os.environ["MKL_NUM_THREADS"] = str(policy.torch_threads)
    os.environ["LP_NUM_THREADS"] = str(policy.lavapipe_threads)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(policy.torch_threads)
    _register(_registry(), role)
    _current = policy
    if announce:
        print(policy.line(), file=sys.stderr, flush=True)
    return policy


def apply_in_worker() -> None:
    """Pool-worker initialiser: one torch thread (the pool is the parallelism), passive OpenMP,
    and the worker dies with its parent."""
    from workbench.system.procs import die_with_parent

    die_with_parent()
    os.environ["OMP_WAIT_POLICY"] = os.environ.get("OMP_WAIT_POLICY") or "PASSIVE"
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["MKL_NUM_THREADS"] = "1"
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def workers(requested: int) -> int:
    """Pool size for ``requested`` workers under the current policy (at most the usable cores,
    or ``WORKBENCH_WORKERS``)."""
    cap = _current.max_workers if _current is not None else usable_cores()
    return max(1, min(int(requested), cap))


def torch_threads(default: int | None = None) -> int:
    """The torch intra-op thread count the policy chose (``default`` if none was applied)."""
    if _current is not None:
        return _current.torch_threads
    return default if default is not None else max(1, min(2, usable_cores()))


def as_dict() -> dict | None:
    from workbench.system import numeric

    return None if _current is None else {**asdict(_current), "numeric": numeric.mode()}


__all__ = [
    "LOAD_SAMPLE_S",
    "ThreadPolicy",
    "apply",
    "apply_in_worker",
    "as_dict",
    "busy_cores",
    "choose",
    "torch_threads",
    "usable_cores",
    "workers",
]
