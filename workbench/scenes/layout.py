"""Procedural, seeded home layouts: rooms, doorways, receptacles, one cabinet with a drawer.

Pure numpy: the SAPIEN builder (:mod:`workbench.scenes.builder`), the privileged experts and
the tests all read the same :class:`HomeLayout`. The layout seed fixes the house; the episode
seed (used by the tasks) fixes object, target and robot placements inside it.

Frames: the house lies in the world x-y plane, z up, floor at z=0. Every receptacle and the
cabinet have a ``yaw``: their *front* faces the direction ``(cos yaw, sin yaw)``, into the room,
their back stands against a wall.

Layout seed splits (the paper evaluates on held-out episodes of the training scenes, plus we
keep unseen layouts): seeds ``[0, UNSEEN_LAYOUT_START)`` are training layouts; seeds
``>= UNSEEN_LAYOUT_START`` are reserved for unseen-layout evaluation.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from workbench.action_spec import wrap_angle

UNSEEN_LAYOUT_START = 1_000_000
TRAIN_LAYOUTS = range(0, UNSEEN_LAYOUT_START)
UNSEEN_LAYOUTS = range(UNSEEN_LAYOUT_START, 2 * UNSEEN_LAYOUT_START)

WALL_THICKNESS = 0.1
WALL_HEIGHT = 1.2
DOOR_WIDTH = 1.0
GRID_RES = 0.05  # metres per occupancy cell
BASE_RADIUS = 0.288  # Fetch base
INFLATION = 0.32  # obstacle inflation for planning (base radius + 3 cm); stand poses keep 0.36 from furniture
TABLE_STANDOFF = 0.36  # base centre to receptacle front edge when picking/placing
DRAWER_STANDOFF = 0.82  # base centre to the closed drawer front when opening
DRAWER_TRAVEL = 0.35


@dataclass
class Box:
    """An axis-aligned-in-its-own-frame box: centre, half sizes, yaw about z."""

    center: np.ndarray
    half: np.ndarray
    yaw: float = 0.0

    def footprint(self) -> np.ndarray:
        """The 4 xy corners."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        r = np.array([[c, -s], [s, c]])
        corners = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * self.half[:2]
        return corners @ r.T + self.center[:2]


class _AgainstWall:
    """Furniture standing against a wall: ``center_xy``, ``yaw`` (front direction), ``depth``
    (away from the wall), ``width_along_wall`` and ``height``."""

    center_xy: np.ndarray
    yaw: float
    depth: float
    height: float

    @property
    def width_along_wall(self) -> float:
        raise NotImplementedError

    @property
    def front(self) -> np.ndarray:
        return np.array([np.cos(self.yaw), np.sin(self.yaw)])

    @property
    def side(self) -> np.ndarray:
        return np.array([-np.sin(self.yaw), np.cos(self.yaw)])

    def box(self) -> Box:
        return Box(
            np.array([*self.center_xy, self.height / 2]),
            np.array([self.depth / 2, self.width_along_wall / 2, self.height / 2]),
            self.yaw,
        )


@dataclass
class Receptacle(_AgainstWall):
    """A table or counter; objects rest on its top surface at ``height``."""

    name: str
    center_xy: np.ndarray
    length: float  # along the wall
    depth: float  # away from the wall
    height: float
    yaw: float  # front direction

    @property
    def width_along_wall(self) -> float:
        return self.length

    def surface_point(self, along: float, from_edge: float) -> np.ndarray:
        """A point on the top surface: ``along`` metres sideways from the centre, ``from_edge``
        metres back from the front edge."""
        xy = self.center_xy + self.front * (self.depth / 2 - from_edge) + self.side * along
        return np.array([xy[0], xy[1], self.height])

    def stand_pose(self, point_xy: np.ndarray) -> np.ndarray:
        """Base pose (x, y, yaw) facing the receptacle, laterally aligned with ``point_xy``."""
        along = float((np.asarray(point_xy) - self.center_xy) @ self.side)
        xy = self.center_xy + self.front * (self.depth / 2 + TABLE_STANDOFF) + self.side * along
        return np.array([xy[0], xy[1], wrap_angle(self.yaw + np.pi)])


