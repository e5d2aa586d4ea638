"""Six place starts against six nav-place scenes teleported onto their place stand pose (object
held, arm tucked), in the same layouts: the mean |arm command| of 16 policy samples at each, then
each observation key swapped alone both ways, averaged over the six pairs, with the keys' mean
largest difference.

    .venv/bin/python scripts/probes/handover/key_swaps_teleported.py --run-dir runs/tables-cpu

Needs a run folder with a policy (``<run>/policy``), e.g. the committed agent after ``workbench
restore --archive results/cpu/tables-cpu3-so-far --run-dir runs/verify``. Pair s: layout s % 12,
start seed 100,000,000 + s (results/cpu/probes-handover/README.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from workbench.runners.actors import ActorOptions, build_actor
from workbench.scenes.make import make_env
from workbench.scenes.tasks import ARM_TUCKED


def batch(ctx: dict) -> dict:
    """A decision context (numpy, (context, ...) per key) as the policy's batch of one."""
    return {k: torch.as_tensor(v, dtype=torch.float32).unsqueeze(0) for k, v in ctx.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, required=True, help="run folder with a policy")
    ap.add_argument("--pairs", type=int, default=6)
    a = ap.parse_args()
    torch.set_num_threads(1)
    try:
        actor = build_actor("single", a.run_dir, "nav-place", ActorOptions(num_candidates=1))
    except FileNotFoundError as exc:
        sys.exit(str(exc))
    ag = actor.agent

    def arm(ctx):
        c = ag.policy.sample(batch(ctx), num_samples=16).detach().numpy()[0]
        return float(np.abs(c[:, :, 2:9]).mean())

    z = np.zeros(10, np.float32)
    z[9] = -1.0
    P, N = [], []
    for s in range(a.pairs):
        lay = s % 12
        e1 = make_env("place", layout_seed=lay, obs_mode="state_dict")
        o, _ = e1.reset(seed=100000000 + s, options={"layout_seed": lay})
        actor.reset(e1, o, 0)
        P.append(ag.current_context())
        pa = arm(P[-1])
        e2 = make_env("nav-place", layout_seed=lay, obs_mode="state_dict")
        o, _ = e2.reset(seed=100000000 + s, options={"layout_seed": lay})
        u = e2.unwrapped
        u.set_robot(u.place_stand_pose(), ARM_TUCKED, gripper=u.agent.robot.get_qpos()[0, -1].item())
        u.hold_object()
        o, *_ = e2.step(z)
        actor.reset(e2, o, 0)
        N.append(ag.current_context())
        na = arm(N[-1])
        print(s, "place start", round(pa, 3), "nav-place at stand", round(na, 3), "hold", u.is_holding())
        e1.close()
        e2.close()
    for k in ag.policy.config.state_keys:
        x = np.mean([arm({**n, k: p[k]}) for n, p in zip(N, P)])
        y = np.mean([arm({**p, k: n[k]}) for n, p in zip(N, P)])
        dif = np.mean([np.abs(n[k][-1] - p[k][-1]).max() for n, p in zip(N, P)])
        print(f"{k:18s} nav<-place {x:.3f} place<-nav {y:.3f} mean max|diff| {dif:.3f}")


if __name__ == "__main__":
    main()
