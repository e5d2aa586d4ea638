"""Probe: train the run's uncertainty critic again without some state keys (the policy, its cached
candidates and the demos unchanged), into ``OUT/critic-uncertainty``. Used to test whether the
path features of the pick (frozen while the object is held, so they differ between the end of a
nav_to_place demo and the start of a place demo) keep the critic from stitching the modes.

    .venv/bin/python results/skills/eval-eleventh/probes/critic_without_keys.py RUN OUT --drop pick_goal pick_waypoint \
        [--gamma 0.999 --iterations 5]

OUT gets links to RUN's demos and policy and a copy of RUN's candidate cache.
"""
import argparse
import os
import shutil
from dataclasses import replace
from pathlib import Path

from workbench.models.critic_run import CriticOverrides, build_config
from workbench.data.demos import find_trajectory, load_episodes
from workbench.models.policy import FlowMatchingPolicy
from workbench.models.train_critic import output_dir, train_critic

ap = argparse.ArgumentParser()
ap.add_argument("run")
ap.add_argument("out")
ap.add_argument("--drop", nargs="+", required=True)
ap.add_argument("--gamma", type=float, default=0.99)
ap.add_argument("--iterations", type=int, default=None)
a = ap.parse_args()
run, out = Path(a.run).resolve(), Path(a.out)
out.mkdir(parents=True, exist_ok=True)
for name in ("demos", "policy"):
    if not (out / name).exists():
        os.symlink(run / name, out / name)
cache = output_dir(out, "uncertainty") / "candidates"
if not cache.exists():
    shutil.copytree(output_dir(run, "uncertainty") / "candidates", cache)
policy = FlowMatchingPolicy.from_checkpoint(run / "policy", "cpu")
config = build_config("cpu", policy.config, "uncertainty",
                      CriticOverrides(gamma=a.gamma, iterations=a.iterations, resample_candidates=False))
missing = [k for k in a.drop if k not in config.state_keys]
if missing:
    raise SystemExit(f"--drop: {missing} not among the critic's state keys {config.state_keys}")
config = replace(config, state_keys=tuple(k for k in config.state_keys if k not in a.drop),
                 extra={**config.extra, "policy": str(run / "policy"), "policy_step": int(policy.checkpoint_step),
                        "dropped_keys": list(a.drop)})
episodes = load_episodes(find_trajectory(out))
train_critic(episodes, policy, config, output_dir(out, "uncertainty"), progress=False)
print(f"critic without {a.drop}: {output_dir(out, 'uncertainty')}")
