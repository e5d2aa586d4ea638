"""Throughput on a shared machine: each workload quiet, then beside a competitor, in one run.

    .venv/bin/python benchmarks/shared_throughput.py              # all workloads, ~4 minutes
    .venv/bin/python benchmarks/shared_throughput.py --seconds 10 --only train decision

Workloads (each in a fresh process that applies the workbench's thread policy, as a verb does,
see workbench/threads.py): policy training samples/s (the cpu-scale model, batch 256, state +
scan inputs), the K=16 decision (ms, median), rendered env steps/s (both depth cameras), and
eval episodes/s of the oracle expert with ``--workers 2``. Competitors: one busy
single-threaded process (``while 1: pass``), a second training job, and the page's simulator
stepping (an env stepping with rendering). Every figure is printed with its ratio to the quiet
figure and to the fair share: the quiet figure x C / (C + t) for C usable cores and t
competing runnable threads (2/3 beside one busy process on 2 cores; 1/2 for two equal jobs).
The load average at the start and the thread policy each measured process chose are printed.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from workbench.system import environment

ROOT = Path(__file__).resolve().parents[1]
BUSY = "while 1: pass"


# ------------------------------------------------------------------ workloads (run in a child)
def _cpu_policy(episodes: int, length: int):
    """The cpu-scale policy (train-policy's ``cpu`` preset: width 256, two denoiser blocks, state +
    scan; random weights) under the thread policy, with random episodes in the observation spec
    and their sample index."""
    import torch

    from workbench.data.samples import build_sample_index
    from workbench.models.policy import FlowMatchingPolicy, FlowPolicyConfig
    from workbench.obs_spec import INPUT_SETS
    from workbench.presets import POLICY_INPUT_PRESETS, POLICY_PRESETS
    from workbench.system import threads

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from policy_latency import random_episodes

    threads.apply("benchmark", announce=False)
    state_keys, depth_keys = INPUT_SETS[POLICY_INPUT_PRESETS["cpu"]]
    cfg = FlowPolicyConfig(**POLICY_PRESETS["cpu"][0], state_keys=state_keys, depth_keys=depth_keys)
    eps = random_episodes(episodes, length, cfg.depth_shape)
    torch.manual_seed(0)
    policy = FlowMatchingPolicy(cfg)
    policy.fit_normalization(eps)
    return policy, eps, build_sample_index(eps, cfg.context, cfg.horizon, cfg.stride)


def work_train(seconds: float) -> dict:
    import numpy as np

    from workbench.data.samples import gather
    from workbench.models.train_policy import PolicyTrainConfig, batch_to_torch, make_optimizer
    from workbench.system import threads

    policy, eps, index = _cpu_policy(8, 120)
    policy.train()
    opt = make_optimizer(policy, PolicyTrainConfig(batch_size=256))
    rng = np.random.default_rng(0)

    def step():
        batch = batch_to_torch(gather(eps, index, rng.integers(0, len(index), 256)), "cpu")
        loss = policy.loss(batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    for _ in range(2):
        step()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        step()
        n += 1
    return dict(value=n * 256 / (time.perf_counter() - t0), unit="samples/s", threads=threads.as_dict())


def work_decision(seconds: float) -> dict:
    import statistics

    import numpy as np

    from workbench.data.samples import gather
    from workbench.models.train_policy import batch_to_torch
    from workbench.runners.actors import set_torch_threads
    from workbench.system import threads

    policy, eps, index = _cpu_policy(2, 40)
    set_torch_threads("cpu")
    policy.eval()
    obs = batch_to_torch(gather(eps, index, np.array([5])), "cpu")["obs"]
    for _ in range(3):
        policy.sample(obs, 16)
    times, t0 = [], time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        s = time.perf_counter()
        policy.sample(obs, 16)
        times.append((time.perf_counter() - s) * 1e3)
    return dict(
        value=statistics.median(times), unit="ms (K=16, median)", threads=threads.as_dict(), lower_is_better=True
    )


def work_render(seconds: float) -> dict:
    import numpy as np

    from workbench.system import threads

    threads.apply("benchmark", announce=False)
    from workbench.scenes.make import make_env

    env = make_env("nav-place", layout_seed=0, obs_mode="depth")
    env.reset(seed=0, options={"layout_seed": 0})
    a = np.zeros(env.action_space.shape, np.float32)
    for _ in range(3):
        env.step(a)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        env.step(a)
        n += 1
    env.close()
    return dict(value=n / (time.perf_counter() - t0), unit="rendered steps/s", threads=threads.as_dict())


def work_eval(seconds: float) -> dict:
    import tempfile

    from workbench.system import threads

    threads.apply("benchmark", announce=False)
    from workbench.runners.evaluation import EvalSpec, evaluate_method

    with tempfile.TemporaryDirectory() as tmp:
        episodes = max(2, int(seconds // 5))
        spec = EvalSpec(
            task="place",
            method="oracle-expert",
            seeds=[0],
            episodes=episodes,
            num_layouts=2,
            max_steps=600,
            scale="smoke",
        )
        t0 = time.perf_counter()
        evaluate_method(spec, Path(tmp), progress=False, workers=2)
        return dict(
            value=episodes / (time.perf_counter() - t0), unit="eval episodes/s (2 workers)", threads=threads.as_dict()
        )


def work_sim(seconds: float) -> dict:
    """The page's simulator stepping with rendering (a competitor: runs until killed)."""
    return work_render(seconds)