@dataclass
class Cabinet(_AgainstWall):
    """A cabinet against a wall with one prismatic drawer; the tray top is at ``tray_height``."""

    center_xy: np.ndarray
    width: float
    depth: float
    height: float
    tray_height: float
    yaw: float

    @property
    def width_along_wall(self) -> float:
        return self.width

    def open_stand_pose(self) -> np.ndarray:
        """Base pose for opening the drawer: facing it, DRAWER_STANDOFF from the closed front."""
        xy = self.center_xy + self.front * (self.depth / 2 + DRAWER_STANDOFF)
        return np.array([xy[0], xy[1], wrap_angle(self.yaw + np.pi)])


@dataclass
class HomeLayout:
    seed: int
    rooms: list[Box]  # floor rectangles (yaw 0)
    walls: list[Box]
    doors: list[np.ndarray]  # door centre points (xy)
    receptacles: list[Receptacle]
    cabinet: Cabinet
    extent: np.ndarray  # (x_max, y_max); the house spans [0, x_max] x [0, y_max]
    occupancy: np.ndarray = field(repr=False, default=None)  # (nx, ny) bool, True = obstacle

    # ------------------------------------------------------------------ grid helpers
    def to_cell(self, xy: np.ndarray) -> np.ndarray:
        return np.floor(np.asarray(xy) / GRID_RES).astype(int)

    def to_xy(self, cell: np.ndarray) -> np.ndarray:
        return (np.asarray(cell) + 0.5) * GRID_RES

    def inflated(self, radius: float = INFLATION) -> np.ndarray:
        """Occupancy dilated by ``radius`` (cached per radius, read-only)."""
        cache = self.__dict__.setdefault("_inflated", {})
        if radius not in cache:
            cache[radius] = self._inflate(radius)
            cache[radius].flags.writeable = False
        return cache[radius]

    def _inflate(self, radius: float) -> np.ndarray:
        """Occupancy dilated by ``radius``: the cells where the base centre may not be."""
        return _dilate(self.occupancy, int(round(radius / GRID_RES)))

    def is_free(self, xy: np.ndarray, radius: float = INFLATION) -> bool:
        c = self.to_cell(xy)
        grid = self.inflated(radius)
        if np.any(c < 0) or c[0] >= grid.shape[0] or c[1] >= grid.shape[1]:
            return False
        return not grid[c[0], c[1]]

    def sample_free_pose(self, rng: np.random.Generator, radius: float = INFLATION) -> np.ndarray:
        """A uniformly random base pose (x, y, yaw) in free space."""
        free = np.argwhere(~self.inflated(radius))
        cell = free[rng.integers(len(free))]
        xy = self.to_xy(cell) + rng.uniform(-GRID_RES / 2, GRID_RES / 2, 2)
        return np.array([xy[0], xy[1], rng.uniform(-np.pi, np.pi)])


def _dilate(grid: np.ndarray, r: int) -> np.ndarray:
    if r <= 0:
        return grid.copy()
    from scipy.ndimage import binary_dilation

    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    disk = xx**2 + yy**2 <= r * r
    return binary_dilation(grid, structure=disk, border_value=1)


def _rasterize(boxes: list[Box], extent: np.ndarray) -> np.ndarray:
    nx, ny = int(np.ceil(extent[0] / GRID_RES)), int(np.ceil(extent[1] / GRID_RES))
    grid = np.zeros((nx, ny), bool)
    centers = (np.stack(np.mgrid[0:nx, 0:ny], -1) + 0.5) * GRID_RES
    for b in boxes:
        c, s = np.cos(b.yaw), np.sin(b.yaw)
        d = centers - b.center[:2]
        local = np.stack([d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c], -1)
        grid |= (np.abs(local[..., 0]) <= b.half[0]) & (np.abs(local[..., 1]) <= b.half[1])
    return grid


def _room_grid(rng: np.random.Generator, n_rooms: int) -> tuple[list[float], list[float], list[tuple[int, int]]]:
    """Column widths, row depths and the (col, row) cells that are rooms."""
    if n_rooms == 4:
        cols, rows = 2, 2
    else:
        cols, rows = n_rooms, 1
    widths = list(rng.uniform(3.0, 4.0, cols))
    depths = list(rng.uniform(3.0, 4.0, rows))
    cells = [(c, r) for r in range(rows) for c in range(cols)]
    return widths, depths, cells


class _PlacementError(RuntimeError):
    pass


