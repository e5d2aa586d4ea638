"""Probe: train a run's uncertainty critic again without some state keys (the policy, its cached
candidates and the demos unchanged), into ``OUT/critic-uncertainty``. Used to test whether the
path features of the pick (frozen while the object is held, so they differ between the end of a
nav_to_place demo and the start of a place demo) keep the critic from stitching the modes.

    .venv/bin/python scripts/probes/critic/critic_without_keys.py --run-dir RUN --out OUT \
        --drop pick_goal pick_waypoint [--gamma 0.999 --iterations 5]

Needs RUN with its demos, policy and an uncertainty critic whose candidates are cached
(``RUN/critic-uncertainty/candidates``). OUT gets links to RUN's demos and policy and a copy of the
candidate cache; then ``hop_values.py --run-dir OUT`` reads the new critic (results/skills/README.md,
eleventh run: ``--run-dir runs/skills-pfdaxis --out runs/skills-critic-nopick``).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from dataclasses import replace
from pathlib import Path

from workbench.data.demos import find_trajectory, load_episodes
from workbench.models.critic_run import CriticOverrides, build_config
from workbench.models.policy import FlowMatchingPolicy
from workbench.models.train_critic import output_dir, train_critic


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, required=True, help="run with demos, policy and cached candidates")
    ap.add_argument("--out", type=Path, required=True, help="new run folder for the critic without the keys")
    ap.add_argument("--drop", nargs="+", required=True, help="state keys the new critic does not read")
    ap.add_argument("--gamma", type=float, default=0.99)
    ap.add_argument("--iterations", type=int, default=None)
    a = ap.parse_args()
    run, out = a.run_dir.resolve(), a.out
    cache = output_dir(run, "uncertainty") / "candidates"
    for need in (run / "demos", run / "policy", cache):
        if not need.exists():
            sys.exit(
                f"{need}: missing (needs a run with demos, a policy and an uncertainty critic's cached candidates)"
            )
    out.mkdir(parents=True, exist_ok=True)
    for name in ("demos", "policy"):
        if not (out / name).exists():
            os.symlink(run / name, out / name)
    out_cache = output_dir(out, "uncertainty") / "candidates"
    if not out_cache.exists():
        shutil.copytree(cache, out_cache)
    policy = FlowMatchingPolicy.from_checkpoint(run / "policy", "cpu")
    config = build_config(
        "cpu",
        policy.config,
        "uncertainty",
        CriticOverrides(gamma=a.gamma, iterations=a.iterations, resample_candidates=False),
    )
    missing = [k for k in a.drop if k not in config.state_keys]
    if missing:
        sys.exit(f"--drop: {missing} not among the critic's state keys {config.state_keys}")
    config = replace(
        config,
        state_keys=tuple(k for k in config.state_keys if k not in a.drop),
        extra={
            **config.extra,
            "policy": str(run / "policy"),
            "policy_step": int(policy.checkpoint_step),
            "dropped_keys": list(a.drop),
        },
    )
    episodes = load_episodes(find_trajectory(out))
    train_critic(episodes, policy, config, output_dir(out, "uncertainty"), progress=False)
    print(f"critic without {a.drop}: {output_dir(out, 'uncertainty')}")


if __name__ == "__main__":
    main()
