"""Can a pick among the K candidates at the grasp hand the place a better grasp? Branches from the grasp.

The longest task's place succeeds more often from its hand-over when the held object sits at the
finger centre, as in every place demo (``place_handover.py``: 73/81 snapped against 67/81 as the
chain's pick left it, 2.0 / 0.0 / -0.3 cm off in the gripper frame). The magic grasp attaches the
object rigidly where the fingers are at the first closed-gripper step within 6 cm of it, so that
offset is decided at the grasp and carried unchanged to the release. If the K = 16 samples at the
grasp decisions differed in where they close, a pick among them could hand the place a centred
grasp; if the offset is the policy's and not the candidate's, no pick can.

The probe runs the policy's own sample (K = 16 drawn, candidate 0 executed) on development episodes
of Nav-Open-Pick-Nav-Place up to the first grasp of the object (the pick from the drawer), keeping
the state at the last ``--last`` decisions before it with the fingers within 0.25 m of the object.
From each it runs every candidate, then the policy's own samples, ``--repeats`` times with other
noise seeds (the same for every candidate: common random numbers), until the object is held or
``--follow`` steps ran, and records the held object's offset from the finger centre in the gripper
frame. Privileged state (object, fingers) is read for this diagnosis only.

With ``--closed-loop`` it runs whole episodes instead, in up to three arms with the same agent seed:
the policy's own sample throughout (``own``); and at every decision before the first grasp with the
fingers within 8 cm of the object, every candidate branched to its grasp and the one whose grasp
lands nearest the finger centre executed (``nearest``: the most a pick at the grasp could give,
with an oracle no critic has), or the one whose grasp lands farthest (``farthest``: the dose the
other way). Whether the task then succeeds says whether the grasp a pick chooses matters to it.

    .venv/bin/python scripts/probes/critic/grasp_branches.py --out runs/grasp --episodes 0 30 --stride 2 --offset 0   # and --offset 1
    .venv/bin/python scripts/probes/critic/grasp_branches.py --out runs/grasp --closed-loop --episodes 0 50 --stride 2 --offset 0   # and 1
    .venv/bin/python scripts/probes/critic/grasp_branches.py --out runs/grasp --summary

Needs the committed agent (``workbench restore --archive results/cpu/tables-cpu3-so-far --run-dir
runs/verify``). Episode j: training house j % 47, seed 200,000,000 + j (never the tables'). One
JSON an episode under ``--out`` (``ep*.json``, ``cl*.json``); a killed run resumes (the closed
loop by arm). Results: results/cpu/critic/README.md ("A pick at the grasp chooses the offset, and
the task follows it").
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import deque
from dataclasses import replace
from pathlib import Path

import numpy as np

from workbench.reporting.rates import mcnemar_exact
from workbench.runners.agent import ChunkAgent
from workbench.scenes.home_env import PLACE_TOLERANCE_XY
from workbench.scenes.make import make_env
from workbench.system.atomic import atomic_write_json

sys.path.insert(0, str(Path(__file__).parent))  # the sibling probes
from place_branches import (  # noqa: E402
    LAYOUTS,
    MAX_STEPS,
    SEED_START,
    TASK,
    add_episode_arguments,
    load_policy_or_exit,
    pending_episodes,
    snapshot,
)
from place_handover import grip_frame_offset  # noqa: E402

NEAR_OBJECT = 0.25  # m between the finger centre and the object: decisions kept for branching
#: m: the closed loop's picks, where a chunk can close the gripper on the object (the magic grasp
#: attaches within 6 cm; the branches found the own sample's last three decisions at 1.4-11 cm)
GRASP_REACH = 0.08


def fingers_to_object(u) -> float:
    return float(np.linalg.norm(u.finger_center() - u.object_world()))


def follow_to_grasp(env, policy, snap: dict, chunk: np.ndarray, steps: int, k: int, seed: int) -> dict:
    """``chunk`` from ``snap``, then the policy's own samples (candidate 0 of ``k``), until the
    object is held or ``steps`` steps ran: the grasp's step and offset (None if none)."""
    u = env.unwrapped
    u.restore(snap["env"])
    agent = ChunkAgent(policy, None, selector="single", num_candidates=k, seed=seed)
    agent.start_from(snap["frames"], chunk)
    for n in range(1, steps + 1):
        obs, _, term, trunc, _ = env.step(agent.pop_action())
        agent.observe(obs)
        if u.is_holding():
            return {"steps": n, "offset": grip_frame_offset(u)}
        if bool(term) or bool(trunc):
            break
    return {"steps": n, "offset": None}


def offset_norm(outcome: dict) -> float:
    """The norm (m) of a :func:`follow_to_grasp` outcome's grasp offset, NaN where it did not grasp."""
    return np.nan if outcome["offset"] is None else float(np.linalg.norm(outcome["offset"]))


