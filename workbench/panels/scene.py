"""The Scene panel: episode settings, transport buttons, camera presets and the live scene with the
target and object markers. The session it drives is :mod:`workbench.panels.session`, the mirror
of the SAPIEN scene :mod:`workbench.panels.mirror`."""

from __future__ import annotations

import numpy as np

from workbench.panels.mirror import SceneMirror
from workbench.panels.session import EpisodeSettings, SceneSession, SceneState
from workbench.vocabulary import TASKS


class ScenePanel:
    """Episode settings, transport buttons and the live scene (plus target/object markers)."""

    def __init__(self, app, container):
        self.app = app
        server = app.server
        self.mirror = SceneMirror(server)
        s = app.session.settings
        with container:
            with server.gui.add_folder("Episode"):
                self.task = server.gui.add_dropdown("Task", TASKS, initial_value=s.task)
                self.layout_seed = server.gui.add_number(
                    "Layout seed", s.layout_seed, min=0, step=1, hint="seeds >= 1,000,000 are unseen layouts"
                )
                self.episode_seed = server.gui.add_number("Episode seed", s.episode_seed, min=0, step=1)
                self.num_targets = server.gui.add_slider(
                    "Chained targets", 1, 5, 1, s.num_targets, hint="a new target after each success, no reset"
                )
                self.reset_btn = server.gui.add_button("Reset", icon="refresh", hint="apply the settings above")
            with server.gui.add_folder("Run"):
                self.play_btn = server.gui.add_button("Play", icon="player-play", color="green")
                self.pause_btn = server.gui.add_button("Pause", icon="player-pause")
                self.step_btn = server.gui.add_button(
                    "Step", icon="player-track-next", hint="execute the chosen chunk, stop at the next decision"
                )
                self.step1_btn = server.gui.add_button("Step 1 action", icon="chevron-right")
                self.info = server.gui.add_markdown("*starting ...*")
            self.camera = server.gui.add_button_group(
                "Camera", ["house", "robot", "top"], hint="aims this tab's camera (other tabs keep theirs)"
            )
        self.reset_btn.on_click(lambda _: app.session.submit("reset", self.current_settings()))
        self.play_btn.on_click(lambda _: app.session.submit("play"))
        self.pause_btn.on_click(lambda _: app.session.submit("pause"))
        self.step_btn.on_click(lambda _: app.session.submit("step"))
        self.step1_btn.on_click(lambda _: app.session.submit("step_action"))
        self.camera.on_click(lambda ev: ev.client is not None and app.aim_camera(ev.client, str(ev.target.value)))
        self._target = None
        app.session.add_listener(self)

    def current_settings(self) -> EpisodeSettings:
        return EpisodeSettings(
            task=str(self.task.value),
            layout_seed=int(self.layout_seed.value),
            episode_seed=int(self.episode_seed.value),
            num_targets=int(self.num_targets.value),
        )

    # listener hooks (worker thread)
    def on_scene_built(self, session: SceneSession) -> None:
        self.mirror.build(session.env.unwrapped)
        scene = self.app.server.scene
        u = session.env.unwrapped
        self._target = scene.add_icosphere(
            "/markers/target", radius=0.06, color=(30, 200, 80), opacity=0.45, position=tuple(u.target_world())
        )
        self._target_label = scene.add_label(
            "/markers/target/label", "target", position=(0.0, 0.0, 0.12), anchor="bottom-center"
        )
        self._object = scene.add_frame("/markers/object", show_axes=False, position=tuple(u.object_world()))
        self._object_label = scene.add_label(
            "/markers/object/label", "object", position=(0.0, 0.0, 0.1), anchor="bottom-center"
        )
        self._update_markers(session)
        self.app.set_initial_camera()
        returns = getattr(self.app, "returns_panel", None)  # built after this panel
        if returns is not None:
            returns.on_scene_built()

    def _update_markers(self, session: SceneSession) -> None:
        if self._target is not None:
            p = session.env.unwrapped.target_world()
            if np.abs(np.asarray(self._target.position) - p).max() > 1e-4:
                self._target.position = tuple(p)
        if getattr(self, "_object", None) is not None:
            p = session.env.unwrapped.object_world()
            if np.abs(np.asarray(self._object.position) - p).max() > 1e-3:
                self._object.position = tuple(p)

    def on_state(self, session: SceneSession, state: SceneState) -> None:
        if session.env is not None and self.mirror._nodes:
            self.mirror.update()
            self._update_markers(session)
        n = state.settings.num_targets
        self.info.content = (
            f"**t = {state.t}** · targets {state.targets_done}/{n} · "
            f"{'success' if state.success else ('finished' if state.finished else ('playing' if state.playing else 'paused'))}"
            f" · step {state.step_ms:.0f} ms"
        )
        self.app.set_status(state)
