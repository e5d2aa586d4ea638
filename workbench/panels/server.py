"""The workbench app: one viser server, one shared :class:`SceneSession`, one tab per panel.

Every browser tab sees the same run and the same simulation (the GUI is the server's, shared by
all clients); each tab keeps its own camera. The server binds 127.0.0.1 unless told otherwise
(reach it with ``ssh -L 8080:localhost:8080``). Run folders typed into the page must lie inside
``runs/``; a folder given on the command line is trusted as is.
"""

from __future__ import annotations

import contextlib
import threading
import time
from pathlib import Path

import numpy as np

from workbench.panels.boot_page import BootPage, client_index, serve_from
from workbench.panels.session import EpisodeSettings, SceneSession, SceneState
from workbench.presets import NUM_CANDIDATES

RUNS_ROOT = Path("runs")


def check_run_dir(
    requested: Path | str, cli_run_dir: Path | str | None = None, runs_root: Path | str = RUNS_ROOT
) -> Path:
    """The run folder to open: the one given on the command line, or one inside ``runs_root``
    (symlinks resolved, so ``runs/x -> /etc`` does not get out). The *resolved* path is returned:
    a symlink re-pointed after the check cannot send later writes elsewhere. The folder must
    exist: a visitor opens runs, never creates folders. Raises a one-line ValueError."""
    req = Path(requested).expanduser()
    target = req.resolve()
    if cli_run_dir is not None and target == Path(cli_run_dir).expanduser().resolve():
        return target
    root = Path(runs_root).resolve()
    if target == root or root not in target.parents:
        raise ValueError(
            f"run folder {str(requested)!r} is outside {runs_root}/ (only folders given on the "
            "command line may be elsewhere)"
        )
    if not target.is_dir():
        raise ValueError(
            f"run folder {str(requested)!r}: no such folder under {runs_root}/ "
            "(create runs with `workbench collect` or `workbench serve --run-dir`)"
        )
    return target


