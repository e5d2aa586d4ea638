"""The SAPIEN scene mirrored into viser: every render body's meshes once, then only the nodes
whose pose changed."""

from __future__ import annotations

from typing import Any

import numpy as np

ROBOT_GREY = (198, 203, 210)  # Fetch's meshes are textured white; a light grey reads better
FLOOR_COLOR = (146, 143, 134)  # darker than walls and furniture tops, so paths read


def _entity_meshes(entity) -> list[tuple[tuple[int, int, int], np.ndarray, np.ndarray]]:
    """(colour, vertices, faces) per colour of one entity's render body, in the entity frame."""
    import sapien
    from mani_skill.utils.geometry.trimesh_utils import get_render_shape_meshes

    body = entity.find_component_by_type(sapien.render.RenderBodyComponent)
    if body is None:
        return []
    groups: dict[tuple, list] = {}
    for shape in body.render_shapes:
        mat = getattr(shape, "material", None)
        if mat is None and getattr(shape, "parts", None):
            mat = shape.parts[0].material
        rgb = tuple(int(round(255 * c)) for c in (mat.base_color[:3] if mat is not None else (0.8, 0.8, 0.8)))
        for m in get_render_shape_meshes(shape):
            groups.setdefault(rgb, []).append(m)
    out = []
    for rgb, meshes in groups.items():
        verts, faces, n = [], [], 0
        for m in meshes:
            verts.append(np.asarray(m.vertices, np.float32))
            faces.append(np.asarray(m.faces, np.uint32) + n)
            n += len(m.vertices)
        out.append((rgb, np.concatenate(verts), np.concatenate(faces)))
    return out


class SceneMirror:
    """Viser meshes for every render body of the env's SAPIEN scene under ``root``."""

    def __init__(self, server, root: str = "/world"):
        self.server = server
        self.root = root
        self._nodes: list[tuple[Any, Any, np.ndarray, np.ndarray]] = []
        self._robot_names: set[str] = set()

    def build(self, env_unwrapped) -> None:
        scene = self.server.scene
        scene.remove_by_name(self.root)
        self._nodes = []
        robot_links = {link.name for link in env_unwrapped.agent.robot.get_links()}
        sub = env_unwrapped.scene.sub_scenes[0]
        for i, entity in enumerate(sub.entities):
            parts = _entity_meshes(entity)
            if not parts:
                continue
            name = "".join(c if c.isalnum() or c in "_-" else "_" for c in entity.name) or "entity"
            pose = entity.pose
            frame = scene.add_frame(f"{self.root}/{i:03d}_{name}", show_axes=False, position=pose.p, wxyz=pose.q)
            for j, (rgb, verts, faces) in enumerate(parts):
                if entity.name in robot_links and rgb == (255, 255, 255):
                    rgb = ROBOT_GREY
                if "ground" in entity.name:
                    rgb = FLOOR_COLOR
                scene.add_mesh_simple(
                    f"{self.root}/{i:03d}_{name}/m{j}",
                    verts,
                    faces,
                    color=rgb,
                    flat_shading=False,
                    cast_shadow=False,
                    receive_shadow="ground" in entity.name,
                )
            self._nodes.append((entity, frame, np.array(pose.p, np.float64), np.array(pose.q, np.float64)))

    def update(self) -> int:
        """Move the nodes whose body moved; returns how many moved."""
        moved = 0
        with self.server.atomic():
            for n, (entity, frame, p_old, q_old) in enumerate(self._nodes):
                pose = entity.pose
                p, q = np.asarray(pose.p, np.float64), np.asarray(pose.q, np.float64)
                if np.abs(p - p_old).max() > 1e-5 or np.abs(q - q_old).max() > 1e-5:
                    frame.position = p
                    frame.wxyz = q
                    self._nodes[n] = (entity, frame, p, q)
                    moved += 1
        return moved