WORKLOADS = {"train": work_train, "decision": work_decision, "render": work_render, "eval": work_eval, "sim": work_sim}


# ------------------------------------------------------------------ orchestration
def _child(name: str, seconds: float, env: dict | None = None) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, __file__, "--child", name, "--seconds", str(seconds)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        cwd=ROOT,
        env={**os.environ, **(env or {})},
    )


def measure(name: str, seconds: float, competitor: str | None, env: dict | None = None) -> dict:
    rivals = []
    if competitor == "busy":
        rivals.append(subprocess.Popen([sys.executable, "-c", BUSY]))
    elif competitor in ("train", "sim"):
        rivals.append(_child(competitor, seconds + 60))
    if rivals:
        time.sleep(3.0 if competitor == "busy" else 12.0)  # let a rival job reach its steady state
    try:
        out = _child(name, seconds, env).communicate(timeout=seconds + 300)[0]
    finally:
        for r in rivals:
            r.kill()
            r.wait()
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=15.0, help="measuring time of each figure")
    ap.add_argument(
        "--only",
        nargs="+",
        choices=("train", "decision", "render", "eval"),
        default=["train", "decision", "render", "eval"],
    )
    ap.add_argument("--child", choices=tuple(WORKLOADS), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(WORKLOADS[args.child](args.seconds)))
        return
    from workbench.system.threads import usable_cores

    cores = usable_cores()
    print(f"load average {os.getloadavg()[0]:.2f} at the start, {cores} usable cores, {args.seconds:.0f} s a figure")
    competitors = {"train": ["busy", "train", "sim"], "decision": ["busy", "sim"], "render": ["busy"], "eval": ["busy"]}
    rival_threads = {"busy": 1, "sim": 1}
    for name in args.only:
        quiet = measure(name, args.seconds, None)
        lower = quiet.get("lower_is_better", False)
        t = quiet["threads"] or {}
        print(
            f"\n{name}: quiet {quiet['value']:.1f} {quiet['unit']}  (torch {t.get('torch_threads')}, "
            f"OMP_WAIT_POLICY {t.get('omp_wait_policy')})"
        )
        if name in ("train", "decision"):  # the old default: OpenMP threads spin between regions
            spin = measure(name, args.seconds, None, {"OMP_WAIT_POLICY": "ACTIVE"})
            r = (spin["value"] / quiet["value"]) if lower else (quiet["value"] / spin["value"])
            print(
                f"  quiet with OMP_WAIT_POLICY ACTIVE (torch's default): {spin['value']:.1f} {spin['unit']}; "
                f"the policy keeps {r:.2f} of it"
            )
        for comp in competitors[name]:
            got = measure(name, args.seconds, comp)
            # a second job of the same kind takes as many cores as this one
            threads_against = rival_threads.get(comp, (quiet["threads"] or {}).get("torch_threads", cores))
            fair = cores / (cores + threads_against) if comp != name else 0.5
            ratio = (quiet["value"] / got["value"]) if lower else (got["value"] / quiet["value"])
            t = got["threads"] or {}
            print(
                f"  beside {comp:>5}: {got['value']:8.1f} {got['unit']:<20} = {ratio:5.2f} of quiet, "
                f"{ratio / fair:5.2f} of the fair share ({fair:.2f})  [torch {t.get('torch_threads')}]"
            )


if __name__ == "__main__":
    environment.prepare()  # the verbs' thread defaults and numeric mode, before torch computes
    main()
