"""The depth-only camera shader pack against ManiSkill's "minimal" pack: cost and bits.

Three figures, measured in one run:

1. **First observation of a process**: a fresh Python process per pack (the cost is paid once per
   process) makes a home env and takes its first observation; prints the seconds of the env's
   construction and reset, which is where the first picture is taken.
2. **Per step**: both depth cameras rendered in one env of each pack, the mean over ``--steps``.
3. **Bits**: two envs of the same task, layout and episode seed, one per pack, driven by the same
   oracle expert actions (the expert reads the depth-only env); every step's ``head_depth`` and
   ``hand_depth`` compared exactly. Prints the number of differing pixels (0 is the claim of
   workbench/scenes/sensors.py).

    .venv/bin/python benchmarks/depth_shader.py --tasks place nav-pick-nav-place --steps 300
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

from workbench.system import environment

FIRST_OBS = """
import sys, time, json
from workbench.system import environment
environment.prepare()
from workbench.scenes.make import make_env
t = time.perf_counter()
env = make_env(sys.argv[1], depth_shader=sys.argv[2])
env.reset(seed=0)
print(json.dumps({"first_obs_s": time.perf_counter() - t}))
"""


def first_observation_s(task: str, shader: str) -> float:
    out = subprocess.run(
        [sys.executable, "-c", FIRST_OBS, task, shader], check=True, capture_output=True, text=True, timeout=600
    )
    return json.loads(out.stdout.strip().splitlines()[-1])["first_obs_s"]


def compare_bits(task: str, steps: int, seed: int) -> dict:
    """Differing depth pixels over an oracle-driven episode of ``task`` in the two packs, and each
    pack's mean render time of both cameras per step."""
    import torch

    from workbench.scenes.experts import OracleComposition, plan_for
    from workbench.scenes.make import make_env
    from workbench.scenes.sensors import render_depth
    from workbench.scenes.tasks import TASK_MODES

    envs = {s: make_env(task, depth_shader=s) for s in ("depth-only", "minimal")}
    obs = {s: e.reset(seed=seed)[0] for s, e in envs.items()}
    if task in TASK_MODES:
        expert = OracleComposition(plan_for(task), seed=seed)
    else:
        from workbench.scenes.experts import make_expert

        expert = make_expert(task, seed=seed)
    expert.reset(envs["depth-only"].unwrapped, seed=seed)
    differing, pixels, rendered, render_s = 0, 0, 0, {s: 0.0 for s in envs}
    for _ in range(steps):
        rendered += 1
        for s, e in envs.items():
            t = time.perf_counter()
            render_depth(e.unwrapped)
            render_s[s] += time.perf_counter() - t
        for key in ("head_depth", "hand_depth"):
            a, b = obs["depth-only"][key], obs["minimal"][key]
            differing += int((a != b).sum())
            pixels += a.numel()
        if expert.done or expert.failed:
            break
        action = torch.as_tensor(expert.act(envs["depth-only"].unwrapped))
        obs = {s: e.step(action)[0] for s, e in envs.items()}
    for e in envs.values():
        e.close()
    # per step rendered: an oracle episode may end before ``steps``
    return {
        "differing_pixels": differing,
        "pixels": pixels,
        "steps": rendered,
        **{f"render_ms_{s}": 1000 * v / rendered for s, v in render_s.items()},
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", nargs="+", default=["place", "nav-pick-nav-place"], help="tasks or sub-task modes")
    p.add_argument("--steps", type=int, default=300, help="oracle steps compared per task")
    p.add_argument("--seed", type=int, default=200_000_000, help="episode seed (a development seed)")
    p.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = p.parse_args()
    if args.steps < 1:
        raise SystemExit("--steps must be >= 1")
    environment.prepare()
    figures = {}
    for task in args.tasks:
        row = {f"first_obs_s_{s}": first_observation_s(task, s) for s in ("depth-only", "minimal")}
        row.update(compare_bits(task, args.steps, args.seed))
        figures[task] = row
        print(
            f"{task}: first observation {row['first_obs_s_depth-only']:.2f} s depth-only, "
            f"{row['first_obs_s_minimal']:.2f} s minimal; both cameras {row['render_ms_depth-only']:.1f} / "
            f"{row['render_ms_minimal']:.1f} ms a step ({row['steps']} steps); {row['differing_pixels']} of "
            f"{row['pixels']} depth pixels differ"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(figures, f, indent=1)


if __name__ == "__main__":
    main()
