"""Cheap depth observations on the CPU: a low-poly Fetch for the depth cameras.

Why: on Mesa lavapipe (SAPIEN's ``sapien_cpu`` render backend) a depth frame costs in
proportion to the triangles it draws, not its pixels. Fetch's stock visual meshes have ~128k
triangles, the whole home scene ~1k, so Fetch is nearly all of a frame's cost (docs/benchmarks.md,
"Timings behind the presets and defaults"). ``robot_uids="fetch_lowpoly"`` loads the
same robot -- identical links, joints, collision meshes, controllers and cameras, so physics and
actions are bit-identical -- whose *visual* meshes are quadric-decimated copies of the stock ones.
Depth images stay within 1 cm of the stock robot's (``benchmarks/depth_accuracy.py``).

Use::

    import workbench.scenes.fast_render  # registers the agent
    env = make_env("pick", robot_uids=fast_render.LOWPOLY_UID)

The decimated meshes and a URDF pointing at them are generated once into a cache directory
(``$WORKBENCH_CACHE`` or ``~/.cache/workbench``, under ``fetch_lowpoly/<key>``), keyed by the
source URDF, the decimation settings and the simplifier's version; generation is deterministic
and written to a temporary directory that is renamed into place, so concurrent processes never
see a half-written cache. Colours are flat (textures are dropped): the variant is for depth.

:func:`lavapipe_env` gives the environment variables for the lavapipe rasteriser threads
(``LP_NUM_THREADS``); they take effect only in a process that has not started Vulkan yet, so
set them in worker processes before importing sapien.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from mani_skill import PACKAGE_ASSET_DIR
from mani_skill.agents.registration import register_agent
from mani_skill.agents.robots.fetch import Fetch

LOWPOLY_UID = "fetch_lowpoly"
STOCK_URDF = Path(PACKAGE_ASSET_DIR) / "robots" / "fetch" / "fetch.urdf"
#: bump when the generated files change meaning, so old caches are not reused
CACHE_FORMAT = 2


@dataclass(frozen=True)
class DecimationConfig:
    """How far each visual mesh is simplified."""

    face_fraction: float = 0.04  # keep this fraction of each mesh's triangles ...
    min_faces: int = 400  # ... but never fewer than this; meshes this small are kept whole
    #: simplifier calls at most per mesh: at a low aggressiveness one call can stop short of the
    #: target (base_link 2695 faces for a 1199 target); 3 passes reach it but cost depth accuracy
    #: (robot pixels within 1 cm 99.2% -> 96.7%, hand camera 99.8% -> 99.0%), so one by default
    passes: int = 1
    aggressiveness: float = 3.0  # fast_simplification ``agg``: lower keeps shape better (7 was visibly worse)
    #: mesh file stems kept whole (none by default: keeping the gripper and fingers whole, 4.7k more
    #: triangles, did not change the depth error, which sits on the arm and body links)
    keep_whole: tuple[str, ...] = ()


def decimation_config(
    face_fraction: float | None = None, aggressiveness: float | None = None, keep_whole: tuple[str, ...] | None = None
) -> DecimationConfig:
    """The default :class:`DecimationConfig` with the given fields replaced (None keeps the default)."""
    base = DecimationConfig()
    cfg = DecimationConfig(
        face_fraction=base.face_fraction if face_fraction is None else float(face_fraction),
        min_faces=base.min_faces,
        passes=base.passes,
        aggressiveness=base.aggressiveness if aggressiveness is None else float(aggressiveness),
        keep_whole=base.keep_whole if keep_whole is None else tuple(keep_whole),
    )
    if not 0 < cfg.face_fraction <= 1:
        raise ValueError(f"face_fraction must be in (0, 1], got {cfg.face_fraction}")
    if cfg.aggressiveness < 0:
        raise ValueError(f"aggressiveness must be >= 0, got {cfg.aggressiveness}")
    return cfg


def cache_root() -> Path:
    return Path(os.environ.get("WORKBENCH_CACHE", Path.home() / ".cache" / "workbench"))


def _cache_key(config: DecimationConfig) -> str:
    import fast_simplification

    h = hashlib.sha256()
    h.update(STOCK_URDF.read_bytes())
    h.update(repr((CACHE_FORMAT, sorted(asdict(config).items()), fast_simplification.__version__)).encode())
    return h.hexdigest()[:16]


def load_visual_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V,3) float64 and triangles (F,3) int64 of a mesh file exactly as SAPIEN loads it
    for rendering (its loader applies the file's units and node transforms), all parts merged
    and duplicate vertices welded (SAPIEN hands out one vertex per triangle corner)."""
    import sapien

    shape = sapien.render.RenderShapeTriangleMesh(str(path))
    verts, tris, offset = [], [], 0
    for part in shape.parts:
        v = np.asarray(part.vertices, dtype=np.float64)
        verts.append(v)
        tris.append(np.asarray(part.triangles, dtype=np.int64) + offset)
        offset += len(v)
    v = np.concatenate(verts)
    f = np.concatenate(tris)
    uniq, inverse = np.unique(v, axis=0, return_inverse=True)
    f = inverse.reshape(-1)[f]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    return uniq, f[keep]


