"""Depth panel: the two depth images (``fetch_head``, ``fetch_hand``) the policy saw at the last
decision (the newest frame of its context), or the current observation before any decision."""

from __future__ import annotations

import numpy as np

from workbench.data.episodes import DEPTH_KEYS

DISPLAY_PX = 192  # images are upsampled (nearest) to this many pixels per side for the page


def depth_to_rgb(depth: np.ndarray, max_depth: float, size: int = DISPLAY_PX) -> np.ndarray:
    """(H, W) metres -> (size, size, 3) uint8 viridis image, near = dark, far = yellow."""
    from matplotlib import colormaps

    d = np.clip(np.nan_to_num(np.asarray(depth, np.float32), nan=max_depth) / max_depth, 0.0, 1.0)
    rgb = (colormaps["viridis"](d)[..., :3] * 255).astype(np.uint8)
    rep = max(1, size // max(d.shape))
    return np.repeat(np.repeat(rgb, rep, axis=0), rep, axis=1)


class DepthPanel:
    def __init__(self, app, container):
        self.app = app
        server = app.server
        blank = np.zeros((DISPLAY_PX, DISPLAY_PX, 3), np.uint8)
        with container:
            self.caption = server.gui.add_markdown("*waiting for the first observation*")
            self.images = {k: server.gui.add_image(blank, label=k.replace("_", " "), format="png") for k in DEPTH_KEYS}
            self.legend = server.gui.add_html("")
        self._max_depth = 4.0
        app.session.add_listener(self)

    def _legend(self) -> str:
        from matplotlib import colormaps

        stops = ", ".join(
            "rgb({},{},{})".format(*(np.array(colormaps["viridis"](u)[:3]) * 255).astype(int))
            for u in np.linspace(0, 1, 6)
        )
        return (
            "<div style='font-size:0.85em'><div style='height:10px;border-radius:3px;"
            f"background:linear-gradient(90deg,{stops})'></div><div style='display:flex;"
            f"justify-content:space-between'><span>0 m</span><span>depth</span><span>{self._max_depth:g} m</span></div></div>"
        )

    def _show(self, frames: dict[str, np.ndarray], caption: str) -> None:
        for k, h in self.images.items():
            if k in frames:
                h.image = depth_to_rgb(frames[k], self._max_depth)
        self.caption.content = caption
        self.legend.content = self._legend()

    def on_scene_built(self, session) -> None:
        self._max_depth = float(getattr(session.env.unwrapped, "max_depth", 4.0))

    def on_state(self, session, state) -> None:
        if session.decision is None and state.obs and (state.t == 0 or not session.agent_ready):
            self._show(state.obs, f"current observation, t = {state.t} (no decision yet)")

    def on_decision(self, session, view) -> None:
        frames = {k: v[-1] for k, v in view.context.items() if k in DEPTH_KEYS}
        c = len(next(iter(view.context.values())))
        self._show(frames, f"what decision {view.number} saw at t = {view.t} (newest of its C = {c} frames)")
