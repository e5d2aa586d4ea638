"""The sensors of the home env beyond its state: the base's range scan and the two depth cameras.

The range scan is Fetch's real base laser, taken from PhysX raycasts (no rendering, well under a
millisecond: docs/benchmarks.md);
the depth cameras render through SAPIEN (on the CPU through lavapipe, the costly part of a step)
with the workbench's own depth-only shader pack (``depth_shader/``). ManiSkill's default pack,
"minimal", also shades colour: its fragment stage samples a BRDF table and an environment map, and
the renderer builds both the first time a process takes a picture, which lavapipe does in software
for seconds before the first observation of every process (every eval or rollout worker, every
test). The depth-only pack computes the camera-space position as "minimal" does and drops the same
transparent fragments, so the depth it gives is bit-identical; ``depth_shader="minimal"`` keeps the
old pack selectable (docs/benchmarks.md, "First observation of a process").
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import sapien
import torch
from mani_skill.render.shaders import PREBUILT_SHADER_CONFIGS, ShaderConfig

#: the project's depth-only camera shader pack (a SAPIEN shader folder)
DEPTH_ONLY_PACK = Path(__file__).with_name("depth_shader")
#: depth shader packs a home env renders with: the workbench's own, or ManiSkill's "minimal"
DEPTH_SHADERS = ("depth-only", "minimal")
#: the render target the depth is read from: millimetres as 16-bit integers, as "minimal" writes it
POSITION_FORMAT = "r16g16b16a16sint"


def depth_shader_config(name: str) -> ShaderConfig:
    """ManiSkill's camera shader config for the depth pack ``name`` (one of :data:`DEPTH_SHADERS`)."""
    if name not in DEPTH_SHADERS:
        raise ValueError(f"depth_shader must be one of {DEPTH_SHADERS}, got {name!r}")
    minimal = PREBUILT_SHADER_CONFIGS["minimal"]
    if name == "minimal":
        return minimal
    # ManiSkill sets the picture formats for its own packs only; the position target is read as
    # "minimal"'s is (the same texture, the same transform)
    sapien.render.set_picture_format("PositionSegmentation", POSITION_FORMAT)
    return ShaderConfig(
        shader_pack=str(DEPTH_ONLY_PACK),
        texture_names={"PositionSegmentation": ["position", "depth", "segmentation"]},
        texture_transforms={"PositionSegmentation": minimal.texture_transforms["PositionSegmentation"]},
    )


def range_scan(physx_system, base_pose: np.ndarray) -> np.ndarray:
    """Range scan (SCAN_BEAMS,) in metres from PhysX raycasts in a horizontal plane around the
    base, beam 0 straight ahead, counter-clockwise; no hit reads SCAN_RANGE_M."""
    from workbench.obs_spec import SCAN_BEAMS, SCAN_HEIGHT_M, SCAN_RANGE_M, SCAN_START_RADIUS_M

    x, y, yaw = base_pose
    out = np.full(SCAN_BEAMS, SCAN_RANGE_M, np.float32)
    reach = SCAN_RANGE_M - SCAN_START_RADIUS_M
    for i in range(SCAN_BEAMS):
        a = yaw + 2 * np.pi * i / SCAN_BEAMS
        d = np.array([np.cos(a), np.sin(a), 0.0])
        origin = np.array([x, y, SCAN_HEIGHT_M]) + SCAN_START_RADIUS_M * d
        hit = physx_system.raycast(origin, d, reach)
        if hit is not None:
            out[i] = SCAN_START_RADIUS_M + min(float(hit.distance), reach)
    return out


def render_depth(env) -> dict[str, torch.Tensor]:
    """Both depth cameras of a home env as float metres (B, R, R), clipped to ``env.max_depth``;
    "no hit" reads the maximum."""
    # capture and read depth only (the generic sensor path also reads colour in state modes)
    for obj in env._hidden_objects:
        obj.hide_visual()
    env.scene.update_render(update_sensors=True, update_human_render_cameras=False)
    env.capture_sensor_data()
    out = {}
    for cam, key in (("fetch_head", "head_depth"), ("fetch_hand", "hand_depth")):
        raw = env.scene.sensors[cam].get_obs(rgb=False, depth=True, position=False, segmentation=False)
        d = raw["depth"][..., 0].float() / 1000.0
        d = torch.where(d <= 0, torch.full_like(d, env.max_depth), d)
        out[key] = d.clamp(0, env.max_depth)
    return out
