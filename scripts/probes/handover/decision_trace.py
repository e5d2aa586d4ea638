"""Per-decision trace of `single` on a full task, with 16 extra policy samples per decision: the
base's distance and yaw to the place stand pose, whether the object is held, the arm command of the
executed chunk and of the 16 samples (how many are place chunks, |arm| > 0.1), the base command and
the held object's height.

    .venv/bin/python scripts/probes/handover/decision_trace.py --run-dir runs/tables-cpu2 nav-place 4 [--every 3]

Needs a run folder with a policy (``<run>/policy``), e.g. the committed agent after ``workbench
restore --archive results/cpu/tables-cpu3-so-far --run-dir runs/verify``. Episode j: the eval's
episode j (layout j % --num-layouts, 12 in the hand-over runs; start seed 100,000,000 + j). Made
results/cpu/probes-handover/carry-arm-dart/diag2_nav-place_ep4.txt.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from workbench.runners.actors import ActorOptions, build_actor
from workbench.runners.evaluation import EvalSpec
from workbench.scenes.make import make_env


def batch(ctx: dict) -> dict:
    """A decision context (numpy, (context, ...) per key) as the policy's batch of one."""
    return {k: torch.as_tensor(v, dtype=torch.float32).unsqueeze(0) for k, v in ctx.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, required=True, help="run folder with a policy")
    ap.add_argument("task")
    ap.add_argument("episode", type=int, help="episode index j")
    ap.add_argument("--every", type=int, default=3, help="print every N-th decision")
    ap.add_argument("--num-layouts", type=int, default=12)
    ap.add_argument("--max-steps", type=int, default=900)
    a = ap.parse_args()
    torch.set_num_threads(1)
    spec = EvalSpec(
        task=a.task, method="single", seeds=[0], episodes=50, num_layouts=a.num_layouts, max_steps=a.max_steps
    )
    try:
        actor = build_actor("single", a.run_dir, a.task, ActorOptions(num_candidates=1))
    except FileNotFoundError as exc:
        sys.exit(str(exc))
    lay, es = spec.episode(a.episode)
    env = make_env(a.task, layout_seed=lay, obs_mode="state_dict")
    obs, info = env.reset(seed=es, options={"layout_seed": lay})
    actor.reset(env, obs, 0)
    u, ag = env.unwrapped, actor.agent
    last, n = None, 0
    for step in range(a.max_steps):
        act = actor.act(env, obs)
        d = ag.last_decision
        if d is not last:
            last, n = d, n + 1
            if n % a.every == 0:
                c16 = ag.policy.sample(batch(d.context), num_samples=16).detach().numpy()[0]
                arm16 = np.abs(c16[:, :, 2:9]).mean(axis=(1, 2))
                b, g = u.base_pose(), u.place_stand_pose()
                print(
                    f"t{step:4d} dxy {np.linalg.norm(b[:2] - g[:2]):.2f} "
                    f"dyaw {abs((b[2] - g[2] + np.pi) % (2 * np.pi) - np.pi):.2f} "
                    f"hold {int(u.is_holding())} arm0 {np.abs(d.chunk[:, 2:9]).mean():.3f} arm16 max {arm16.max():.3f} "
                    f"n>0.1 {(arm16 > 0.1).sum():2d} base0 {np.abs(d.chunk[:, :2]).mean():.3f} "
                    f"obj z {u.object_world()[2]:.2f}"
                )
        obs, r, term, trunc, info = env.step(np.asarray(act, np.float32))
        if bool(info["success"]):
            print("success at", step)
            break
    env.close()


if __name__ == "__main__":
    main()
