"""How far from the hand is the object held after each kind of grasp?

Runs the scripted expert of ``pick`` and of ``pick_from_drawer`` from N seeded sub-task starts to
success and reads the held object's offset from the tool centre point (``object_rel_tcp``, robot
frame) in the first observation after the grasp closes; ``place`` and ``nav_to_place`` starts
(which snap the object into the hand) read it at reset. A place policy trained on the snapped
starts meets whatever offset the grasp left.

    .venv/bin/python scripts/probes/tables/hold_offset.py --n 10

Needs no run folder (the scripted experts only), so it runs from a fresh checkout. Quoted in
results/cpu/probes-tables/README.md.
"""

from __future__ import annotations

import argparse

import numpy as np

from workbench.scenes.experts import make_expert
from workbench.scenes.make import make_env


def offsets(mode: str, n: int) -> np.ndarray:
    env, out = make_env(mode, obs_mode="state_dict"), []
    for seed in range(n):
        obs, _ = env.reset(seed=seed)
        u = env.unwrapped
        if mode in ("place", "nav_to_place"):
            out.append(np.asarray(obs["object_rel_tcp"]).reshape(-1)[:3])
            continue
        expert = make_expert(mode)
        expert.reset(env, seed=seed)
        for _ in range(1200):
            obs, *_ = env.step(expert.act(env))
            if u.is_holding():
                out.append(np.asarray(obs["object_rel_tcp"]).reshape(-1)[:3])
                break
    env.close()
    return np.array(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=10, help="seeded sub-task starts per mode")
    n = ap.parse_args().n
    for mode in ("place", "pick", "pick_from_drawer"):
        o = offsets(mode, n)
        norm = np.linalg.norm(o, axis=1) * 100
        print(
            f"{mode:17s} held {len(o)}/{n}  |offset| cm: mean {norm.mean():.1f} min {norm.min():.1f} max {norm.max():.1f}"
            f"  mean offset (x, y, z) cm {np.round(o.mean(0) * 100, 1)}"
        )


if __name__ == "__main__":
    main()
