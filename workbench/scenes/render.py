"""Pictures of a scene for people: a top-down map of the layout and the two depth views."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def draw_layout(ax, layout, base_pose=None, object_xy=None, target_xy=None, show_free=True) -> None:
    """Top-down schematic on a matplotlib axis: free-space map, walls, furniture, robot, object, target."""
    import matplotlib.patches as mpatches

    if show_free:
        inflated = layout.inflated()
        ax.imshow(
            ~inflated.T,
            origin="lower",
            extent=(0, inflated.shape[0] * 0.05, 0, inflated.shape[1] * 0.05),
            cmap="Greys_r",
            alpha=0.25,
            vmin=0,
            vmax=1,
        )
    for w in layout.walls:
        ax.add_patch(mpatches.Polygon(w.footprint(), color="0.25"))
    for r in layout.receptacles:
        ax.add_patch(mpatches.Polygon(r.box().footprint(), color="#8c5a2b"))
        ax.text(
            *r.center_xy, f"{r.name.split('_')[-1]}\n{r.height:.2f}m", ha="center", va="center", fontsize=6, color="w"
        )
    cab = layout.cabinet
    ax.add_patch(mpatches.Polygon(cab.box().footprint(), color="#5a6a7a"))
    ax.text(*cab.center_xy, f"drawer\n{cab.tray_height:.2f}m", ha="center", va="center", fontsize=6, color="w")
    if base_pose is not None:
        ax.add_patch(mpatches.Circle(base_pose[:2], 0.288, fill=False, color="tab:blue", lw=1.5))
        ax.arrow(
            base_pose[0],
            base_pose[1],
            0.4 * np.cos(base_pose[2]),
            0.4 * np.sin(base_pose[2]),
            head_width=0.1,
            color="tab:blue",
        )
    if object_xy is not None:
        ax.plot(*object_xy, "o", color="tab:red", ms=6, label="object")
    if target_xy is not None:
        ax.plot(*target_xy, "*", color="tab:green", ms=12, label="target")
    ax.set_xlim(-0.2, layout.extent[0] + 0.2)
    ax.set_ylim(-0.2, layout.extent[1] + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def render_scene_pngs(task: str, layout_seed: int, episode_seed: int, resolution: int, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from workbench.scenes.make import make_env

    env = make_env(task, layout_seed=layout_seed, obs_mode="depth", depth_resolution=resolution)
    try:
        obs, _ = env.reset(seed=episode_seed)
        u = env.unwrapped
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig, ax = plt.subplots(figsize=(7, 7))
        draw_layout(ax, u.layout, u.base_pose(), u.object_world()[:2], u.target_world()[:2])
        ax.set_title(f"{task}  layout {layout_seed}  episode {episode_seed}")
        ax.legend(loc="upper right", fontsize=8)
        fig.savefig(out, dpi=120, bbox_inches="tight")
        plt.close(fig)
        depth_path = out.with_name(out.stem + "_depth.png")
        fig, axes = plt.subplots(1, 2, figsize=(8, 4))
        for a, key in zip(axes, ("head_depth", "hand_depth")):
            im = a.imshow(obs[key][0].cpu().numpy(), cmap="viridis", vmin=0, vmax=u.max_depth)
            a.set_title(key)
            a.axis("off")
        fig.colorbar(im, ax=axes, label="depth [m]", shrink=0.8)
        fig.savefig(depth_path, dpi=120, bbox_inches="tight")
        plt.close(fig)
        return [out, depth_path]
    finally:
        env.close()