def decimate(verts: np.ndarray, faces: np.ndarray, config: DecimationConfig) -> tuple[np.ndarray, np.ndarray]:
    """Quadric edge-collapse simplification to ``config.face_fraction`` of the faces."""
    import fast_simplification

    target = max(config.min_faces, int(round(config.face_fraction * len(faces))))
    if len(faces) <= target:
        return verts, faces
    v, f = verts, faces.astype(np.int32)
    # further passes restart the simplifier on its own result (see DecimationConfig.passes)
    for _ in range(config.passes):
        if len(f) <= 1.1 * target:
            break
        v, f = fast_simplification.simplify(v, f, target_count=target, agg=config.aggressiveness)
        f = np.asarray(f, dtype=np.int32)
    return np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)


def write_binary_stl(path: Path, verts: np.ndarray, faces: np.ndarray) -> None:
    tri = verts[faces].astype(np.float32)  # (F, 3, 3)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    record = np.zeros(len(faces), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    record["n"] = normals
    record["v"] = tri
    with open(path, "wb") as fh:
        fh.write(b"workbench low-poly visual mesh".ljust(80, b"\0"))
        fh.write(np.uint32(len(faces)).tobytes())
        fh.write(record.tobytes())


def _generate(out_dir: Path, config: DecimationConfig) -> dict[str, tuple[int, int]]:
    """Write the decimated meshes, the URDF (visuals -> decimated meshes, collisions -> the stock
    files by absolute path) and the SRDF (collision filtering) into ``out_dir``."""
    src_dir = STOCK_URDF.parent
    tree = ET.parse(STOCK_URDF)
    (out_dir / "meshes").mkdir(parents=True)
    done: dict[str, str] = {}
    counts: dict[str, tuple[int, int]] = {}
    for kind in ("visual", "collision"):
        for node in tree.getroot().iter(kind):
            for mesh in node.iter("mesh"):
                src = (src_dir / mesh.get("filename")).resolve()
                if kind == "collision":
                    mesh.set("filename", str(src))
                    continue
                if str(src) not in done:
                    v, f = load_visual_mesh(src)
                    v2, f2 = (v, f) if src.stem in config.keep_whole else decimate(v, f, config)
                    name = f"meshes/{src.stem}_visual_lowpoly.stl"
                    write_binary_stl(out_dir / name, v2, f2)
                    done[str(src)] = name
                    counts[src.name] = (len(f), len(f2))
                mesh.set("filename", done[str(src)])
    tree.write(out_dir / STOCK_URDF.name, encoding="utf-8", xml_declaration=True)
    shutil.copyfile(STOCK_URDF.with_suffix(".srdf"), out_dir / STOCK_URDF.with_suffix(".srdf").name)
    return counts


def lowpoly_fetch_urdf(config: DecimationConfig = DecimationConfig()) -> Path:
    """Path of the low-poly Fetch URDF, generating the cache entry on first use."""
    final = cache_root() / "fetch_lowpoly" / _cache_key(config)
    urdf = final / STOCK_URDF.name
    if urdf.is_file():
        return urdf
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".tmp-", dir=final.parent))
    try:
        _generate(tmp, config)
        try:
            os.rename(tmp, final)
        except OSError:
            if not urdf.is_file():  # not a concurrent writer that won the race: a real failure
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return urdf


