"""workbench: implicit-behavior coordination (flow-matching policy + in-sample-planning critic)
on ManiSkill3 / SAPIEN with Fetch, with a viser UI."""
import os as _os

# One lavapipe rasteriser thread per process: at 64x64 depth the thread hand-off costs more than it
# saves (benchmarks/env_step.py on 2 cores: rendered/physics step ratio 2.76 with 1 thread vs 3.28
# with the default), and collection/eval scale over processes instead (2 workers: 2x steps/s).
# Set before SAPIEN creates its Vulkan device; an explicit LP_NUM_THREADS in the environment wins.
# OpenMP threads sleep between parallel regions instead of spinning (a spinning torch thread
# takes the core another process needs; see workbench/threads.py, which the CLI applies in full).
#: the thread settings the user gave in the environment (told apart from these defaults)
ENV_GIVEN = frozenset(k for k in ("LP_NUM_THREADS", "OMP_WAIT_POLICY") if _os.environ.get(k))
_os.environ.setdefault("LP_NUM_THREADS", "1")
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

# The numeric mode of runs of record pins MKL, ATen and oneDNN to one code path, which they read
# when torch first computes: so it is set here, before any workbench module imports torch
# (workbench/numeric.py; WORKBENCH_NUMERIC=native leaves the CPU's own paths).
from workbench import numeric as _numeric  # noqa: E402

_numeric.prepare_environment()
