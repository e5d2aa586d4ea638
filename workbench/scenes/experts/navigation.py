"""Navigation expert: A* on the layout's inflated occupancy grid, pure pursuit, final turn in place.

The arm stays tucked (the P-controller keeps pulling it to ``ARM_TUCKED``) and the gripper keeps
its state: closed while carrying (opening would release a magic grasp), open otherwise.

Planning: 8-connected A* over the 5 cm grid of :meth:`HomeLayout.inflated` (obstacles grown by
the base radius + margin), with an extra cost near obstacles so paths keep to the middle of
doorways. A start or goal cell inside the inflated zone (a base parked close to furniture) is
moved to the nearest free cell; the path still starts at the real base position.

Following: pure pursuit on the path with a look-ahead point, turning in place first when the
heading error is large; within ``goal_radius`` of the goal the base stops and turns in place to
the goal yaw. ``done`` once the pose is within ``xy_tol`` / ``yaw_tol`` (tighter than the
sub-task env's NAV_TOL, so noise never tips a finished demo out of success).
"""
from __future__ import annotations

import heapq

import numpy as np
from scipy.ndimage import distance_transform_edt

from workbench.scenes.experts.base import GRIPPER_CLOSE, GRIPPER_OPEN, ExpertBase, compose_action, hold_tucked
from workbench.scenes.layout import GRID_RES, HomeLayout


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


def _nearest_free(free: np.ndarray, cell: np.ndarray) -> np.ndarray:
    cell = np.clip(cell, 0, np.array(free.shape) - 1)
    if free[cell[0], cell[1]]:
        return cell
    cells = np.argwhere(free)
    return cells[np.argmin(np.sum((cells - cell) ** 2, axis=1))]


def plan_path(layout: HomeLayout, start_xy: np.ndarray, goal_xy: np.ndarray, clearance_weight: float = 2.0,
              clearance_band: float = 0.25) -> np.ndarray:
    """World xy waypoints (N, 2) from ``start_xy`` to ``goal_xy`` through free space; raises
    RuntimeError if the goal is unreachable."""
    occupied = layout.inflated()
    free = ~occupied
    # metres to the nearest inflated obstacle, for the keep-to-the-middle cost
    clearance = distance_transform_edt(free) * GRID_RES
    penalty = clearance_weight * np.clip(clearance_band - clearance, 0, None) / clearance_band
    start = tuple(_nearest_free(free, layout.to_cell(start_xy)))
    goal = tuple(_nearest_free(free, layout.to_cell(goal_xy)))
    moves = [(1, 0, 1.0), (-1, 0, 1.0), (0, 1, 1.0), (0, -1, 1.0),
             (1, 1, 2 ** 0.5), (1, -1, 2 ** 0.5), (-1, 1, 2 ** 0.5), (-1, -1, 2 ** 0.5)]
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


class NavigationExpert(ExpertBase):
    """Drive the base to a goal pose (x, y, yaw). ``goal`` is read at reset from
    ``env.pick_stand_pose()`` (mode ``nav_to_pick``) or ``env.place_stand_pose()``
    (``nav_to_place``), or given explicitly."""

    def __init__(self, mode: str = "nav_to_pick", goal: np.ndarray | None = None, max_speed: float = 0.6,
                 max_turn: float = 1.6, lookahead: float = 0.3, goal_radius: float = 0.02,
                 xy_tol: float = 0.03, yaw_tol: float = 0.03, **kw):
        super().__init__(**kw)
        if mode not in ("nav_to_pick", "nav_to_place"):
            raise ValueError(f"navigation mode must be nav_to_pick or nav_to_place, got {mode!r}")
        self.mode = mode
        self.fixed_goal = goal
        self.max_speed, self.max_turn, self.lookahead = max_speed, max_turn, lookahead
        self.goal_radius, self.xy_tol, self.yaw_tol = goal_radius, xy_tol, yaw_tol
        self.path = np.zeros((0, 2))
        self.goal = np.zeros(3)

    def reset(self, env, seed: int | None = None) -> None:
        super().reset(env, seed)
        u = env.unwrapped
        if self.fixed_goal is not None:
            self.goal = np.asarray(self.fixed_goal, float)
        else:
            self.goal = u.pick_stand_pose() if self.mode == "nav_to_pick" else u.place_stand_pose()
        base = u.base_pose()
        try:
            self.path = plan_path(u.layout, base[:2], self.goal[:2])
        except RuntimeError:
            self.path = np.zeros((0, 2))
            self._failed = True
        self._progress = 0
        self._final_turn = False

    def _lookahead_point(self, xy: np.ndarray) -> tuple[np.ndarray, float]:
        """Look-ahead point on the remaining path and the remaining path length."""
        d = np.linalg.norm(self.path[self._progress:] - xy, axis=1)
        self._progress += int(np.argmin(d[: 20]))  # only move forward along the path
        rest = self.path[self._progress:]
        seg = np.linalg.norm(np.diff(rest, axis=0), axis=1)
        remaining = float(np.linalg.norm(rest[0] - xy) + seg.sum())
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        k = int(np.searchsorted(cum, self.lookahead))
        return rest[min(k, len(rest) - 1)], remaining

    def act(self, env) -> np.ndarray:
        u = env.unwrapped
        self.steps += 1
        base = u.base_pose()
        q = u.arm_qpos()
        gripper = GRIPPER_CLOSE if u.is_holding() else GRIPPER_OPEN
        arm = hold_tucked(q)
        if self._failed:
            return compose_action(0.0, 0.0, arm, gripper)
        to_goal = self.goal[:2] - base[:2]
        dist = float(np.linalg.norm(to_goal))
        v = omega = 0.0
        if dist < self.goal_radius or (self._final_turn and dist < self.xy_tol):
            self._final_turn = True
            err = _wrap(self.goal[2] - base[2])
            omega = float(np.clip(3.0 * err, -self.max_turn, self.max_turn))
            if abs(err) < self.yaw_tol:
                omega = 0.0
                qvel = u.agent.robot.get_qvel()[0, :3].cpu().numpy()
                if np.abs(qvel).max() < 0.05:
                    self._done = True
        else:
            self._final_turn = False
            target, remaining = self._lookahead_point(base[:2])
            if remaining < self.lookahead:
                target = self.goal[:2]
            heading = np.arctan2(target[1] - base[1], target[0] - base[0])
            err = _wrap(heading - base[2])
            vmax = self.max_speed * self.speed
            # slow down to a stop at the goal: v ~ sqrt(2 a d), a ~ 0.6 m/s^2, and near it P-control
            v_stop = min(np.sqrt(2 * 0.6 * max(remaining - 0.01, 0.0)), 2.0 * remaining)
            if abs(err) > 0.7:
                v = 0.0  # turn in place first
            else:
                v = min(vmax, v_stop) * np.cos(err) ** 2
            omega = float(np.clip(2.5 * err, -self.max_turn, self.max_turn))
        action = compose_action(v, omega, arm, gripper)
        return self.noisy(action, base_moving=not self._final_turn and v > 0.05, arm_moving=False)
