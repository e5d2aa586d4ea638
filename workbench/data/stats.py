"""Dataset diagnostics (`workbench data stats`): per-mode counts, lengths, expert success, and
how well consecutive modes stitch.

A diagnostic, so it reads the hidden behaviour labels (the method never does). Only the
low-dimensional state is read from the h5 file (no depth), so it is quick on any size.

Overlap: the critic can only propagate a return from one mode's demos into the previous mode's
if the previous mode ends where the next one starts. For every pair of modes that follow each
other in a task plan (``A -> B``), each end state of A is matched to its nearest start state of
B in the standardised low-dim state (object and target in the base frame, arm joints, grasp
flag; each dimension divided by its std over every step of every demo, the scale the learner's
normalisation uses, so the 1-3 cm / 0.01-0.03 rad differences between tuck poses count as
small, as they are for the policy). The figure of merit
is the median of those distances against the median nearest-neighbour distance among B's start
states themselves (leave-one-out): a ratio near 1 means A's ends look like B's starts, a large
ratio that the start distribution of B misses where A ends.

Per key: a mode cue that is not in the state. For every pair and every low-dimensional
observation key, the separation is the largest ``|mean over A's ends - mean over B's starts|``
of its dimensions in units of that dimension's std over every step. Where B starts in a narrow
set (a manipulation after a navigation) a key far above ~1 tells the policy which mode it is in
although the robot stands in the same place: the stale pick path at the end of nav_to_place was
such a cue (pick_waypoint; the learned policy never placed there: docs/findings.md, "Learned skills").
Where B starts anywhere (a navigation), large separations are its broader start set, not a cue.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from workbench.data.episodes import LABEL_KEY, STATE_KEYS


@dataclass
class ModeStats:
    mode: str
    demos: int
    mean_length: float
    min_length: int
    max_length: int
    expert_successes: int | None
    expert_attempts: int | None

    @property
    def expert_success_rate(self) -> float | None:
        if not self.expert_attempts:
            return None
        return 100.0 * self.expert_successes / self.expert_attempts


@dataclass
class Overlap:
    before: str
    after: str
    pairs: int
    median_end_to_start: float
    median_start_to_start: float
    key_separation: dict[str, float] | None = None  # key -> separation (largest first), see above

    @property
    def ratio(self) -> float:
        return self.median_end_to_start / max(self.median_start_to_start, 1e-9)


def _read_states(path: Path) -> tuple[dict[int, str], dict[int, tuple[np.ndarray, np.ndarray, int]], np.ndarray]:
    """episode id -> label, id -> (first state, last state, length), and the per-dimension std of
    the state over all steps; one-line errors."""
    from workbench.data.demos import read_trajectory_meta

    meta = read_trajectory_meta(path)
    labels = {int(e["episode_id"]): e.get(LABEL_KEY) for e in meta["episodes"]}
    out, total, total_sq, rows = {}, 0.0, 0.0, 0
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise ValueError(f"{path}: not a readable h5 trajectory file ({exc})") from None
    with f:
        for i in labels:
            key = f"traj_{i}"
            if key not in f:
                raise ValueError(f"{path}: group '{key}' missing (file truncated or json out of sync)")
            obs = f[key]["obs"]
            for k in STATE_KEYS:
                if k not in obs:
                    raise ValueError(f"{path}:{key}: observation key '{k}' missing (expected {STATE_KEYS})")
            states = np.concatenate(
                [np.asarray(obs[k][()], np.float64).reshape(len(obs[k]), -1) for k in STATE_KEYS], axis=1
            )
            total, total_sq, rows = total + states.sum(0), total_sq + (states**2).sum(0), rows + len(states)
            out[i] = (states[0], states[-1], int(f[key]["actions"].shape[0]))
    if not out:
        raise ValueError(f"{path}: no episodes")
    mean = total / rows
    return labels, out, np.sqrt(np.maximum(total_sq / rows - mean**2, 0.0))


def _key_ends(path: Path) -> tuple[dict[str, dict[int, tuple[np.ndarray, np.ndarray]]], dict[str, np.ndarray]]:
    """key -> episode id -> (first, last) frame of every low-dimensional observation key, and each
    key's per-dimension std over every step."""
    ends: dict[str, dict[int, tuple[np.ndarray, np.ndarray]]] = {}
    moments: dict[str, list] = {}
    with h5py.File(path, "r") as f:
        for name in f:
            if not name.startswith("traj_"):
                continue
            obs = f[name]["obs"]
            for k in obs:
                if not isinstance(obs[k], h5py.Dataset) or obs[k].ndim > 2:
                    continue  # depth images: not a low-dim key
                x = np.asarray(obs[k][()], np.float64).reshape(len(obs[k]), -1)
                ends.setdefault(k, {})[int(name[5:])] = (x[0], x[-1])
                m = moments.setdefault(k, [0.0, 0.0, 0])
                m[0], m[1], m[2] = m[0] + x.sum(0), m[1] + (x**2).sum(0), m[2] + len(x)
    std = {k: np.sqrt(np.maximum(s2 / n - (s1 / n) ** 2, 0.0)) for k, (s1, s2, n) in moments.items()}
    return ends, std


