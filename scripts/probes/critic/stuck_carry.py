"""Is there a driving chunk among the K samples where a policy holds the object and never leaves?

A policy trained by the committed recipe with another seed (``train-policy --seed 1``, ``runs/retrain1``
on the committed demos) fails most of the longest task's development episodes "holding the object at the step limit": after the pick from
the drawer it tucks the arm and its base never drives to the place. If some of the K = 16 samples
at those decisions drove the base, the critic's pick could leave the state (the paper's case: the
samples differ in behaviour); if none does, no pick among them can. The probe replays development
episodes with the eval's own draw (agent seed 0, so it reaches the eval's state) and, at the decisions after
``--from-step`` with the object held, samples 16 chunks from the run's policy and from a second one
(``--other-run-dir``, e.g. the committed policy) at the same context and counts those whose mean
base command exceeds ``--drive`` (normalised units of the action space, as executed). With
``--switch-step`` the other policy takes over the executing agent at that step (same state, same
context), so the episode's end says whether that policy can leave the state itself; with
``--switch-when-stuck N`` it takes over once the object has been held N steps with the base within
5 cm of where it stood N steps before, more than 1 m from the place stand (the stuck carry), and
the line ``stuck at ...`` gives the arm's distance from the tuck there and how long the new policy
took to drive 0.5 m. ``--out`` keeps one JSON an episode (``--summary`` over them).

    .venv/bin/python scripts/probes/critic/stuck_carry.py --run-dir runs/retrain1 --other-run-dir runs/verify --episodes 0 30 --switch-when-stuck 300 --out runs/stuck --every 100000
    .venv/bin/python scripts/probes/critic/stuck_carry.py --out runs/stuck --summary
    .venv/bin/python scripts/probes/critic/stuck_carry.py --run-dir runs/retrain1 --other-run-dir runs/verify --episodes 2 3

(the first with ``--stride 2 --offset 0|1`` in two processes; the last prints the samples' base commands
at episodes 2 and 3).

Needs two run folders with policies (``workbench restore --archive results/cpu/tables-cpu3-so-far
--run-dir runs/verify`` for the committed one). Episode j: training house j % 47, seed 200,000,000 + j
(the development block, never the tables'). Results: results/cpu/critic/README.md ("The training
seed").
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import deque
from pathlib import Path

import numpy as np
import torch

from workbench.runners.actors import ActorOptions, build_actor, load_policy
from workbench.scenes.home_env import ARM_TUCKED
from workbench.scenes.make import make_env
from workbench.system.atomic import atomic_write_json

sys.path.insert(0, str(Path(__file__).parent))  # the sibling place_branches.py
from place_branches import LAYOUTS, MAX_STEPS, SEED_START, TASK  # noqa: E402

STILL_M, FAR_M, DRIVEN_M = 0.05, 1.0, 0.5  # m: a base at rest, far from the place stand, driving again


def run_episode(a, env, actor, own, other, j: int) -> dict:
    """Episode j with ``actor`` deciding by ``own`` until the switch, by ``other`` after it."""
    obs, _ = env.reset(seed=SEED_START + j, options={"layout_seed": j % LAYOUTS})
    actor.reset(env, obs, 0)  # the eval's draw: workbench eval seeds every episode's agent with its seed 0
    u, agent = env.unwrapped, actor.agent
    agent.policy = own  # the last episode may have ended after a switch
    generator = torch.Generator().manual_seed(0)
    window = (a.switch_when_stuck or 1) + 1  # base positions: now and N steps before
    last, base_xy, held_steps = None, deque(maxlen=window), 0
    rec = {"episode": j, "switch_step": None, "arm_to_tuck": None, "steps_to_drive": None}
    switch_xy = None

    def to_stand() -> float:
        return float(np.linalg.norm(u.base_pose()[:2] - u.place_stand_pose()[:2]))

    for step in range(a.max_steps):
        xy = np.asarray(u.base_pose()[:2], float)
        base_xy.append(xy)
        held_steps = held_steps + 1 if u.is_holding() else 0
        stuck = (
            a.switch_when_stuck
            and rec["switch_step"] is None
            and held_steps >= window
            and np.linalg.norm(xy - base_xy[0]) < STILL_M
            and to_stand() > FAR_M
        )
        if step == a.switch_step or stuck:
            agent.policy = other  # the same context buffer and queue: only who decides next changes
            rec.update(switch_step=step, arm_to_tuck=round(u.arm_error(ARM_TUCKED), 4), stand_m=round(to_stand(), 3))
            switch_xy = xy
            print(f"stuck at step {step}: {a.other_run_dir} decides from here, {rec}", flush=True)
        if switch_xy is not None and rec["steps_to_drive"] is None and np.linalg.norm(xy - switch_xy) > DRIVEN_M:
            rec["steps_to_drive"] = step - rec["switch_step"]
        action = actor.act(env, obs)
        d = agent.last_decision
        if d is not last:
            last = d
            if step >= a.from_step and step % a.every < agent.execute_horizon and u.is_holding():
                ctx = {k: torch.as_tensor(v, dtype=torch.float32).unsqueeze(0) for k, v in d.context.items()}
                for name, policy in ((str(a.run_dir), own), (str(a.other_run_dir), other)):
                    chunks = policy.sample(ctx, num_samples=16, generator=generator).detach().numpy()[0]
                    base = np.abs(chunks[:, :, :2]).mean(axis=(1, 2))
                    print(
                        f"step {step} {name}: {(base > a.drive).sum():2d}/16 drive, mean |base| median "
                        f"{np.median(base):.3f} max {base.max():.3f}; executed {np.abs(d.chunk[:, :2]).mean():.3f}; "
                        f"base {to_stand():.2f} m from the place stand",
                        flush=True,
                    )
        obs, _, term, trunc, info = env.step(np.asarray(action, np.float32))
        if bool(info["success"][0]) or bool(term) or bool(trunc):
            break
    rec.update(success=bool(info["success"][0]), steps=step + 1, holding=bool(u.is_holding()), end_stand_m=to_stand())
    return rec


def summary(out: Path) -> None:
    recs = [json.loads(p.read_text()) for p in sorted(out.glob("ep*.json"))]
    if not recs:
        sys.exit(f"{out}: no ep*.json (run the probe first)")
    switched = [r for r in recs if r["switch_step"] is not None]
    print(f"{len(recs)} episodes, {sum(r['success'] for r in recs)} successes; {len(switched)} stuck and switched:")
    print(f"  of them {sum(r['success'] for r in switched)} succeeded after the switch")
    drive = [r["steps_to_drive"] for r in switched if r["steps_to_drive"] is not None]
    print(f"  {len(drive)} drove {DRIVEN_M} m, after {np.percentile(drive, [10, 50, 90]) if drive else '-'} steps")
    arm = [r["arm_to_tuck"] for r in switched]
    print(f"  arm to the tuck at the switch 10/50/90 %: {np.percentile(arm, [10, 50, 90]) if arm else '-'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-dir", type=Path, default=Path("runs/retrain1"), help="the policy that gets stuck")
    ap.add_argument("--other-run-dir", type=Path, default=Path("runs/verify"), help="a second policy")
    ap.add_argument("--episodes", type=int, nargs=2, default=(2, 3), metavar=("FIRST", "END"))
    ap.add_argument("--stride", type=int, default=1, help="every N-th episode (with --offset: parallel runs)")
    ap.add_argument("--offset", type=int, default=0)
    ap.add_argument("--from-step", type=int, default=1150, help="first step whose decisions are sampled")
    ap.add_argument("--every", type=int, default=80, help="sample at the first decision of every N steps")
    ap.add_argument("--drive", type=float, default=0.1, help="mean |base command| of a driving chunk")
    ap.add_argument("--max-steps", type=int, default=MAX_STEPS)
    ap.add_argument("--switch-step", type=int, default=None, help="the other policy executes from this step on")
    ap.add_argument("--switch-when-stuck", type=int, default=None, help="... or once stuck this many steps")
    ap.add_argument("--out", type=Path, default=None, help="one JSON an episode (a rerun skips those done)")
    ap.add_argument("--summary", action="store_true", help="print the summary of --out and exit")
    a = ap.parse_args()
    if a.summary:
        return summary(a.out or Path("runs/stuck"))
    torch.set_num_threads(1)
    try:
        actor = build_actor("single", a.run_dir, TASK, ActorOptions(num_candidates=1))
        other = load_policy(a.other_run_dir, "cpu")
    except FileNotFoundError as exc:
        sys.exit(str(exc))
    own = actor.agent.policy
    env = make_env(TASK, obs_mode="state_dict")  # each reset loads its episode's house (layout_seed)
    for j in range(a.episodes[0] + a.offset, a.episodes[1], a.stride):
        path = None if a.out is None else a.out / f"ep{j:04d}.json"
        if path is not None and path.exists():
            continue
        rec = run_episode(a, env, actor, own, other, j)
        print(json.dumps(rec), flush=True)
        if path is not None:
            atomic_write_json(path, rec)
    env.close()


if __name__ == "__main__":
    main()