@register_agent()
class FetchLowPoly(Fetch):
    """Fetch with decimated visual meshes (same physics, controllers and cameras as ``fetch``)."""

    uid = LOWPOLY_UID
    decimation = DecimationConfig()

    @property
    def urdf_path(self) -> str:  # generated lazily: importing this module stays cheap
        return str(lowpoly_fetch_urdf(self.decimation))


def lavapipe_env(threads: int) -> dict[str, str]:
    """Environment for lavapipe with ``threads`` rasteriser threads (0 = rasterise in the
    submitting thread). Must be in the environment before the process initialises Vulkan."""
    if threads < 0:
        raise ValueError(f"lavapipe threads must be >= 0, got {threads}")
    return {"LP_NUM_THREADS": str(int(threads))}


# ---------------------------------------------------------------------------------- checking depth
DEPTH_KEYS = ("head_depth", "hand_depth")


def random_robot_state(env, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
    """A robot configuration for checking renders: (base x, y, yaw; 7 arm joints; finger opening).

    Half the bases stay at the episode's start (facing furniture, object in view), half are
    anywhere free; arms are uniform within the joint limits (roll joints in [-pi, pi]) or a
    perturbed tucked/carry pose, which is where the arm fills the head camera's view."""
    from workbench.scenes.home_env import ARM_CARRY, ARM_TUCKED

    u = env.unwrapped
    base = u.base_pose() if rng.random() < 0.5 else u.layout.sample_free_pose(rng)
    limits = u.agent.robot.get_qlimits()[0][u._arm_idx].cpu().numpy().astype(np.float64)
    lo, hi = np.clip(limits[:, 0], -np.pi, np.pi), np.clip(limits[:, 1], -np.pi, np.pi)
    if rng.random() < 0.5:
        arm = rng.uniform(lo, hi)
    else:
        arm = np.clip((ARM_TUCKED if rng.random() < 0.5 else ARM_CARRY) + rng.normal(0, 0.35, 7), lo, hi)
    return np.asarray(base, dtype=np.float64), arm, float(rng.uniform(0.0, 0.05))


def set_robot_state(env, state: tuple[np.ndarray, np.ndarray, float]) -> None:
    base, arm, gripper = state
    env.unwrapped.set_robot(base, arm, gripper)


def depth_images(env) -> dict[str, np.ndarray]:
    """Both depth cameras of the current state as (R, R) float metres."""
    return {k: v[0].cpu().numpy() for k, v in env.unwrapped.render_depth().items()}


def robot_pixel_masks(env) -> dict[str, np.ndarray]:
    """Per camera, the pixels where the robot is what the camera sees: the depth changes when the
    robot's visuals are hidden (one extra render, cheap because the robot is what costs)."""
    import sapien

    u = env.unwrapped
    bodies = [
        link._objs[0].entity.find_component_by_type(sapien.render.RenderBodyComponent) for link in u.agent.robot.links
    ]
    bodies = [b for b in bodies if b is not None]
    shown = depth_images(env)
    old = [b.visibility for b in bodies]
    try:
        for b in bodies:
            b.visibility = 0.0
        hidden = depth_images(env)
    finally:
        for b, v in zip(bodies, old):
            b.visibility = v
    return {k: np.abs(shown[k] - hidden[k]) > 1e-6 for k in shown}


def visual_triangle_counts(env) -> dict[str, int]:
    """Triangles drawn per robot link, and ``"scene"`` for everything else (what a frame costs)."""
    import sapien

    u = env.unwrapped
    robot = {link._objs[0].entity: link.name for link in u.agent.robot.links}
    counts: dict[str, int] = {"scene": 0}
    for entity in u.scene.sub_scenes[0].entities:
        body = entity.find_component_by_type(sapien.render.RenderBodyComponent)
        if body is None:
            continue
        n = 0
        for shape in body.render_shapes:
            if isinstance(shape, sapien.render.RenderShapeTriangleMesh):
                n += sum(len(p.triangles) for p in shape.parts)
            else:  # primitives: SAPIEN tessellates them, count them as a box
                n += 12
        key = robot.get(entity, "scene")
        counts[key] = counts.get(key, 0) + n
    return counts
