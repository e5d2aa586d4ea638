"""open_drawer eval episodes: hand-handle distance and arm speed when the executed gripper first closes.
With --targets, the line before each close gives the base-frame handle, object and tcp and the yaw off
the drawer axis instead of the yaw and pick_goal (results/skills/README.md, tenth run).

    .venv/bin/python scripts/probes/skills/first_close.py --run-dir runs/skills-hold --method single 2 3 9 11 [--targets]

Needs a run folder with the method's weights (``single``: ``<run>/policy``; ``ours``: and its
uncertainty critic), e.g. the committed agent after ``workbench restore --archive
results/cpu/tables-cpu3-so-far --run-dir runs/verify``. Episode j of the held-out open-drawer
starts: start seed 100,000,000 + j, layout j % --num-layouts (the skills runs' 46). Made
results/skills/superseded/eval-hold/first_close_ninth_run.txt, eval-hold/one-mode/first_close_base.txt
and eval-tenth/probes/close_targets_ninth_run.txt.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from workbench.action_spec import wrap_angle
from workbench.runners.actors import ActorOptions, build_actor
from workbench.scenes.experts.drawer import drawer_axis_yaw
from workbench.scenes.make import make_env


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, required=True, help="run folder with the method's weights")
    ap.add_argument("--method", default="single")
    ap.add_argument("starts", type=int, nargs="+", help="held-out episode indices j")
    ap.add_argument("--targets", action="store_true", help="print the base-frame handle, object and tcp at the close")
    ap.add_argument("--num-layouts", type=int, default=46)
    a = ap.parse_args()
    torch.set_num_threads(1)
    for j in a.starts:
        try:
            actor = build_actor(a.method, a.run_dir, "open_drawer", ActorOptions())
        except FileNotFoundError as exc:
            sys.exit(str(exc))
        env = make_env("open_drawer", layout_seed=j % a.num_layouts, obs_mode="state_dict")
        obs, info = env.reset(seed=100000000 + j, options={"layout_seed": j % a.num_layouts})
        actor.reset(env, obs, 0)
        u = env.unwrapped
        dists = []
        out = None
        for step in range(400):
            act = actor.act(env, obs)
            d = float(np.linalg.norm(obs["handle_rel_tcp"][0].numpy()))
            dists.append(d)
            if act[9] < 0 and out is None:
                yerr = float(wrap_angle(drawer_axis_yaw(env) - u.base_pose()[2]))
                if a.targets:
                    hp, op, tp = (obs[k][0].numpy() for k in ("handle_pos", "object_pos", "tcp_pos"))
                    print(
                        j,
                        "CLOSE handle %s object %s tcp %s yaw %.4f"
                        % (np.round(hp, 3).tolist(), np.round(op, 3).tolist(), np.round(tp, 3).tolist(), yerr),
                    )
                else:
                    print(
                        j, "yaw err %.4f rad, pick_goal %s" % (yerr, np.round(obs["pick_goal"][0].numpy(), 4).tolist())
                    )
                out = (step, d, min(dists), np.round(obs["handle_rel_tcp"][0].numpy(), 3).tolist(), u.holding_handle())
            obs, r, term, trunc, info = env.step(np.asarray(act, np.float32))
            if out is not None and step > out[0] + 3:
                out = out + (u.holding_handle(),)
                break
        if out is None:
            print(j, "no close in 400 steps, min dist %.3f" % min(dists))
            env.close()
            continue
        print(
            j,
            "first close step %d at %.3f m (min so far %.3f) rel %s held-before %s held-after %s"
            % (out[0], out[1], out[2], out[3], out[4], out[5] if len(out) > 5 else None),
            flush=True,
        )
        env.close()


if __name__ == "__main__":
    main()
