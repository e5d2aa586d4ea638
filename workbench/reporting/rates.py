"""Success rates of evaluation cells: the 95 % Wilson interval of one cell and the paired
comparison of two cells run on the same episodes (difference in points, exact McNemar test).

Every method of a table runs the same held-out episodes (episode ``j`` has the same layout
and start state for every method, :meth:`workbench.runners.evaluation.EvalSpec.episode`), so two
methods are compared on the episodes where they disagree: ``b`` episodes the first solves
and the second does not, ``c`` the other way round. Under "no difference" each disagreement
goes either way with probability 1/2, and the exact two-sided McNemar p-value is the
binomial tail ``min(1, 2 P[X <= min(b, c)])``, ``X ~ Bin(b + c, 1/2)``.
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial rate, in percent."""
    if n <= 0:
        return 0.0, 100.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return 100 * max(0.0, centre - half), 100 * min(1.0, centre + half)


def replay_consistent(replayed: int, n: int, successes: int, total: int, alpha: float = 0.05) -> bool:
    """Whether ``replayed`` successes in ``n`` replayed episodes could come from a success rate
    inside the cell's 95 % Wilson interval (``successes`` of ``total``): the lower tail at the
    interval's low end and the upper tail at its high end are both >= ``alpha / 2`` (the rate
    most in favour of each direction). Where another machine's floats send a
    chaotic episode elsewhere, a replay is a fresh draw of the same rate, not a copy of the
    record; this refuses a cell whose rate the replay contradicts (other code, other weights)."""
    from scipy.stats import binom

    if not 0 <= replayed <= n or n < 1:
        raise ValueError(f"replayed successes must be in [0, {n}], got {replayed}")
    lo, hi = (x / 100 for x in wilson_interval(successes, total))
    return bool(binom.cdf(replayed, n, lo) >= alpha / 2 and binom.sf(replayed - 1, n, hi) >= alpha / 2)


def reason_kind(reason: str | None) -> str:
    """A failure reason with its numbers replaced by '#', so that a cell's failures group
    ("base 0.31 m / 0.2 rad from ..." -> "base # m / # rad from ..."); the per-episode records
    keep the numbers."""
    return re.sub(r"-?\d+(\.\d+)?", "#", reason) if reason else "unknown"


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value from the discordant counts ``b`` and ``c``."""
    if b < 0 or c < 0:
        raise ValueError(f"discordant counts must be >= 0, got {b} and {c}")
    n = b + c
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(b, c) + 1)) / 2**n
    return min(1.0, 2 * tail)


@dataclass(frozen=True)
class PairedComparison:
    """Method ``a`` against method ``b`` over their shared episodes."""

    a: str
    b: str
    episodes: int  # shared episodes (same episode index in both cells)
    a_successes: int
    b_successes: int
    only_a: int  # a solved, b did not
    only_b: int
    difference: float  # a - b, percentage points
    p_value: float  # exact McNemar

    def as_dict(self) -> dict:
        return asdict(self)


def episode_outcomes(results: dict) -> dict[int, bool]:
    """episode index -> success of one results.json, seed 0's records (the paired unit is the
    episode; other seeds of a stochastic method are extra samples of the same episode)."""
    recs = [e for e in results["episodes"] if e["seed"] == results["seeds"][0]]
    return {int(e["episode_index"]): bool(e["success"]) for e in recs}


def paired_comparison(a: str, results_a: dict, b: str, results_b: dict) -> PairedComparison:
    """The paired difference and McNemar p-value of two cells over the episodes both ran; raises
    when they share none (different episode seeds or layouts are not pairs)."""
    for key in ("task", "num_targets", "episode_seed_start", "unseen_layouts", "num_layouts", "max_steps"):
        if results_a.get(key) != results_b.get(key):
            raise ValueError(
                f"{a} and {b} did not run the same episodes: {key} {results_a.get(key)!r} != {results_b.get(key)!r}"
            )
    oa, ob = episode_outcomes(results_a), episode_outcomes(results_b)
    shared = sorted(set(oa) & set(ob))
    if not shared:
        raise ValueError(f"{a} and {b} share no episodes")
    sa, sb = sum(oa[j] for j in shared), sum(ob[j] for j in shared)
    only_a = sum(oa[j] and not ob[j] for j in shared)
    only_b = sum(ob[j] and not oa[j] for j in shared)
    return PairedComparison(
        a, b, len(shared), sa, sb, only_a, only_b, 100.0 * (sa - sb) / len(shared), mcnemar_exact(only_a, only_b)
    )


__all__ = [
    "PairedComparison",
    "episode_outcomes",
    "mcnemar_exact",
    "paired_comparison",
    "reason_kind",
    "wilson_interval",
]