def key_separation(ends: dict, std: dict, before: list[int], after: list[int]) -> dict[str, float]:
    """key -> largest standardised mean difference between the last frames of ``before`` and the
    first frames of ``after`` (episode ids), largest first."""
    out = {}
    for k, frames in ends.items():
        scale = np.where(std[k] < 1e-6, 1.0, std[k])
        e = np.stack([frames[i][1] for i in before]).mean(0)
        s = np.stack([frames[i][0] for i in after]).mean(0)
        out[k] = float(np.max(np.abs(e - s) / scale))
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def _nearest(a: np.ndarray, b: np.ndarray, exclude_self: bool = False) -> np.ndarray:
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    if exclude_self:
        np.fill_diagonal(d, np.inf)
    return d.min(axis=1)


def mode_pairs() -> list[tuple[str, str]]:
    """Every (A, B) where B follows A in some task plan (chained repeats included)."""
    from workbench.scenes.experts import TASK_PLANS

    pairs = []
    for plan in TASK_PLANS.values():
        seq = plan.sequence(2)
        for pair in zip(seq, seq[1:]):
            if pair not in pairs:
                pairs.append(pair)
    return pairs


def dataset_stats(path: Path | str, expert_stats: dict | None = None) -> tuple[list[ModeStats], list[Overlap]]:
    path = Path(path)
    labels, states, scale = _read_states(path)
    by_mode: dict[str, list[int]] = {}
    for i, m in labels.items():
        by_mode.setdefault(m or "(unlabelled)", []).append(i)
    modes = []
    for m in sorted(by_mode):
        lengths = [states[i][2] for i in by_mode[m]]
        ok, n = (expert_stats or {}).get(m, (None, None))
        modes.append(ModeStats(m, len(lengths), float(np.mean(lengths)), min(lengths), max(lengths), ok, n))
    scale = np.where(scale < 1e-6, 1.0, scale)
    key_ends, key_std = _key_ends(path)
    overlaps = []
    for a, b in mode_pairs():
        if len(by_mode.get(a, [])) < 1 or len(by_mode.get(b, [])) < 2:
            continue
        ends = np.stack([states[i][1] for i in by_mode[a]]) / scale
        starts = np.stack([states[i][0] for i in by_mode[b]]) / scale
        overlaps.append(
            Overlap(
                a,
                b,
                len(ends),
                float(np.median(_nearest(ends, starts))),
                float(np.median(_nearest(starts, starts, exclude_self=True))),
                key_separation(key_ends, key_std, by_mode[a], by_mode[b]),
            )
        )
    return modes, overlaps


def format_stats(modes: list[ModeStats], overlaps: list[Overlap]) -> str:
    lines = [f"{'mode':18s} {'demos':>6s} {'mean len':>9s} {'min':>5s} {'max':>5s} {'expert success':>16s}"]
    for s in modes:
        rate = (
            "--"
            if s.expert_success_rate is None
            else f"{s.expert_successes}/{s.expert_attempts} ({s.expert_success_rate:.0f}%)"
        )
        lines.append(f"{s.mode:18s} {s.demos:6d} {s.mean_length:9.1f} {s.min_length:5d} {s.max_length:5d} {rate:>16s}")
    lines += [
        "",
        "overlap: end states of A vs start states of B (standardised low-dim state, median NN distance)",
        f"{'A -> B':34s} {'ends':>5s} {'end->start':>11s} {'start->start':>13s} {'ratio':>6s}",
    ]
    for o in overlaps:
        lines.append(
            f"{o.before + ' -> ' + o.after:34s} {o.pairs:5d} {o.median_end_to_start:11.3f} "
            f"{o.median_start_to_start:13.3f} {o.ratio:6.2f}"
        )
    lines += [
        "",
        "per key: |mean of A's ends - mean of B's starts| / std, the three largest (a cue of the mode "
        "where B starts in a narrow set)",
    ]
    for o in overlaps:
        top = list((o.key_separation or {}).items())[:3]
        lines.append(f"{o.before + ' -> ' + o.after:34s} " + "  ".join(f"{k} {v:.2f}" for k, v in top))
    return "\n".join(lines)
