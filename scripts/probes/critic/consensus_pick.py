"""Does a pick without a critic help? The medoid of the K candidates against the policy's own sample.

Runs a task (``--task``; default Nav-Open-Pick-Nav-Place) on development episodes with K = 16 candidates a decision and
executes the medoid: the candidate whose summed L2 distance to the other 15 (whole chunks, in the
normalised action space) is smallest, that is the centre of the largest cluster of samples, a
vote among the policy's own samples. Why: the branches from saved release decisions
(``place_branches.py``) found that which candidate runs barely decides a place; if the failures
come from the spread of the samples rather than from a wrong mode, the consensus chunk should
fail less often than one sample. The paired baseline is ``place_branches.py``'s own-sample run
on the same episodes: the same seeds, the same K = 16 draws (candidate 0), so the two runs agree
up to the first decision whose medoid is not candidate 0. Every record keeps where the object
left the gripper (its distance to the target) and its offset from the fingers while held, to
measure the place's precision (``--rule single``, any ``--execute-horizon``).

    .venv/bin/python scripts/probes/critic/consensus_pick.py --run-dir runs/verify --out runs/consensus --episodes 0 20
    .venv/bin/python scripts/probes/critic/consensus_pick.py --out runs/consensus --baseline runs/branches --summary
    .venv/bin/python scripts/probes/critic/consensus_pick.py --task nav-place --rule single --k 1 --out runs/offset-nav-place

Needs the committed agent (``workbench restore --archive results/cpu/tables-cpu3-so-far --run-dir
runs/verify``). Episode j: training house j % 47, seed 200,000,000 + j (never the tables'). One
JSON an episode under ``--out``; a killed run resumes. Results: results/cpu/critic/README.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from workbench.presets import MODE_MAX_STEPS, STEP_LIMITS
from workbench.reporting.rates import mcnemar_exact
from workbench.runners.agent import ChunkAgent, Decision
from workbench.scenes.home_env import HOLD_OFFSET_OPTION, OPEN_DRAWER_OPTION, PLACE_TOLERANCE_XY
from workbench.scenes.make import make_env
from workbench.system.atomic import atomic_write_json

sys.path.insert(0, str(Path(__file__).parent))  # the sibling place_branches.py
from place_branches import LAYOUTS, SEED_START, add_episode_arguments, load_policy_or_exit, pending_episodes  # noqa: E402

#: the tasks' step limits, and the place sub-task's (its release after a start that already holds)
MAX_STEPS = {**STEP_LIMITS, "place": MODE_MAX_STEPS}
NEAR_TARGET_XY = 0.6  # m: a release this close to the target is the place's (not a drop on the way)


def medoid(candidates: torch.Tensor) -> int:
    """Index of the candidate (K, H, A) with the smallest summed L2 distance to the others."""
    flat = candidates.reshape(candidates.shape[0], -1)
    return int(torch.cdist(flat, flat).sum(1).argmin())


class MedoidAgent(ChunkAgent):
    """A :class:`ChunkAgent` that executes the medoid of its K candidates (no critic)."""

    def _select(self, context, obs, candidates: torch.Tensor, selector: str) -> Decision:
        own = super()._select(context, obs, candidates, "single")
        return dataclasses.replace(own, chosen=medoid(candidates[0]), selector="medoid")


def run_episode(
    env,
    policy,
    j: int,
    k: int,
    rule: str,
    max_steps: int,
    execute_horizon: int | None = None,
    start: dict | None = None,
) -> dict:
    """One development episode; ``start``: the start-variation reset options (HOLD_OFFSET_OPTION, ...)."""
    t0 = time.time()
    u = env.unwrapped
    obs, _ = env.reset(seed=SEED_START + j, options={"layout_seed": j % LAYOUTS, **(start or {})})
    agent_cls = MedoidAgent if rule == "medoid" else ChunkAgent
    agent = agent_cls(policy, None, selector="single", num_candidates=k, seed=j)
    agent.reset(obs, seed=j)
    if execute_horizon is not None:
        agent.set_execute_horizon(execute_horizon)
    success, steps, decisions, overrides = False, 0, 0, 0
    release_xy = None  # the object's distance to the target when it first leaves the gripper
    in_hand = None  # the held object's offset from the finger centre, last before that release
    while steps < max_steps:
        agent.observe(obs)
        d = agent.decide_if_needed()
        if d is not None:
            decisions += 1
            overrides += int(d.chosen != 0)
        held = u.is_holding()
        obs, _, term, trunc, info = env.step(agent.pop_action())
        steps += 1
        if release_xy is None and held and not u.is_holding() and u.object_to_target_xy() < NEAR_TARGET_XY:
            release_xy = round(float(u.object_to_target_xy()), 4)
        if release_xy is None and held and u.is_holding():  # in the hand, relative to the fingers (world)
            in_hand = np.asarray(u.object_world(), float) - np.asarray(u.finger_center(), float)
        success = bool(info["success"][0])
        if success or bool(term) or bool(trunc):
            break
    return {
        "episode": j,
        "layout": j % LAYOUTS,
        "episode_seed": SEED_START + j,
        "rule": rule,
        "k": k,
        "execute_horizon": agent.execute_horizon,
        "release_xy": release_xy,
        "in_hand_offset": None if in_hand is None else [round(float(v), 4) for v in in_hand],
        "success": success,
        "steps": steps,
        "targets_done": int(info["targets_done"][0]),
        "decisions": decisions,
        "overrides": overrides,
        "end": [round(float(v), 5) for v in u.object_world()],
        "wall_s": round(time.time() - t0, 1),
    }


def release_line(label: str, recs: list[dict]) -> str:
    """The release errors (m) of the records that released the object near the target."""
    xy = np.array([r["release_xy"] for r in recs if r.get("release_xy") is not None])
    if not len(xy):
        return f"{label}: no release near the target"
    q = np.percentile(xy, [10, 50, 90])
    return (
        f"{label}: {len(xy)} releases near the target, error 10/50/90 % {q[0]:.3f} / {q[1]:.3f} / {q[2]:.3f} m, "
        f"{(xy > PLACE_TOLERANCE_XY).mean():.2f} beyond the {PLACE_TOLERANCE_XY} m tolerance"
    )


def summary(out: Path, baseline: Path | None) -> None:
    recs = {r["episode"]: r for r in (json.loads(p.read_text()) for p in sorted(out.glob("ep*.json")))}
    if not recs:
        sys.exit(f"{out}: no ep*.json (run the probe first)")
    n_ok = sum(r["success"] for r in recs.values())
    over = sum(r["overrides"] for r in recs.values()) / max(1, sum(r["decisions"] for r in recs.values()))
    print(f"{len(recs)} episodes, {n_ok} successes with the {next(iter(recs.values()))['rule']} pick")
    print(f"the pick was not the policy's own sample (candidate 0) at {over:.2f} of the decisions")
    print(release_line("this run", list(recs.values())))
    if baseline is None:
        return
    base = {r["episode"]: r for r in (json.loads(p.read_text()) for p in sorted(baseline.glob("ep*.json")))}
    print(release_line(str(baseline), list(base.values())))
    both = sorted(set(recs) & set(base))
    b = sum(recs[e]["success"] and not base[e]["success"] for e in both)
    c = sum(base[e]["success"] and not recs[e]["success"] for e in both)
    print(
        f"paired with {baseline} on {len(both)} episodes: own sample {sum(base[e]['success'] for e in both)}, "
        f"this pick {sum(recs[e]['success'] for e in both)}; discordant {b} for this pick, {c} for the own "
        f"sample, exact McNemar p {mcnemar_exact(b, c):.2f}"
    )
    for e in both:
        if recs[e]["success"] != base[e]["success"]:
            print(f"  episode {e}: own sample {base[e]['success']}, this pick {recs[e]['success']}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_episode_arguments(ap, "runs/consensus")
    ap.add_argument("--task", choices=tuple(MAX_STEPS), default="nav-open-pick-nav-place")
    ap.add_argument("--rule", choices=("medoid", "single"), default="medoid")
    ap.add_argument(
        "--execute-horizon", type=int, default=None, help="actions run of each chunk (default: the agent's)"
    )
    ap.add_argument("--hold-offset-std", type=float, default=0.0, help="the start's held offset (reset option)")
    ap.add_argument("--open-drawer-share", type=float, default=0.0, help="place starts with the drawer open")
    ap.add_argument("--baseline", type=Path, default=None, help="the own-sample run to pair with (--summary)")
    ap.add_argument("--summary", action="store_true", help="print the comparison from --out and exit")
    a = ap.parse_args()
    if a.summary:
        return summary(a.out, a.baseline)
    policy = load_policy_or_exit(a.run_dir)
    env = make_env(a.task, obs_mode="state_dict")
    for j, path in pending_episodes(a, a.out):
        start = {HOLD_OFFSET_OPTION: a.hold_offset_std, OPEN_DRAWER_OPTION: a.open_drawer_share}
        rec = {
            "task": a.task,
            "start_options": start,
            **run_episode(env, policy, j, a.k, a.rule, MAX_STEPS[a.task], a.execute_horizon, start),
        }
        atomic_write_json(path, rec)
        print(
            f"ep {j}: {a.rule} {'ok' if rec['success'] else 'FAIL'} ({rec['steps']} steps, "
            f"{rec['overrides']}/{rec['decisions']} not the own sample), {rec['wall_s']} s",
            flush=True,
        )


if __name__ == "__main__":
    main()