def run_episode(env, policy, j: int, a) -> dict:
    t0 = time.time()
    u = env.unwrapped
    obs, _ = env.reset(seed=SEED_START + j, options={"layout_seed": j % LAYOUTS})
    agent = ChunkAgent(policy, None, selector="single", num_candidates=a.k, seed=j)
    agent.reset(obs, seed=j)
    saved: deque = deque(maxlen=a.last)
    steps, grasp = 0, None
    while steps < MAX_STEPS:
        agent.observe(obs)
        if agent.actions_left == 0:
            distance = fingers_to_object(u)
            near = not u.is_holding() and not u.holding_handle() and distance < NEAR_OBJECT
            snap = {**snapshot(env, agent), "step": steps, "distance": distance} if near else None
            d = agent.decide_if_needed()
            if snap is not None:
                saved.append({**snap, "decision": d})
        obs, _, term, trunc, _ = env.step(agent.pop_action())
        steps += 1
        if u.is_holding():
            grasp = {"step": steps, "offset": grip_frame_offset(u)}
            break
        if bool(term) or bool(trunc):
            break
    record = {
        "episode": j,
        "layout": j % LAYOUTS,
        "episode_seed": SEED_START + j,
        "grasp": grasp,
        "branches": [],
    }
    # only decisions whose chunk, or a later one, the main episode grasped from (the grasping one last)
    if grasp is not None and saved and saved[-1]["step"] >= grasp["step"] - agent.execute_horizon:
        for snap in saved:
            d = snap["decision"]
            outcomes = [
                [
                    follow_to_grasp(
                        env, policy, snap, d.candidates[c][: agent.execute_horizon], a.follow, a.k, seed=1_000 * j + r
                    )
                    for r in range(a.repeats)
                ]
                for c in range(len(d.candidates))
            ]
            record["branches"].append(
                {"step": snap["step"], "distance": round(snap["distance"], 4), "outcomes": outcomes}
            )
    record["wall_s"] = round(time.time() - t0, 1)
    return record


#: The closed loop's arms: the policy's own sample throughout; at the grasp decisions the candidate
#: whose grasp lands nearest the finger centre; the one whose grasp lands farthest from it.
CLOSED_LOOP_ARMS = ("own", "nearest", "farthest")
#: cm: the summary's bins of the grasp offset's norm (the own grasps' median is ~3 cm)
OFFSET_BINS_CM = (0, 2, 3, 4, 5, 100)


def run_closed_loop(env, policy, j: int, a, arm: str) -> dict:
    """One whole episode, the policy's own sample (candidate 0 of K) at every decision except, in
    the arms ``nearest`` and ``farthest``, those before the first grasp with the fingers within
    ``GRASP_REACH`` of the object: there every candidate is branched to its grasp (one
    continuation), and the one whose grasp lands nearest to (farthest from) the finger centre is
    executed from the restored state. A pick by privileged state that no critic has: ``nearest``
    is the most a pick at the grasp could give the place, ``farthest`` the dose the other way."""
    u = env.unwrapped
    obs, _ = env.reset(seed=SEED_START + j, options={"layout_seed": j % LAYOUTS})
    agent = ChunkAgent(policy, None, selector="single", num_candidates=a.k, seed=j)
    agent.reset(obs, seed=j)
    horizon = agent.execute_horizon
    steps, success, grasp, release_xy, picks = 0, False, None, None, []
    while steps < MAX_STEPS:
        agent.observe(obs)
        if agent.actions_left == 0:
            near = arm != "own" and grasp is None and not u.is_holding() and not u.holding_handle()
            near = near and fingers_to_object(u) < GRASP_REACH
            snap = snapshot(env, agent) if near else None
            d = agent.decide_if_needed()
            if snap is not None:
                norms = np.array(
                    [
                        offset_norm(follow_to_grasp(env, policy, snap, c[:horizon], a.follow, a.k, seed=1_000 * j))
                        for c in d.candidates
                    ]
                )
                finite = np.isfinite(norms)
                nearest_or_farthest = np.nanargmin if arm == "nearest" else np.nanargmax
                chosen = int(nearest_or_farthest(norms)) if finite.any() else 0
                u.restore(snap["env"])
                agent.queue(replace(d, chosen=chosen), replaces_last=True)
                picks.append(
                    {
                        "step": steps,
                        "chosen": chosen,
                        "norms": [round(x, 4) if f else None for x, f in zip(norms, finite)],
                    }
                )
        held_before = u.is_holding()
        obs, _, term, trunc, info = env.step(agent.pop_action())
        steps += 1
        if grasp is None and u.is_holding():
            grasp = {"step": steps, "offset": grip_frame_offset(u)}
        if release_xy is None and held_before and not u.is_holding():
            release_xy = round(float(u.object_to_target_xy()), 4)
        success = bool(np.asarray(info["success"]).reshape(-1)[0])
        if success or bool(term) or bool(trunc):
            break
    return {"success": success, "steps": steps, "grasp": grasp, "release_xy": release_xy, "picks": picks}


