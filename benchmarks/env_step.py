"""Cost of a rendered env step (physics + both depth cameras) against a physics-only step.

Everything is measured side by side in one run, interleaved and repeated, and medians are
printed, because this 2-core machine is shared and absolute timings drift:

* per robot (``fetch`` = stock meshes, the reference; ``fetch_lowpoly`` = decimated visuals):
  ms per physics-only step (``obs_mode="state_dict"``), ms per rendered step (``obs_mode="depth"``),
  their ratio, ms per render alone, and the ms per step when depth is rendered only at decision
  steps (the two context frames t-1, t of every H-step chunk: 2 of every H steps);
* the floor: render alone with the robot hidden, and with everything hidden (fixed per-frame cost);
* lavapipe rasteriser threads (``LP_NUM_THREADS``), each setting in a fresh process;
* rendered steps/s with 1 and 2 worker processes (each its own env, started together).

    .venv/bin/python benchmarks/env_step.py                   # all of it, ~5-10 min here
    .venv/bin/python benchmarks/env_step.py --lp-threads --workers   # in-process figures only
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

from workbench.system import environment


def actions(n: int, seed: int) -> np.ndarray:
    """Smooth random actions (a random walk in [-1, 1]) so the robot drives and moves its arm."""
    rng = np.random.default_rng(seed)
    a = np.cumsum(rng.normal(0, 0.3, (n, 10)), axis=0)
    return np.clip(a, -1, 1).astype(np.float32)


def timed_steps(
    env, acts: np.ndarray, render_every: tuple[int, ...] | None = None, horizon: int = 8
) -> tuple[float, float]:
    """(wall ms, CPU ms) per ``env.step``; with ``render_every`` (phases mod ``horizon``) also
    render depth at those steps. CPU time is this process's, lavapipe's rasteriser threads
    included: the work a step costs, less disturbed than wall time by other jobs on the cores."""
    u = env.unwrapped
    t, c = time.perf_counter(), time.process_time()
    for i, a in enumerate(acts):
        env.step(a)
        if render_every is not None and i % horizon in render_every:
            u.render_depth()
    return (time.perf_counter() - t) / len(acts) * 1000, (time.process_time() - c) / len(acts) * 1000


def timed_renders(env, n: int) -> tuple[float, float]:
    u = env.unwrapped
    t, c = time.perf_counter(), time.process_time()
    for _ in range(n):
        u.render_depth()
    return (time.perf_counter() - t) / n * 1000, (time.process_time() - c) / n * 1000


def set_visibility(env, which: str, value: float) -> None:
    import sapien

    u = env.unwrapped
    if which == "robot":
        entities = [link._objs[0].entity for link in u.agent.robot.links]
    else:
        entities = list(u.scene.sub_scenes[0].entities)
    for e in entities:
        body = e.find_component_by_type(sapien.render.RenderBodyComponent)
        if body is not None:
            body.visibility = value


def in_process(args, robots: list[str]) -> dict:
    """The side-by-side figures of this process (its LP_NUM_THREADS as it was started)."""
    import torch

    torch.set_num_threads(1)
    from workbench.scenes import fast_render
    from workbench.scenes.make import make_env

    fast_render.FetchLowPoly.decimation = fast_render.decimation_config(
        args.face_fraction, args.aggressiveness, args.keep_whole
    )
    envs = {}
    for r in robots:
        envs[r] = dict(
            physics=make_env(args.task, layout_seed=args.layout, obs_mode="state_dict", robot_uids=r),
            rendered=make_env(args.task, layout_seed=args.layout, obs_mode="depth", robot_uids=r),
        )
    acts = actions(args.steps, args.seed)
    samples: dict[str, list[float]] = {}

    def add(key, value):  # value: (wall, cpu)
        samples.setdefault(key, []).append(value[0])
        samples.setdefault(key + "_cpu", []).append(value[1])

    decision = (args.horizon - 1, 0)  # frames t-1 and t of each decision t (t = 0, H, 2H, ...)
    for _ in range(args.repeats):
        for r, e in envs.items():
            for env in e.values():
                env.reset(seed=args.seed)
            phys = timed_steps(e["physics"], acts)
            rend = timed_steps(e["rendered"], acts)
            e["physics"].reset(seed=args.seed)
            dec = timed_steps(e["physics"], acts, render_every=decision, horizon=args.horizon)
            add(f"{r}/physics_ms", phys)
            add(f"{r}/rendered_ms", rend)
            add(f"{r}/ratio", (rend[0] / phys[0], rend[1] / phys[1]))
            add(f"{r}/decision_render_ms", dec)
            add(f"{r}/decision_ratio", (dec[0] / phys[0], dec[1] / phys[1]))
            add(f"{r}/render_only_ms", timed_renders(e["rendered"], args.renders))
            if args.floor:
                set_visibility(e["rendered"], "robot", 0.0)
                add(f"{r}/render_robot_hidden_ms", timed_renders(e["rendered"], args.renders))
                set_visibility(e["rendered"], "all", 0.0)
                add(f"{r}/render_all_hidden_ms", timed_renders(e["rendered"], args.renders))
                set_visibility(e["rendered"], "all", 1.0)
    out = {k: float(np.median(v)) for k, v in samples.items()}
    out["lp_num_threads"] = os.environ.get("LP_NUM_THREADS", "default")
    out["decimation"] = str(fast_render.FetchLowPoly.decimation)
    for r, e in envs.items():
        from workbench.scenes.fast_render import visual_triangle_counts

        tri = visual_triangle_counts(e["rendered"])
        out[f"{r}/robot_triangles"] = sum(v for k, v in tri.items() if k != "scene")
        out[f"{r}/scene_triangles"] = tri["scene"]
        for env in e.values():
            env.close()
    return out


def _worker(task, layout, robot, steps, seed, decimation, barrier, queue):
    import torch

    torch.set_num_threads(1)
    from workbench.scenes import fast_render
    from workbench.scenes.make import make_env

    fast_render.FetchLowPoly.decimation = decimation
    env = make_env(task, layout_seed=layout, obs_mode="depth", robot_uids=robot)
    env.reset(seed=seed)
    acts = actions(steps, seed)
    timed_steps(env, acts[: max(1, steps // 10)])  # warm-up
    barrier.wait()
    t = time.perf_counter()
    timed_steps(env, acts)
    queue.put(time.perf_counter() - t)
    env.close()


def workers_throughput(args, robot: str, n_workers: int) -> float:
    """Rendered steps/s of ``n_workers`` processes stepping their own env at the same time."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    from workbench.scenes import fast_render

    decimation = fast_render.decimation_config(args.face_fraction, args.aggressiveness, args.keep_whole)
    barrier, queue = ctx.Barrier(n_workers), ctx.Queue()
    procs = [
        ctx.Process(
            target=_worker,
            args=(args.task, args.layout, robot, args.worker_steps, args.seed + i, decimation, barrier, queue),
        )
        for i in range(n_workers)
    ]
    for p in procs:
        p.start()
    times = [queue.get() for _ in procs]
    for p in procs:
        p.join()
    return n_workers * args.worker_steps / max(times)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="pick")
    p.add_argument("--layout", type=int, default=0, help="layout seed")
    p.add_argument("--robots", nargs="+", default=["fetch", "fetch_lowpoly"], help="robot_uids to compare")
    p.add_argument("--steps", type=int, default=100, help="steps per timed block")
    p.add_argument("--renders", type=int, default=50, help="renders per render-only block")
    p.add_argument("--repeats", type=int, default=5, help="interleaved repeats (medians are printed)")
    p.add_argument("--horizon", type=int, default=8, help="H: decision every H steps, frames t-1 and t rendered")
    p.add_argument("--no-floor", dest="floor", action="store_false", help="skip the robot-hidden/all-hidden renders")
    p.add_argument(
        "--lp-threads",
        type=int,
        nargs="*",
        default=[0, 1, 2],
        help="LP_NUM_THREADS settings to measure, each in a fresh process (none: skip)",
    )
    p.add_argument("--workers", type=int, nargs="*", default=[1, 2], help="worker counts for steps/s (none: skip)")
    p.add_argument("--worker-steps", type=int, default=200)
    p.add_argument("--worker-robots", nargs="+", default=None, help="robots for the worker runs (default --robots)")
    p.add_argument("--face-fraction", type=float, default=None, help="override DecimationConfig.face_fraction")
    p.add_argument("--aggressiveness", type=float, default=None, help="override DecimationConfig.aggressiveness")
    p.add_argument("--keep-whole", nargs="*", default=None, help="override DecimationConfig.keep_whole (mesh stems)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None, help="also write all figures to this JSON file")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    for name in ("steps", "renders", "repeats", "horizon", "worker_steps"):
        if getattr(args, name) < 1:
            raise SystemExit(f"--{name.replace('_', '-')} must be >= 1")

    if args.child:  # one LP_NUM_THREADS setting: figures as JSON on the last line
        print(json.dumps(in_process(args, args.robots)))
        return

    report: dict = {}
    print(
        f"task {args.task}, layout {args.layout}, {args.steps} steps x {args.repeats} repeats, medians; "
        f"LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS', 'default')}"
    )
    t0 = time.time()
    fig = in_process(args, args.robots)
    report["in_process"] = fig
    cols = (
        "physics_ms",
        "rendered_ms",
        "ratio",
        "render_only_ms",
        "decision_render_ms",
        "decision_ratio",
        "render_robot_hidden_ms",
        "render_all_hidden_ms",
    )
    heads = ("phys ms", "rend ms", "ratio", "render ms", "dec. ms", "dec. ratio", "no-robot", "nothing")
    print(f"{'robot':15s} {'clock':5s} {'tris':>7s} " + " ".join(f"{h:>10s}" for h in heads))
    for r in args.robots:
        for clock, suffix in (("wall", ""), ("cpu", "_cpu")):
            vals = [fig.get(f"{r}/{c}{suffix}", float("nan")) for c in cols]
            print(f"{r:15s} {clock:5s} {fig[f'{r}/robot_triangles']:7d} " + " ".join(f"{v:10.2f}" for v in vals))
    print(
        f"(scene triangles {fig[f'{args.robots[0]}/scene_triangles']}; 'dec.' = depth only at frames t-1, t of "
        f"every H={args.horizon} steps; render columns = both cameras, no physics; cpu = process CPU time incl. "
        f"lavapipe threads; {time.time() - t0:.0f} s)"
    )

    if args.lp_threads:
        report["lp_threads"] = {}
        print(f"\nLP_NUM_THREADS (fresh process each, robot {args.robots[-1]}):")
        for n in args.lp_threads:
            env = dict(os.environ, LP_NUM_THREADS=str(n))
            cmd = [
                sys.executable,
                __file__,
                "--child",
                "--robots",
                args.robots[-1],
                "--task",
                args.task,
                "--layout",
                str(args.layout),
                "--steps",
                str(args.steps),
                "--renders",
                str(args.renders),
                "--repeats",
                str(args.repeats),
                "--horizon",
                str(args.horizon),
                "--no-floor",
                "--seed",
                str(args.seed),
            ]
            for flag, value in (("--face-fraction", args.face_fraction), ("--aggressiveness", args.aggressiveness)):
                if value is not None:
                    cmd += [flag, str(value)]
            if args.keep_whole is not None:
                cmd += ["--keep-whole", *args.keep_whole]
            res = subprocess.run(cmd, env=env, capture_output=True, text=True)
            if res.returncode != 0:
                raise SystemExit(f"LP_NUM_THREADS={n} child failed:\n{res.stderr[-2000:]}")
            child = json.loads(res.stdout.strip().splitlines()[-1])
            report["lp_threads"][n] = child
            r = args.robots[-1]
            print(
                f"  LP_NUM_THREADS={n}: phys {child[f'{r}/physics_ms']:.2f} ms, rendered {child[f'{r}/rendered_ms']:.2f} ms, "
                f"ratio {child[f'{r}/ratio']:.2f} (cpu {child[f'{r}/ratio_cpu']:.2f}), render alone "
                f"{child[f'{r}/render_only_ms']:.2f} ms (cpu {child[f'{r}/render_only_ms_cpu']:.2f})"
            )

    if args.workers:
        report["workers"] = {}
        print("\nrendered steps/s (each worker its own process and env, default LP threads):")
        for r in args.worker_robots or args.robots:
            row = {n: workers_throughput(args, r, n) for n in args.workers}
            report["workers"][r] = row
            print(f"  {r:15s} " + "  ".join(f"{n} worker(s): {v:6.1f}/s" for n, v in row.items()))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report, fh, indent=1)


if __name__ == "__main__":
    environment.prepare()  # the verbs' thread defaults and numeric mode, before torch computes
    main()
