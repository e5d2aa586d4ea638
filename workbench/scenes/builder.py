"""Build a :class:`~workbench.scenes.layout.HomeLayout` into a ManiSkill scene.

Walls, receptacles and the cabinet body are static boxes (few triangles: the depth cameras
render on the CPU, where triangle count is the cost). The cabinet is an articulation: a fixed
root (the carcass) and one prismatic drawer link (tray, low walls, front panel, vertical bar
handle). Graspable objects are built per episode by the task from trimesh primitives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sapien
import trimesh

from workbench.scenes.layout import DRAWER_TRAVEL, Cabinet, HomeLayout


@dataclass
class ObjectSpec:
    kind: str  # box | cylinder
    size: np.ndarray  # full extents (x, y, z); cylinder: (r, r, h)

    @property
    def rest_height(self) -> float:
        """Height of the centre above a supporting surface."""
        return float(self.size[2] / 2)


def sample_object_spec(rng: np.random.Generator) -> ObjectSpec:
    """Gripper-sized objects: 3.5-5 cm cubes-ish boxes or 2-2.5 cm radius cylinders."""
    if rng.random() < 0.6:
        s = rng.uniform(0.035, 0.05, 3)
        s[2] = rng.uniform(0.04, 0.06)
        return ObjectSpec("box", s)
    r = rng.uniform(0.02, 0.025)
    return ObjectSpec("cylinder", np.array([r, r, rng.uniform(0.05, 0.08)]))


def yaw_to_quat(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


WALL_COLOR = (0.85, 0.83, 0.78)
TABLE_COLOR = (0.55, 0.38, 0.22)
CABINET_COLOR = (0.45, 0.5, 0.55)
DRAWER_COLOR = (0.7, 0.72, 0.75)
HANDLE_COLOR = (0.15, 0.15, 0.15)
FLOOR_COLOR = (0.6, 0.6, 0.58)

# drawer geometry (metres)
PANEL = 0.02  # carcass and drawer board thickness
DRAWER_WALL_H = 0.08
HANDLE_OFFSET = 0.05  # handle bar distance in front of the drawer front
HANDLE_LENGTH = 0.14
HANDLE_RADIUS = 0.012


def _yaw_quat(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


@dataclass
class BuiltHome:
    walls: object
    receptacles: list
    cabinet: object  # ManiSkill Articulation
    drawer_link: object
    drawer_joint: object
    handle_local: np.ndarray  # handle centre in the drawer link frame


def build_home(scene, layout: HomeLayout) -> BuiltHome:
    """Add the layout's static geometry and the cabinet articulation to ``scene``
    (a ManiSkill ``ManiSkillScene``)."""
    wb = scene.create_actor_builder()
    wb.initial_pose = sapien.Pose()
    for w in layout.walls:
        pose = sapien.Pose(p=w.center.tolist(), q=_yaw_quat(w.yaw))
        wb.add_box_collision(pose=pose, half_size=w.half.tolist())
        wb.add_box_visual(pose=pose, half_size=w.half.tolist(), material=WALL_COLOR)
    walls = wb.build_static(name="walls")

    receptacles = []
    for r in layout.receptacles:
        b = r.box()
        rb = scene.create_actor_builder()
        rb.add_box_collision(half_size=b.half.tolist())
        rb.add_box_visual(half_size=b.half.tolist(), material=TABLE_COLOR)
        rb.initial_pose = sapien.Pose(p=b.center.tolist(), q=_yaw_quat(b.yaw))
        receptacles.append(rb.build_static(name=r.name))

    cabinet, drawer_link, handle_local = _build_cabinet(scene, layout.cabinet)
    joint = [j for j in cabinet.get_active_joints() if j.name.endswith("drawer_joint")][0]
    return BuiltHome(walls, receptacles, cabinet, drawer_link, joint, handle_local)


def _build_cabinet(scene, cab: Cabinet):
    """Carcass (fixed root) + drawer (prismatic along the cabinet's front axis, local +x).

    Local frame of the carcass: origin at the floor below the cabinet centre, +x = front.
    The drawer tray top sits at ``cab.tray_height``; closed, the drawer front is flush with
    the carcass front; open, it slides out up to DRAWER_TRAVEL.
    """
    ab = scene.create_articulation_builder()
    ab.initial_pose = sapien.Pose(p=[*cab.center_xy.tolist(), 0.0], q=_yaw_quat(cab.yaw))
    d, w, h = cab.depth / 2, cab.width / 2, cab.height
    body = ab.create_link_builder()
    body.set_name("carcass")
    boards = [  # (centre, half size) in the carcass frame
        ([0, 0, h - PANEL / 2], [d, w, PANEL / 2]),  # top
        ([0, w - PANEL / 2, h / 2], [d, PANEL / 2, h / 2]),  # sides
        ([0, -w + PANEL / 2, h / 2], [d, PANEL / 2, h / 2]),
        ([-d + PANEL / 2, 0, h / 2], [PANEL / 2, w, h / 2]),  # back
        (
            [0, 0, (cab.tray_height - PANEL) / 2 - 0.01],
            [d, w, (cab.tray_height - PANEL) / 2 - 0.01],
        ),  # plinth under the drawer
    ]
    for c, hs in boards:
        body.add_box_collision(pose=sapien.Pose(p=c), half_size=hs)
        body.add_box_visual(pose=sapien.Pose(p=c), half_size=hs, material=CABINET_COLOR)

    drawer = ab.create_link_builder(body)
    drawer.set_name("drawer")
    drawer.set_joint_name("drawer_joint")
    dd, dw = d - PANEL, w - PANEL - 0.005  # drawer box half depth / half width
    tz = cab.tray_height - PANEL / 2  # tray board centre, in the drawer frame = carcass frame when closed
    parts = [
        ([0, 0, tz], [dd, dw, PANEL / 2]),  # tray
        ([d - PANEL / 2, 0, tz + DRAWER_WALL_H], [PANEL / 2, dw + 0.004, DRAWER_WALL_H + 0.02]),  # front panel
        ([-dd + PANEL / 2, 0, tz + DRAWER_WALL_H / 2], [PANEL / 2, dw, DRAWER_WALL_H / 2]),  # back wall
        ([0, dw - PANEL / 2, tz + DRAWER_WALL_H / 2], [dd, PANEL / 2, DRAWER_WALL_H / 2]),  # side walls
        ([0, -dw + PANEL / 2, tz + DRAWER_WALL_H / 2], [dd, PANEL / 2, DRAWER_WALL_H / 2]),
    ]
    for c, hs in parts:
        drawer.add_box_collision(pose=sapien.Pose(p=c), half_size=hs, density=300)
        drawer.add_box_visual(pose=sapien.Pose(p=c), half_size=hs, material=DRAWER_COLOR)
    # vertical bar handle on two short standoffs
    handle_local = np.array([d + HANDLE_OFFSET, 0.0, tz + DRAWER_WALL_H])
    bar_pose = sapien.Pose(p=handle_local.tolist(), q=[0.7071068, 0, 0.7071068, 0])  # cylinder axis x -> z
    drawer.add_cylinder_collision(pose=bar_pose, radius=HANDLE_RADIUS, half_length=HANDLE_LENGTH / 2)
    drawer.add_cylinder_visual(
        pose=bar_pose, radius=HANDLE_RADIUS, half_length=HANDLE_LENGTH / 2, material=HANDLE_COLOR
    )
    for sz in (-1, 1):
        c = [d + HANDLE_OFFSET / 2, 0, handle_local[2] + sz * (HANDLE_LENGTH / 2 - 0.01)]
        drawer.add_box_collision(pose=sapien.Pose(p=c), half_size=[HANDLE_OFFSET / 2, 0.008, 0.008])
        drawer.add_box_visual(pose=sapien.Pose(p=c), half_size=[HANDLE_OFFSET / 2, 0.008, 0.008], material=HANDLE_COLOR)
    drawer.set_joint_properties(
        "prismatic",
        limits=[[0.0, DRAWER_TRAVEL]],
        pose_in_parent=sapien.Pose(),
        pose_in_child=sapien.Pose(),
        friction=3.0,
        damping=20.0,
    )
    cabinet = ab.build(name="cabinet", fix_root_link=True)
    drawer_link = [link for link in cabinet.get_links() if link.name.endswith("drawer")][0]
    return cabinet, drawer_link, handle_local


def object_mesh(kind: str, size: np.ndarray) -> trimesh.Trimesh:
    """Graspable object mesh: ``box`` with full extents ``size`` (3,), or ``cylinder`` with
    radius ``size[0]`` and height ``size[2]``."""
    if kind == "box":
        return trimesh.creation.box(extents=size)
    if kind == "cylinder":
        return trimesh.creation.cylinder(radius=float(size[0]), height=float(size[2]), sections=16)
    raise ValueError(f"object kind must be 'box' or 'cylinder', got {kind!r}")


def build_object(scene, kind: str, size: np.ndarray, name: str, color=(0.9, 0.2, 0.15), density: float = 400.0):
    """A dynamic graspable object from a trimesh primitive (convex collision = the mesh itself)."""
    mesh = object_mesh(kind, size)
    b = scene.create_actor_builder()
    if kind == "box":
        b.add_box_collision(half_size=(size / 2).tolist(), density=density)
        b.add_box_visual(half_size=(size / 2).tolist(), material=color)
    else:
        pose = sapien.Pose(q=[0.7071068, 0, 0.7071068, 0])  # SAPIEN cylinders run along x; stand it up
        b.add_cylinder_collision(pose=pose, radius=float(size[0]), half_length=float(size[2] / 2), density=density)
        b.add_cylinder_visual(pose=pose, radius=float(size[0]), half_length=float(size[2] / 2), material=color)
    b.initial_pose = sapien.Pose(p=[0, 0, float(size[2] / 2) + 5.0])
    actor = b.build(name=name)
    return actor, mesh


def build_target_marker(scene, name: str = "target_marker"):
    """A visual-only disc marking the current place target (hidden from the depth cameras)."""
    b = scene.create_actor_builder()
    b.add_cylinder_visual(
        pose=sapien.Pose(q=[0.7071068, 0, 0.7071068, 0]), radius=0.05, half_length=0.002, material=(0.1, 0.8, 0.2)
    )
    b.initial_pose = sapien.Pose(p=[0, 0, -1])
    return b.build_kinematic(name=name)