def summary_closed_loop(out: Path) -> None:
    recs = [json.loads(p.read_text()) for p in sorted(out.glob("cl*.json"))]
    if not recs:
        return
    print(f"\nclosed loop ({len(recs)} episodes; every arm the same agent seed):")
    for arm in CLOSED_LOOP_ARMS:
        rs = [r[arm] for r in recs if arm in r]
        if not rs:
            continue
        norm = [np.linalg.norm(r["grasp"]["offset"]) * 100 for r in rs if r["grasp"]]
        xy = np.array([r["release_xy"] for r in rs if r["release_xy"] is not None]) * 100
        q = np.percentile(xy, [10, 50, 90]) if len(xy) else [np.nan] * 3
        overrides = sum(p["chosen"] != 0 for r in rs for p in r["picks"])
        print(
            f"  {arm:>8}: success {sum(r['success'] for r in rs)}/{len(rs)}; grasp offset median "
            f"{np.median(norm):.1f} cm ({len(norm)} grasps); first release from the target 10/50/90 % "
            f"{q[0]:.1f} / {q[1]:.1f} / {q[2]:.1f} cm; {overrides} of {sum(len(r['picks']) for r in rs)} picks "
            f"overrode the own sample"
        )
        fails = [r for r in rs if not r["success"]]
        never = sum(r["grasp"] is None for r in fails)
        away = sum(
            r["grasp"] is not None and r["release_xy"] is not None and r["release_xy"] > PLACE_TOLERANCE_XY
            for r in fails
        )
        print(
            f"            failures: never grasped {never}, first release beyond {PLACE_TOLERANCE_XY} m {away}, "
            f"other (released near, or held, at the step limit) {len(fails) - never - away}"
        )
    # the dose: success by where the grasp left the object, over every arm's episodes
    graded = [
        (np.linalg.norm(r[arm]["grasp"]["offset"]), r[arm]["success"])
        for r in recs
        for arm in r
        if arm in CLOSED_LOOP_ARMS and r[arm]["grasp"]
    ]
    if graded:
        norms, ok = np.array(graded).T
        cells = []
        for lo, hi in zip(OFFSET_BINS_CM[:-1], OFFSET_BINS_CM[1:]):
            inside = (norms * 100 >= lo) & (norms * 100 < hi)
            span = f">= {lo:g}" if hi == OFFSET_BINS_CM[-1] else f"{lo:g}-{hi:g}"
            cells.append(f"{span} cm {int(ok[inside].sum())}/{int(inside.sum())}")
        print(f"  success by grasp offset, every arm: {'; '.join(cells)}")
    for arm, base in (("nearest", "own"), ("farthest", "own"), ("nearest", "farthest")):
        both = [r for r in recs if arm in r and base in r]
        if both:
            b = sum(r[arm]["success"] and not r[base]["success"] for r in both)
            c = sum(r[base]["success"] and not r[arm]["success"] for r in both)
            print(
                f"  {arm} against {base}, {len(both)} paired episodes: {b} only {arm}, {c} only {base}, "
                f"exact McNemar p {mcnemar_exact(b, c):.3f}"
            )


def offset_norms(branch: dict) -> np.ndarray:
    """(K, R) norm of each branch's grasp offset (m), NaN where it did not grasp."""
    return np.array([[offset_norm(o) for o in runs] for runs in branch["outcomes"]])


