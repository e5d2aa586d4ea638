"""Can a pick among the K candidates change the place? Branches from saved release decisions.

Runs the policy's own sample (K = 16 drawn, candidate 0 executed) on development episodes of
Nav-Open-Pick-Nav-Place, saves the state at every decision while the object is held within 0.6 m
of the target, and for the last ``--last`` of them up to the release restores the state and runs
each candidate, then the policy's own samples, ``--repeats`` times with other noise seeds (the
same for every candidate), up to ``--follow`` steps; it records each branch's success and
release error, and the committed critic's Q of every candidate. Privileged state (object,
target) is read for this diagnosis only.

    .venv/bin/python scripts/probes/critic/place_branches.py --run-dir runs/verify --out runs/branches --episodes 0 20
    .venv/bin/python scripts/probes/critic/place_branches.py --out runs/branches --summary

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
import torch

from workbench.runners.actors import load_critic, load_policy
from workbench.runners.agent import ChunkAgent
from workbench.runners.branches import follow as branch_follow
from workbench.runners.branches import opens_gripper
from workbench.scenes.make import make_env
from workbench.system.atomic import atomic_write_json
from workbench.vocabulary import DEV_EPISODE_SEED_START

TASK, MAX_STEPS, LAYOUTS, SEED_START = "nav-open-pick-nav-place", 2700, 47, DEV_EPISODE_SEED_START
NEAR_TARGET_XY = 0.6  # m: decisions closer than this (object held) are saved for branching


def snapshot(env, agent: ChunkAgent) -> dict:
    """The env's state (:meth:`HomeEnv.snapshot`) and the agent's context frames."""
    return {"env": env.unwrapped.snapshot(), "frames": agent.context_frames()}


def follow(env, policy, snap: dict, chunk: np.ndarray, steps: int, k: int, seed: int) -> dict:
    """``chunk`` from ``snap``, then the policy's own samples (candidate 0 of ``k`` a decision,
    noise seeded by ``seed``): :func:`workbench.runners.branches.follow`, as a record."""
    success, n, released = branch_follow(env, policy, snap["env"], snap["frames"], chunk, steps, seed, k)
    return {"success": success, "steps": n, "release_xy": None if np.isnan(released) else released}


def run_episode(env, policy, critic, j: int, a) -> dict:
    t0 = time.time()
    u = env.unwrapped
    obs, _ = env.reset(seed=SEED_START + j, options={"layout_seed": j % LAYOUTS})
    agent = ChunkAgent(policy, critic, selector="single", num_candidates=a.k, seed=j)
    agent.reset(obs, seed=j)
    saved: list[dict] = []  # decisions held near the target
    released_at = None  # index into saved of the decision whose chunk released the object
    release_xy = None
    success, steps = False, 0
    while steps < MAX_STEPS:
        agent.observe(obs)
        if not agent._queue:
            near = u.is_holding() and u.object_to_target_xy() < NEAR_TARGET_XY
            snap = snapshot(env, agent) if near and released_at is None else None
            d = agent.decide_if_needed()
            if snap is not None:
                snap.update(
                    step=steps,
                    decision=d,
                    xy=u.object_to_target_xy(),
                    z=float(u.object_world()[2] - u.target_world()[2]),
                )
                saved.append(snap)
        held_before = u.is_holding()
        obs, _, term, trunc, info = env.step(agent.pop_action())
        steps += 1
        if held_before and not u.is_holding() and saved and released_at is None and saved[-1]["step"] >= steps - 8:
            released_at, release_xy = len(saved) - 1, u.object_to_target_xy()
        success = bool(info["success"][0])
        if success or bool(term) or bool(trunc):
            break
    main_end = [round(float(v), 5) for v in u.object_world()]
    record = {
        "episode": j,
        "layout": j % LAYOUTS,
        "episode_seed": SEED_START + j,
        "success": success,
        "steps": steps,
        "end": main_end,
        "decisions_near_target": len(saved),
        "released_at": released_at,
        "release_xy": release_xy,
        "branches": [],
    }
    if released_at is not None:
        horizon = agent.execute_horizon
        for snap in saved[max(0, released_at - a.last + 1) : released_at + 1]:
            d = snap["decision"]
            outcomes = [
                [
                    follow(env, policy, snap, d.candidates[c][:horizon], a.follow, a.k, seed=1_000 * j + r)
                    for r in range(a.repeats)
                ]
                for c in range(len(d.candidates))
            ]
            record["branches"].append(
                {
                    "step": snap["step"],
                    "xy": round(snap["xy"], 4),
                    "z_above_target": round(snap["z"], 4),
                    "q": [round(float(q), 5) for q in d.scores],
                    "opens": opens_gripper(d.candidates, horizon).tolist(),
                    "outcomes": outcomes,
                }
            )
    record["wall_s"] = round(time.time() - t0, 1)
    return record


def auc(pos: list[float], neg: list[float]) -> float | None:
    if not pos or not neg:
        return None
    wins = sum((p > n) + 0.5 * (p == n) for p in pos for n in neg)
    return wins / (len(pos) * len(neg))


def summary(out: Path) -> None:
    recs = [json.loads(p.read_text()) for p in sorted(out.glob("ep*.json"))]
    if not recs:
        sys.exit(f"{out}: no ep*.json (run the probe first)")
    print(f"{len(recs)} episodes, {sum(r['success'] for r in recs)} successes of the policy's own sample")
    rows, aucs = [], []
    for r in recs:
        for i, b in enumerate(r["branches"]):
            rate = [np.mean([o["success"] for o in runs]) for runs in b["outcomes"]]
            pos = [q for q, p in zip(b["q"], rate) if p == 1]
            neg = [q for q, p in zip(b["q"], rate) if p == 0]
            a_ = auc(pos, neg)
            if a_ is not None:
                aucs.append(a_)
            rows.append((r["episode"], r["success"], i - len(r["branches"]) + 1, b["xy"], rate, a_))
    print("episode  own-sample  decision(0=release)  xy(m)  cand.0  mean  best  always  never  Q-AUC")
    for e, s, i, xy, rate, a_ in rows:
        print(
            f"{e:7d}  {'ok' if s else 'FAIL':10s}  {i:19d}  {xy:5.3f}  {rate[0]:6.2f}  {np.mean(rate):4.2f}  "
            f"{max(rate):4.2f}  {sum(p == 1 for p in rate):6d}  {sum(p == 0 for p in rate):5d}  "
            f"{'' if a_ is None else f'{a_:.2f}'}"
        )
    for label, want in (("failed", False), ("successful", True)):
        eps = [r for r in recs if r["success"] == want and r["branches"]]
        rel = [b for r in eps for b in r["branches"][-1:]]
        best = [max(np.mean([o["success"] for o in runs]) for runs in b["outcomes"]) for b in rel]
        mean = [np.mean([o["success"] for runs in b["outcomes"] for o in runs]) for b in rel]
        c0 = [np.mean([o["success"] for o in b["outcomes"][0]]) for b in rel]
        if eps:
            print(
                f"{label} episodes with a branched release: {len(eps)}; at the releasing decision the "
                f"candidates' success rate: own sample {np.mean(c0):.2f}, mean of K {np.mean(mean):.2f}, "
                f"best of K {np.mean(best):.2f}"
            )
    if aucs:
        print(
            f"within-decision Q AUC (always vs never succeeding) over {len(aucs)} decisions: mean {np.mean(aucs):.2f}"
        )
    # Does the candidate decide the outcome? Two continuations of one candidate agree more often
    # than two draws at the decision's mean rate only if it does.
    agree, chance, opened, held = [], [], [], []
    for r in recs:
        for b in r["branches"]:
            s = np.array([[o["success"] for o in runs] for runs in b["outcomes"]], float)
            p = s.mean()
            if 0 < p < 1 and s.shape[1] >= 2:
                agree.append(float((s[:, 0] == s[:, 1]).mean()))
                chance.append(p * p + (1 - p) * (1 - p))
            op = np.array(b["opens"])
            if op.any() and (~op).any():
                opened.append(s[op].mean())
                held.append(s[~op].mean())
    if agree:
        print(
            f"decisions with mixed outcomes: {len(agree)}; a candidate's two continuations agree "
            f"{np.mean(agree):.2f} of the time, {np.mean(chance):.2f} if the candidate did not matter"
        )
    if opened:
        print(
            f"decisions where some candidates open the gripper and some hold: {len(opened)}; success "
            f"after opening {np.mean(opened):.2f}, after holding {np.mean(held):.2f}"
        )


def add_episode_arguments(ap: argparse.ArgumentParser, out: str) -> None:
    """The options of the development-block probes that run episodes: the agent's run folder,
    one JSON an episode under ``--out``, the episodes and their split over processes, K."""
    ap.add_argument("--run-dir", type=Path, default=Path("runs/verify"))
    ap.add_argument("--out", type=Path, default=Path(out))
    ap.add_argument("--episodes", type=int, nargs=2, default=(0, 20), metavar=("FIRST", "END"))
    ap.add_argument("--stride", type=int, default=1, help="every STRIDE-th episode (two processes: 2)")
    ap.add_argument("--offset", type=int, default=0, help="first episode offset within the stride")
    ap.add_argument("--k", type=int, default=16)


def load_policy_or_exit(run_dir: Path):
    """The run's policy for a probe's episodes (one torch thread, as the evaluation's workers), or
    exit with the one-line reason it is missing."""
    torch.set_num_threads(1)
    try:
        return load_policy(run_dir, "cpu")
    except FileNotFoundError as exc:
        sys.exit(str(exc))


def pending_episodes(a: argparse.Namespace, out: Path):
    """The episodes of ``a`` (``--episodes``, ``--stride``, ``--offset``) that have no record under
    ``out`` yet, as (j, the record's path): what a killed run still has to do."""
    out.mkdir(parents=True, exist_ok=True)
    for j in range(a.episodes[0] + a.offset, a.episodes[1], a.stride):
        path = out / f"ep{j:04d}.json"
        if not path.exists():
            yield j, path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_episode_arguments(ap, "runs/branches")
    ap.add_argument("--last", type=int, default=4, help="decisions branched, up to the releasing one")
    ap.add_argument("--follow", type=int, default=200, help="steps a branch runs at most")
    ap.add_argument("--repeats", type=int, default=2, help="continuations a candidate (other noise seeds)")
    ap.add_argument("--summary", action="store_true", help="print the table from --out and exit")
    a = ap.parse_args()
    if a.summary:
        return summary(a.out)
    torch.set_num_threads(1)
    try:
        policy = load_policy(a.run_dir, "cpu")
        critic = load_critic(a.run_dir, "uncertainty", "cpu")
    except FileNotFoundError as exc:
        sys.exit(str(exc))
    env = make_env(TASK, obs_mode="state_dict")
    for j, path in pending_episodes(a, a.out):
        rec = run_episode(env, policy, critic, j, a)
        atomic_write_json(path, rec)
        n_b = sum(o["success"] for b in rec["branches"] for runs in b["outcomes"] for o in runs)
        print(
            f"ep {j}: own sample {'ok' if rec['success'] else 'FAIL'} ({rec['steps']} steps), "
            f"{len(rec['branches'])} decisions branched, {n_b} succeeding branches, {rec['wall_s']} s",
            flush=True,
        )


if __name__ == "__main__":
    main()
