"""What makes the chain's place imprecise? The hand-over state, changed one factor at a time.

The demos release the object 0.3 cm (median) from the target, the policy 2.7 cm in Nav-Place and
8.3 cm at the end of Nav-Open-Pick-Nav-Place (``consensus_pick.py``). Two things the longest task's place meets differ from every place demo
(``SubPlaceEnv`` starts with the object snapped to the fingers and the drawer shut): the chain's
pick leaves the object 2-5 cm from the fingers, and the drawer it opened is still open, so
``drawer_opening`` and the handle keys read values no place demo had. This probe separates them.
It runs the policy's own sample (K = 1) on development episodes up to the first decision with the
object held within 0.6 m of the target (the hand-over to the place), saves the state there, and
from it runs the policy ``--repeats`` times (the same noise seeds in every arm: common random
numbers) in four arms, a 2 x 2 design:

* ``as-is``: the saved state;
* ``snap``: the object put back at the finger centre (``HomeEnv.hold_object``, as the place demos
  start);
* ``shut``: the drawer closed (``HomeEnv.set_drawer(0)``);
* ``snap+shut``: both.

Every arm restarts the policy's context from the state it runs from (one closed-gripper, zero-motion
step, then a fresh context), so the arms differ only in the factor changed. Each record keeps the
held object's offset from the fingers in the gripper frame, the drawer's opening, and per arm and
repeat the success and the release error. Privileged state is read for this diagnosis only.

    .venv/bin/python scripts/probes/critic/place_handover.py --out runs/handover --episodes 0 20 --stride 2 --offset 0
    .venv/bin/python scripts/probes/critic/place_handover.py --out runs/handover --summary

Needs the committed agent (``workbench restore --archive results/cpu/tables-cpu3-so-far --run-dir
runs/verify``). Episode j: training house j % 47, seed 200,000,000 + j (never the tables'). One
JSON an episode under ``--out``; a killed run resumes. Results: results/cpu/critic/README.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from workbench.action_spec import ACTION_DIM, GRIPPER_INDEX
from workbench.reporting.rates import mcnemar_exact
from workbench.runners.agent import ChunkAgent
from workbench.scenes.home_env import PLACE_TOLERANCE_XY
from workbench.scenes.make import make_env
from workbench.system.atomic import atomic_write_json

sys.path.insert(0, str(Path(__file__).parent))  # the sibling place_branches.py
from place_branches import (  # noqa: E402
    LAYOUTS,
    MAX_STEPS,
    NEAR_TARGET_XY,
    SEED_START,
    TASK,
    add_episode_arguments,
    load_policy_or_exit,
    pending_episodes,
)

ARMS = ("as-is", "snap", "shut", "snap+shut")


def grip_frame_offset(u) -> list[float]:
    """The held object's centre minus the finger centre, in the gripper link's frame (m)."""
    return [round(float(v), 4) for v in u.gripper_rotation().T @ (u.object_world() - u.finger_center())]


def hold_step(env):
    """One step that holds still with the gripper closed: the observation of a changed state."""
    action = np.zeros(ACTION_DIM, np.float32)
    action[GRIPPER_INDEX] = -1.0
    obs, *_ = env.step(action)
    return obs


def run_arm(env, policy, snap: dict, arm: str, steps: int, seed: int) -> dict:
    """From ``snap`` with ``arm``'s change, the policy's own samples until success or ``steps``."""
    u = env.unwrapped
    u.restore(snap)
    if "shut" in arm:
        u.set_drawer(0.0)
    if "snap" in arm:
        u.hold_object()
    obs = hold_step(env)
    agent = ChunkAgent(policy, None, selector="single", num_candidates=1, seed=seed)
    agent.reset(obs, seed=seed)
    release_xy = None
    for n in range(1, steps + 1):
        held = u.is_holding()
        obs, _, term, trunc, info = env.step(agent.act(obs))
        if release_xy is None and held and not u.is_holding():
            release_xy = round(float(u.object_to_target_xy()), 4)
        if bool(np.asarray(info["success"]).reshape(-1)[0]):
            return {"success": True, "steps": n, "release_xy": release_xy}
        if bool(term) or bool(trunc):
            break
    return {"success": False, "steps": n, "release_xy": release_xy}


def run_episode(env, policy, j: int, a) -> dict | None:
    t0 = time.time()
    u = env.unwrapped
    obs, _ = env.reset(seed=SEED_START + j, options={"layout_seed": j % LAYOUTS})
    agent = ChunkAgent(policy, None, selector="single", num_candidates=1, seed=j)
    agent.reset(obs, seed=j)
    snap, step = None, 0
    while step < MAX_STEPS:
        agent.observe(obs)
        if agent.actions_left == 0 and u.is_holding() and u.object_to_target_xy() < NEAR_TARGET_XY:
            snap = u.snapshot()
            break
        agent.decide_if_needed()
        obs, _, term, trunc, info = env.step(agent.pop_action())
        step += 1
        if bool(info["success"][0]) or bool(term) or bool(trunc):
            break
    rec = {"episode": j, "layout": j % LAYOUTS, "episode_seed": SEED_START + j, "handover_step": step}
    if snap is None:
        return {**rec, "reached": False, "wall_s": round(time.time() - t0, 1)}
    rec.update(
        reached=True,
        offset_grip=grip_frame_offset(u),
        drawer_opening=round(u.drawer_opening(), 4),
        arms={},
    )
    for arm in a.arms:
        rec["arms"][arm] = [run_arm(env, policy, snap, arm, a.follow, seed=j * 100 + r) for r in range(a.repeats)]
    rec["wall_s"] = round(time.time() - t0, 1)
    return rec


def summary(out: Path) -> None:
    recs = [json.loads(p.read_text()) for p in sorted(out.glob("ep*.json"))]
    reached = [r for r in recs if r["reached"]]
    if not reached:
        sys.exit(f"{out}: no episode reached the hand-over (run the probe first)")
    off = np.array([r["offset_grip"] for r in reached])
    print(f"{len(recs)} episodes, {len(reached)} reached the hand-over (held within {NEAR_TARGET_XY} m of the target)")
    print(
        f"in-hand offset (gripper frame, m): mean {np.round(off.mean(0), 4).tolist()}, std "
        f"{np.round(off.std(0), 4).tolist()}; drawer opening median {np.median([r['drawer_opening'] for r in reached]):.3f} m"
    )
    ok = {}
    arms = [arm for arm in ARMS if all(arm in r["arms"] for r in reached)]
    for arm in arms:
        runs = [x for r in reached for x in r["arms"][arm]]
        ok[arm] = np.array([[x["success"] for x in r["arms"][arm]] for r in reached])
        xy = np.array([x["release_xy"] for x in runs if x["release_xy"] is not None])
        q = np.percentile(xy, [10, 50, 90]) if len(xy) else [np.nan] * 3
        print(
            f"{arm:>10}: success {ok[arm].sum()}/{ok[arm].size}; {len(xy)} releases, error 10/50/90 % "
            f"{q[0] * 100:.1f} / {q[1] * 100:.1f} / {q[2] * 100:.1f} cm, "
            f"{(xy > PLACE_TOLERANCE_XY).mean() if len(xy) else np.nan:.2f} beyond {PLACE_TOLERANCE_XY} m"
        )
    for arm in arms[1:] if arms[:1] == ["as-is"] else []:
        b = int((ok[arm] & ~ok["as-is"]).sum())
        c = int((ok["as-is"] & ~ok[arm]).sum())
        print(
            f"{arm} against as-is (paired by episode and seed): {b} only {arm}, {c} only as-is, exact McNemar p {mcnemar_exact(b, c):.3f}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_episode_arguments(ap, "runs/handover")
    ap.add_argument("--repeats", type=int, default=3, help="runs an arm (noise seeds shared across arms)")
    ap.add_argument("--follow", type=int, default=800, help="steps an arm runs at most")
    ap.add_argument("--arms", nargs="+", choices=ARMS, default=list(ARMS), help="the arms run (default all four)")
    ap.add_argument("--summary", action="store_true", help="print the table from --out and exit")
    a = ap.parse_args()
    if a.summary:
        return summary(a.out)
    policy = load_policy_or_exit(a.run_dir)
    env = make_env(TASK, obs_mode="state_dict")
    for j, path in pending_episodes(a, a.out):
        rec = run_episode(env, policy, j, a)
        atomic_write_json(path, rec)
        arms = " ".join(f"{k} {sum(x['success'] for x in v)}" for k, v in rec.get("arms", {}).items())
        print(
            f"ep {j}: hand-over {'at step ' + str(rec['handover_step']) if rec['reached'] else 'not reached'}; {arms}; {rec['wall_s']} s",
            flush=True,
        )


if __name__ == "__main__":
    main()