@functools.lru_cache(maxsize=128)
def generate_layout(seed: int, n_rooms: int | None = None) -> HomeLayout:
    """The home layout of ``seed`` (deterministic). A draw whose furniture does not fit is
    redrawn from the same generator, so every seed gives a layout. Cached: every seeded reset
    rebuilds the scene, and drawing a layout was a large share of each
    (docs/benchmarks.md, "Timings behind the presets and defaults"); callers treat it as read-only."""
    if seed < 0:
        raise ValueError(f"layout seed must be >= 0, got {seed}")
    rng = np.random.default_rng(seed)
    for _ in range(50):
        try:
            return _generate(seed, rng, n_rooms)
        except _PlacementError:
            continue
    raise RuntimeError(f"layout seed {seed}: furniture did not fit in 50 draws")


def _generate(seed: int, rng: np.random.Generator, n_rooms: int | None) -> HomeLayout:
    n_rooms = int(n_rooms or rng.integers(2, 5))
    widths, depths, cells = _room_grid(rng, n_rooms)
    xs = np.concatenate([[0.0], np.cumsum(widths)])
    ys = np.concatenate([[0.0], np.cumsum(depths)])
    extent = np.array([xs[-1], ys[-1]])
    t = WALL_THICKNESS
    rooms = [
        Box(
            np.array([(xs[c] + xs[c + 1]) / 2, (ys[r] + ys[r + 1]) / 2, 0]),
            np.array([(xs[c + 1] - xs[c]) / 2, (ys[r + 1] - ys[r]) / 2, 0]),
        )
        for c, r in cells
    ]

    walls: list[Box] = []
    doors: list[np.ndarray] = []

    def wall_x(y: float, x0: float, x1: float) -> None:  # a wall along x at height y
        if x1 - x0 > 1e-6:
            walls.append(
                Box(
                    np.array([(x0 + x1) / 2, y, WALL_HEIGHT / 2]),
                    np.array([(x1 - x0) / 2 + t / 2, t / 2, WALL_HEIGHT / 2]),
                )
            )

    def wall_y(x: float, y0: float, y1: float) -> None:
        if y1 - y0 > 1e-6:
            walls.append(
                Box(
                    np.array([x, (y0 + y1) / 2, WALL_HEIGHT / 2]),
                    np.array([t / 2, (y1 - y0) / 2 + t / 2, WALL_HEIGHT / 2]),
                )
            )

    # outer walls
    wall_x(0.0, 0.0, extent[0])
    wall_x(extent[1], 0.0, extent[0])
    wall_y(0.0, 0.0, extent[1])
    wall_y(extent[0], 0.0, extent[1])
    # interior walls with one doorway per shared segment
    door_spans: list[tuple[str, float, float, float]] = []  # (axis, fixed coord, lo, hi)
    for c in range(1, len(xs) - 1):
        for r in range(len(ys) - 1):
            lo, hi = ys[r], ys[r + 1]
            d = rng.uniform(lo + 0.4 + DOOR_WIDTH / 2, hi - 0.4 - DOOR_WIDTH / 2)
            wall_y(xs[c], lo, d - DOOR_WIDTH / 2)
            wall_y(xs[c], d + DOOR_WIDTH / 2, hi)
            doors.append(np.array([xs[c], d]))
            door_spans.append(("y", xs[c], d - DOOR_WIDTH / 2, d + DOOR_WIDTH / 2))
    for r in range(1, len(ys) - 1):
        for c in range(len(xs) - 1):
            lo, hi = xs[c], xs[c + 1]
            d = rng.uniform(lo + 0.4 + DOOR_WIDTH / 2, hi - 0.4 - DOOR_WIDTH / 2)
            wall_x(ys[r], lo, d - DOOR_WIDTH / 2)
            wall_x(ys[r], d + DOOR_WIDTH / 2, hi)
            doors.append(np.array([d, ys[r]]))
            door_spans.append(("x", ys[r], d - DOOR_WIDTH / 2, d + DOOR_WIDTH / 2))

    # furniture slots: against a room wall, away from doorways and corners
    placed: list[Box] = []  # footprints incl. the free approach zone in front

    def try_place(room: Box, length: float, depth: float, approach: float) -> tuple[np.ndarray, float] | None:
        for _ in range(60):
            side = int(rng.integers(4))  # 0: wall at -x (front +x), 1: +x, 2: -y, 3: +y
            yaw = [0.0, np.pi, np.pi / 2, -np.pi / 2][side]
            lo_x, hi_x = room.center[0] - room.half[0], room.center[0] + room.half[0]
            lo_y, hi_y = room.center[1] - room.half[1], room.center[1] + room.half[1]
            margin = length / 2 + 0.3
            if side in (0, 1):
                along = rng.uniform(lo_y + margin, hi_y - margin)
                wall = lo_x if side == 0 else hi_x
                cxy = np.array([wall + (1 if side == 0 else -1) * (t / 2 + depth / 2 + 0.01), along])
            else:
                along = rng.uniform(lo_x + margin, hi_x - margin)
                wall = lo_y if side == 2 else hi_y
                cxy = np.array([along, wall + (1 if side == 2 else -1) * (t / 2 + depth / 2 + 0.01)])
            front = np.array([np.cos(yaw), np.sin(yaw)])
            zone_c = cxy + front * approach / 2
            zone = Box(np.array([*zone_c, 0]), np.array([(depth + approach) / 2 + 0.05, length / 2 + 0.35, 0]), yaw)
            if any(_boxes_overlap(zone, p) for p in placed):
                continue
            if any(_near_door(zone, span) for span in door_spans):
                continue
            placed.append(zone)
            return cxy, yaw
        return None

    room_order = list(rng.permutation(len(rooms)))
    # the cabinet first: it needs the deepest approach zone
    cab_w, cab_d = 0.6, 0.5
    tray_h = float(rng.uniform(0.30, 0.55))
    cab_h = tray_h + 0.25
    cabinet = None
    for ri in room_order:
        slot = try_place(rooms[ri], cab_w, cab_d, DRAWER_TRAVEL + DRAWER_STANDOFF + BASE_RADIUS + 0.1)
        if slot is not None:
            cabinet = Cabinet(slot[0], cab_w, cab_d, cab_h, tray_h, slot[1])
            break
    if cabinet is None:
        raise _PlacementError("cabinet")

    n_rec = int(rng.integers(2, 5))
    receptacles: list[Receptacle] = []
    for k in range(n_rec * 8):
        if len(receptacles) == n_rec:
            break
        room = rooms[room_order[(k + 1) % len(rooms)]]
        length, depth = float(rng.uniform(0.8, 1.2)), float(rng.uniform(0.5, 0.7))
        slot = try_place(room, length, depth, TABLE_STANDOFF + BASE_RADIUS + 0.5)
        if slot is not None:
            receptacles.append(
                Receptacle(
                    f"receptacle_{len(receptacles)}", slot[0], length, depth, float(rng.uniform(0.5, 0.75)), slot[1]
                )
            )
    if len(receptacles) < 2:
        raise _PlacementError("receptacles")

    layout = HomeLayout(seed, rooms, walls, doors, receptacles, cabinet, extent)
    obstacles = walls + [r.box() for r in receptacles] + [cabinet.box(), _open_drawer_box(cabinet)]
    layout.occupancy = _rasterize(obstacles, extent)
    return layout