def summary(out: Path) -> None:
    recs = [json.loads(p.read_text()) for p in sorted(out.glob("ep*.json"))]
    if not recs and not any(out.glob("cl*.json")):
        sys.exit(f"{out}: no ep*.json or cl*.json (run the probe first)")
    summary_closed_loop(out)
    grasped = [r for r in recs if r["grasp"] is not None]
    own = np.array([r["grasp"]["offset"] for r in grasped])
    print(f"{len(recs)} episodes, {len(grasped)} grasped the object (the policy's own sample)")
    if len(own):
        print(
            f"  their grasp offset (gripper frame, cm): mean {np.round(own.mean(0) * 100, 1).tolist()}, std "
            f"{np.round(own.std(0) * 100, 1).tolist()}; norm median {np.median(np.linalg.norm(own, axis=1)) * 100:.1f} cm"
        )
    rows = []
    for r in recs:
        for i, b in enumerate(r["branches"]):
            norm = offset_norms(b)
            rows.append((r["episode"], i - len(r["branches"]) + 1, b["distance"], norm))
    if not rows:
        return
    print("episode  decision(0=grasping)  fingers-object(m)  grasped  own(cm)  K-median  K-min  K-max  ICC")
    own_cv, best_cv, med_cv, iccs, rates = [], [], [], [], []
    for e, i, dist, norm in rows:
        rate = np.mean(~np.isnan(norm))
        rates.append(rate)
        cand = np.array([np.mean(x[np.isfinite(x)]) if np.isfinite(x).any() else np.nan for x in norm])
        full = np.isfinite(norm).all(axis=1)
        icc = np.nan
        if full.sum() >= 3 and norm.shape[1] >= 2:
            x = norm[full]
            within = x.var(axis=1, ddof=1).mean()
            between = x.mean(axis=1).var(ddof=1)
            # the share of the offset's variance that the candidate explains (one-way ICC)
            icc = max(0.0, between - within / x.shape[1]) / max(between - within / x.shape[1] + within, 1e-12)
            iccs.append(icc)
            # best of K chosen on the first continuation, scored on the second: headroom a perfect
            # ranker could earn if the candidate decided the offset
            best_cv.append(x[np.argmin(x[:, 0]), 1])
            med_cv.append(np.median(x[:, 1]))
            if full[0]:
                own_cv.append(norm[0, 1])
        print(
            f"{e:7d}  {i:20d}  {dist:17.3f}  {rate:7.2f}  {norm[0, 0] * 100 if np.isfinite(norm[0, 0]) else np.nan:7.1f}  "
            f"{np.nanmedian(cand) * 100:8.1f}  {np.nanmin(cand) * 100:5.1f}  {np.nanmax(cand) * 100:5.1f}  "
            f"{'' if np.isnan(icc) else f'{icc:.2f}'}"
        )
    print(f"{len(rows)} decisions branched; grasp rate over their branches {np.mean(rates):.2f}")
    if iccs:
        print(
            f"share of the grasp offset's variance the candidate explains (ICC, {len(iccs)} decisions): "
            f"median {np.median(iccs):.2f}, mean {np.mean(iccs):.2f}"
        )
        print(
            f"offset norm on the second continuation (cm): own sample {np.mean(own_cv) * 100:.2f}, median of K "
            f"{np.mean(med_cv) * 100:.2f}, the candidate best on the first continuation {np.mean(best_cv) * 100:.2f}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_episode_arguments(ap, "runs/grasp")
    ap.add_argument("--last", type=int, default=3, help="decisions branched, up to the grasping one")
    ap.add_argument("--follow", type=int, default=120, help="steps a branch runs at most")
    ap.add_argument("--repeats", type=int, default=2, help="continuations a candidate (other noise seeds)")
    ap.add_argument(
        "--closed-loop",
        action="store_true",
        help="whole episodes in --arms: the own sample, the grasp nearest / farthest from the finger centre (cl*.json)",
    )
    ap.add_argument("--arms", nargs="+", choices=CLOSED_LOOP_ARMS, default=list(CLOSED_LOOP_ARMS))
    ap.add_argument("--summary", action="store_true", help="print the table from --out and exit")
    a = ap.parse_args()
    if a.summary:
        return summary(a.out)
    policy = load_policy_or_exit(a.run_dir)
    env = make_env(TASK, obs_mode="state_dict")
    a.out.mkdir(parents=True, exist_ok=True)
    if a.closed_loop:
        for j in range(a.episodes[0] + a.offset, a.episodes[1], a.stride):
            path = a.out / f"cl{j:04d}.json"
            rec = json.loads(path.read_text()) if path.exists() else {"episode": j, "layout": j % LAYOUTS}
            for arm in (arm for arm in a.arms if arm not in rec):  # a killed run resumes by arm
                t0 = time.time()
                rec[arm] = {**run_closed_loop(env, policy, j, a, arm), "wall_s": round(time.time() - t0, 1)}
                atomic_write_json(path, rec)
                print(
                    f"ep {j} {arm}: {'ok' if rec[arm]['success'] else 'FAIL'} ({len(rec[arm]['picks'])} picks), "
                    f"{rec[arm]['wall_s']} s",
                    flush=True,
                )
        return
    for j, path in pending_episodes(a, a.out):
        rec = run_episode(env, policy, j, a)
        atomic_write_json(path, rec)
        g = rec["grasp"]
        print(
            f"ep {j}: grasp {'at step ' + str(g['step']) + ' offset ' + str(g['offset']) if g else 'none'}, "
            f"{len(rec['branches'])} decisions branched, {rec['wall_s']} s",
            flush=True,
        )


if __name__ == "__main__":
    main()
