"""Success of each scripted expert over N seeded start states of its sub-task env, and of the
oracle composition per task (state mode). Prints a table.

    python benchmarks/expert_success.py --n 100 --grasp magic --workers 2
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time

import numpy as np

from workbench.system import environment

MODES = ("nav_to_pick", "pick", "open_drawer", "pick_from_drawer", "nav_to_place", "place")
TASKS = ("nav-place", "nav-pick-nav-place", "nav-open-pick-nav-place")
SEED_START = 200_000_000  # start states disjoint from the training collection's seed blocks


def _run(job):
    kind, seeds, grasp, noise, perturb, hold_turn_scale, carry_arm_scale = job
    from workbench.data.collect import _make, run_expert

    cfg = dict(
        grasp_mode=grasp,
        depth_resolution=64,
        noise=noise,
        perturb=perturb,
        hold_turn_scale=hold_turn_scale,
        carry_arm_scale=carry_arm_scale,
        seed=0,
        step_limit=600,
    )
    env, _ = _make("state_dict", cfg)
    ok, lens, t0 = 0, [], time.time()
    for s in seeds:
        d = run_expert(env, kind, s % 1000, SEED_START + s, cfg)
        ok += d["success"]
        lens.append(len(d["actions"]))
        # one line per episode, so a long run killed part-way still leaves its tally
        print(f"EP {kind} {s} {int(d['success'])} {len(d['actions'])}", flush=True)
    env.close()
    return kind, ok, len(seeds), float(np.mean(lens)), time.time() - t0


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--n", type=int, default=100)
    p.add_argument("--grasp", default="magic", choices=["magic", "physical"])
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--kinds", nargs="*", default=list(MODES + TASKS))
    p.add_argument("--no-noise", action="store_true")
    p.add_argument("--perturb", type=float, default=0.0, help="DART burst std (collect's cpu scale: 0.3)")
    p.add_argument(
        "--hold-turn-scale",
        type=float,
        default=0.0,
        help="fraction of the turn-rate burst while the base holds its yaw (collect's presets: 0.15)",
    )
    p.add_argument(
        "--carry-arm-scale",
        type=float,
        default=0.0,
        help="fraction of the arm burst while a navigation expert holds the tuck (collect's presets: 0.5)",
    )
    p.add_argument("--first", type=int, default=0, help="first start index (extend an earlier run with new seeds)")
    a = p.parse_args()
    jobs = []
    for k in a.kinds:  # split each kind in two halves so both workers stay busy
        seeds = list(range(a.first, a.first + a.n))
        jobs += [
            (k, seeds[i :: a.workers], a.grasp, not a.no_noise, a.perturb, a.hold_turn_scale, a.carry_arm_scale)
            for i in range(a.workers)
        ]
    agg = {}
    with mp.get_context("spawn").Pool(a.workers) as pool:
        for kind, ok, n, mean_len, secs in pool.imap_unordered(_run, jobs):
            r = agg.setdefault(kind, [0, 0, 0.0, 0.0])
            r[0] += ok
            r[1] += n
            r[2] += mean_len * n
            r[3] += secs
    print(
        f"grasp={a.grasp}  noise={not a.no_noise}  perturb={a.perturb}  hold_turn_scale={a.hold_turn_scale}  carry_arm_scale={a.carry_arm_scale}  N={a.n}  starts {a.first}..{a.first + a.n - 1}"
    )
    print(f"{'kind':26s} {'success':>10s} {'rate':>7s} {'mean steps':>11s} {'s/episode':>10s}")
    for k in a.kinds:
        ok, n, sl, secs = agg[k]
        print(f"{k:26s} {ok:>4d}/{n:<5d} {ok / n:7.2%} {sl / n:11.0f} {secs / n:10.2f}")


if __name__ == "__main__":
    environment.prepare()  # the verbs' thread defaults and numeric mode, before torch computes
    main()