def _open_drawer_box(cab: Cabinet) -> Box:
    """Footprint the fully open drawer sweeps in front of the cabinet (kept out of the free map)."""
    c = cab.center_xy + cab.front * (cab.depth / 2 + DRAWER_TRAVEL / 2)
    return Box(np.array([*c, 0]), np.array([DRAWER_TRAVEL / 2, cab.width / 2, 0]), cab.yaw)


def _boxes_overlap(a: Box, b: Box) -> bool:
    """Separating-axis test on the two footprints."""
    pa, pb = a.footprint(), b.footprint()
    for poly in (pa, pb):
        for i in range(4):
            edge = poly[(i + 1) % 4] - poly[i]
            axis = np.array([-edge[1], edge[0]])
            ra, rb = pa @ axis, pb @ axis
            if ra.max() < rb.min() or rb.max() < ra.min():
                return False
    return True


def _near_door(zone: Box, span: tuple[str, float, float, float], clearance: float = 0.5) -> bool:
    axis, fixed, lo, hi = span
    if axis == "y":
        door = Box(np.array([fixed, (lo + hi) / 2, 0]), np.array([clearance, (hi - lo) / 2, 0]))
    else:
        door = Box(np.array([(lo + hi) / 2, fixed, 0]), np.array([(hi - lo) / 2, clearance, 0]))
    return _boxes_overlap(zone, door)