def candidates_camera(
    base_pose: np.ndarray, points: np.ndarray | None, fov_deg: float = 50.0
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(position, look_at) framing the robot and ``points`` (the ghost paths, world xyz) from
    behind the robot, ~40 degrees above the floor, at the distance where their bounding sphere
    fills the view (at least 1.4 m, so an arm-sized chunk is not seen from a few centimetres)."""
    bx, by, yaw = (float(v) for v in base_pose[:3])
    pts = np.array([[bx, by, 0.0], [bx, by, 1.1]])  # the robot, floor to head
    if points is not None and len(points):
        pts = np.concatenate([pts, np.asarray(points, float)])
    lo, hi = pts.min(0), pts.max(0)
    centre = (lo + hi) / 2
    radius = max(float(np.linalg.norm(hi - lo)) / 2, 0.35)
    dist = max(radius / np.tan(np.radians(fov_deg) / 2) * 1.15, 1.4)
    elev = np.radians(40.0)
    back = np.array([-np.cos(yaw), -np.sin(yaw)])
    pos = (
        centre[0] + dist * np.cos(elev) * back[0],
        centre[1] + dist * np.cos(elev) * back[1],
        centre[2] + dist * np.sin(elev),
    )
    return tuple(float(v) for v in pos), tuple(float(v) for v in centre)


class WorkbenchApp:
    """Build the page around a run folder. ``start()`` returns once the server listens; the
    simulator starts in the background (the page shows its progress)."""

    def __init__(
        self,
        run_dir: Path | str,
        host: str = "127.0.0.1",
        port: int = 8080,
        device: str = "cpu",
        num_candidates: int = NUM_CANDIDATES,
        selector: str = "uncertainty",
        runs_root: Path | str = RUNS_ROOT,
        settings: EpisodeSettings | None = None,
        workbench_exe: str | None = None,
        verbose: bool = False,
    ):
        import viser

        self.cli_run_dir = Path(run_dir)
        self.run_dir = Path(run_dir)
        self.runs_root = Path(runs_root)
        self.host, self.port = host, port
        # a status banner the browser paints before viser's client has booted (boot_page.py)
        try:
            self.boot_page: BootPage | None = BootPage(client_index(), str(self.run_dir), self._status_text(None))
        except (OSError, ValueError):
            self.boot_page = None
        with serve_from(self.boot_page.root) if self.boot_page is not None else contextlib.nullcontext():
            self.server = viser.ViserServer(host=host, port=port, label="workbench", verbose=verbose)
        # "fixed" docks the panel at the right edge (viser 1.1 deprecates the word, not the layout);
        # with the floating panel Playwright's clicks on the tabs never complete
        self.server.gui.configure_theme(
            control_layout="fixed",
            control_width="large",
            show_logo=False,
            show_share_button=False,
            brand_color=(60, 110, 190),
        )
        self.server.scene.set_up_direction("+z")
        self.session = SceneSession(
            self.run_dir, device=device, num_candidates=num_candidates, selector=selector, settings=settings
        )
        self._status_lock = threading.Lock()
        self._last_state: SceneState | None = None
        self._build_page(workbench_exe)
        self.server.on_client_connect(self._on_connect)

    # ------------------------------------------------------------------ page
    def _build_page(self, workbench_exe: str | None) -> None:
        from workbench.panels.candidates import CandidatesPanel
        from workbench.panels.depth import DepthPanel
        from workbench.panels.episodes import EpisodesPanel
        from workbench.panels.export import ExportPanel
        from workbench.panels.jobs import JobsPanel
        from workbench.panels.returns import ReturnsPanel
        from workbench.panels.scene import ScenePanel

        gui = self.server.gui
        gui.add_markdown("### Implicit-behaviour workbench")
        self.status = gui.add_markdown(self._status_text(None))
        with gui.add_folder("Run folder", expand_by_default=False):
            self.run_text = gui.add_text(
                "Run folder", str(self.run_dir), hint="inside runs/ (or the one given with --run-dir)"
            )
            self.run_open = gui.add_button("Open run", icon="folder-open")
            self.run_msg = gui.add_markdown("")
        self.run_open.on_click(lambda _: self.open_run(self.run_text.value))
        tabs = gui.add_tab_group()
        self.scene_panel = ScenePanel(self, tabs.add_tab("Scene", icon="home"))
        self.candidates_panel = CandidatesPanel(self, tabs.add_tab("Candidates", icon="route"))
        self.depth_panel = DepthPanel(self, tabs.add_tab("Depth", icon="photo"))
        self.returns_panel = ReturnsPanel(self, tabs.add_tab("Returns", icon="chart-line"))
        self.episodes_panel = EpisodesPanel(self, tabs.add_tab("Episodes", icon="list-details"))
        self.jobs_panel = JobsPanel(self, tabs.add_tab("Jobs", icon="player-play"), workbench_exe=workbench_exe)
        self.export_panel = ExportPanel(self, tabs.add_tab("Export", icon="download"))

    def _status_text(self, state: SceneState | None) -> str:
        run = f"`{self.run_dir}`"
        if state is None:
            return f"{run} · starting the simulator ..."
        m = self.session.models
        pol = "policy ✓" if m.policy is not None else "policy ✗"
        cri = ("critic " + "/".join(m.critics)) if m.critics else "critic ✗"
        d = self.session.decision
        dec = f" · decision {d.number} ({d.selector}, #{d.chosen})" if d is not None else ""
        s = state.settings
        drv = f" · **driven by the {state.driver}**" if state.driver else ""
        line = (
            f"{run} · {pol} · {cri}{drv} · {s.task} L{s.layout_seed}/E{s.episode_seed} · t {state.t}"
            f" · targets {state.targets_done}/{s.num_targets}{dec}"
        )
        if state.message:
            line += f"  \n<small>{state.message}</small>"
        return line

    def set_status(self, state: SceneState) -> None:
        self._last_state = state
        self.status.content = self._status_text(state)
        if self.boot_page is not None:
            self.boot_page.set_status(self.status.content, run=str(self.run_dir))

    def open_run(self, path: str) -> None:
        try:
            run = check_run_dir(path, self.cli_run_dir, self.runs_root)
        except ValueError as exc:
            self.run_msg.content = f"⚠️ {exc}"
            return
        self.run_dir = run
        self.run_msg.content = f"opened `{run}`"
        self.session.submit("reload_models", run)
        for panel in (self.returns_panel, self.episodes_panel, self.jobs_panel, self.export_panel):
            panel.on_run_changed(run)

    def _on_connect(self, client) -> None:
        if self.session.env is not None:  # before the first build, initial_camera takes over once it is set
            self.aim_camera(client, "house")

    def camera_pose(self, view: str = "house") -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(position, look_at) of a camera view, world frame (+z up):

        * ``house``: the whole layout from the south, about 55 degrees above the floor, aimed a
          little towards the robot so it is never at the edge (the default view of every tab);
        * ``robot``: behind and above the robot, looking along its heading (ghosts in front);
        * ``top``: nearly straight down on the robot (ghosts are never hidden by walls);
        * ``candidates``: working distance on the robot and the last decision's K ghost paths
          (:func:`candidates_camera`; the Candidates tab frames it at the first decision).
        """
        bx, by, yaw = (float(v) for v in self.session.state.base_pose[:3])
        if view == "candidates":
            d = self.candidates_panel.view
            return candidates_camera(
                np.array([bx, by, yaw]),
                None if d is None else np.concatenate([d.base_paths.reshape(-1, 3), d.ee_paths.reshape(-1, 3)]),
            )
        if view == "house" and self.session.env is not None:
            ex, ey = (float(v) for v in self.session.env.unwrapped.layout.extent[:2])
            size = max(ex, ey)
            lx, ly = 0.75 * ex / 2 + 0.25 * bx, 0.75 * ey / 2 + 0.25 * by
            return (lx, ly - 0.62 * size, 0.95 * size), (lx, ly + 0.04 * size, 0.0)
        if view == "robot":
            hx, hy = np.cos(yaw), np.sin(yaw)
            return (bx - 1.9 * hx, by - 1.9 * hy, 2.1), (bx + 0.7 * hx, by + 0.7 * hy, 0.35)
        return (bx, by - 0.9, 4.0), (bx, by, 0.2)

    def aim_camera(self, client, view: str = "house") -> None:
        """Point one tab's camera (other tabs keep theirs); see :meth:`camera_pose`."""
        try:
            pos, look = self.camera_pose(view)
            with client.atomic():
                client.camera.up_direction = (0.0, 0.0, 1.0)
                client.camera.position = pos
                client.camera.look_at = look
        except Exception:  # noqa: BLE001 - a camera hint is not worth failing a connection for
            pass

    def set_initial_camera(self) -> None:
        """New tabs (and the client's "reset view") start at the house view."""
        pos, look = self.camera_pose("house")
        cam = self.server.initial_camera
        cam.up = (0.0, 0.0, 1.0)
        cam.position = pos
        cam.look_at = look

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> "WorkbenchApp":
        self.session.start()
        return self

    #: the address to print instead of the server's own (set behind a token gate)
    public_url: str | None = None

    def url(self) -> str:
        return self.public_url or f"http://{self.host}:{self.server.get_port()}"

    def serve_forever(self) -> None:
        print(f"workbench: serving {self.run_dir} at {self.url()} (ctrl-c to stop)", flush=True)
        started = time.time()

        def announce_scene() -> None:  # a user (and benchmarks/ui_latency.py) sees when the scene is up
            if self.session.wait_ready(3600):
                print(f"workbench: scene ready ({time.time() - started:.1f} s after the page)", flush=True)

        threading.Thread(target=announce_scene, daemon=True, name="announce-scene").start()
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()

    def stop(self) -> None:
        self.jobs_panel.stop()
        self.session.stop()
        self.server.stop()
        if self.boot_page is not None:
            self.boot_page.close()
