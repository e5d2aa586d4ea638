"""Free-space paths on a layout's occupancy grid: the A* planner of the navigation expert and
the look-ahead point on a path, which both the expert (to steer) and the envs' path observation
(``pick_waypoint`` / ``place_waypoint`` of :mod:`workbench.obs_spec`) use.

Planning: 8-connected A* over the 5 cm grid of :meth:`HomeLayout.inflated` (obstacles grown by
the base radius + margin), with an extra cost near obstacles so paths keep to the middle of
doorways. A start or goal cell inside the inflated zone (a base parked close to furniture) is
moved to the nearest free cell; the path still starts at the real base position.
"""

from __future__ import annotations

import heapq

import numpy as np
from scipy.ndimage import distance_transform_edt

from workbench.scenes.layout import GRID_RES, HomeLayout


def _nearest_free(free: np.ndarray, cell: np.ndarray) -> np.ndarray:
    cell = np.clip(cell, 0, np.array(free.shape) - 1)
    if free[cell[0], cell[1]]:
        return cell
    cells = np.argwhere(free)
    return cells[np.argmin(np.sum((cells - cell) ** 2, axis=1))]


def plan_path(
    layout: HomeLayout,
    start_xy: np.ndarray,
    goal_xy: np.ndarray,
    clearance_weight: float = 2.0,
    clearance_band: float = 0.25,
) -> np.ndarray:
    """World xy waypoints (N, 2) from ``start_xy`` to ``goal_xy`` through free space; raises
    RuntimeError if the goal is unreachable."""
    occupied = layout.inflated()
    free = ~occupied
    # metres to the nearest inflated obstacle, for the keep-to-the-middle cost
    clearance = distance_transform_edt(free) * GRID_RES
    penalty = clearance_weight * np.clip(clearance_band - clearance, 0, None) / clearance_band
    start = tuple(_nearest_free(free, layout.to_cell(start_xy)))
    goal = tuple(_nearest_free(free, layout.to_cell(goal_xy)))
    moves = [
        (1, 0, 1.0),
        (-1, 0, 1.0),
        (0, 1, 1.0),
        (0, -1, 1.0),
        (1, 1, 2**0.5),
        (1, -1, 2**0.5),
        (-1, 1, 2**0.5),
        (-1, -1, 2**0.5),
    ]
    nx, ny = free.shape
    g = {start: 0.0}
    parent = {start: None}
    heap = [(0.0, start)]
    closed = set()
    while heap:
        _, cur = heapq.heappop(heap)
        if cur == goal:
            break
        if cur in closed:
            continue
        closed.add(cur)
        for dx, dy, step in moves:
            nb = (cur[0] + dx, cur[1] + dy)
            if not (0 <= nb[0] < nx and 0 <= nb[1] < ny) or not free[nb]:
                continue
            if dx and dy and not (free[cur[0] + dx, cur[1]] and free[cur[0], cur[1] + dy]):
                continue  # no diagonal squeeze past a corner
            cost = g[cur] + step * (1.0 + penalty[nb])
            if cost < g.get(nb, np.inf):
                g[nb] = cost
                parent[nb] = cur
                h = np.hypot(goal[0] - nb[0], goal[1] - nb[1])
                heapq.heappush(heap, (cost + h, nb))
    if goal not in parent:
        raise RuntimeError(f"layout {layout.seed}: no path from {np.round(start_xy, 2)} to {np.round(goal_xy, 2)}")
    cells = []
    c = goal
    while c is not None:
        cells.append(c)
        c = parent[c]
    pts = layout.to_xy(np.array(cells[::-1], float))
    pts = np.vstack([np.asarray(start_xy)[None, :2], pts[1:-1], np.asarray(goal_xy)[None, :2]])
    return pts


def lookahead_on_path(
    path: np.ndarray, xy: np.ndarray, lookahead: float, nearest: bool = True
) -> tuple[np.ndarray, float]:
    """The point ``lookahead`` metres along ``path`` (N, 2) past where ``xy`` is, and the path
    length still to go from ``xy``. ``nearest``: start from the path point nearest ``xy`` (a
    stateless reading, for observations); otherwise from ``path[0]`` (the caller tracks progress)."""
    rest = path[int(np.argmin(np.linalg.norm(path - xy, axis=1))) :] if nearest else path
    seg = np.linalg.norm(np.diff(rest, axis=0), axis=1)
    remaining = float(np.linalg.norm(rest[0] - xy) + seg.sum())
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    k = int(np.searchsorted(cum, lookahead))
    return rest[min(k, len(rest) - 1)], remaining
