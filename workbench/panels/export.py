"""Export panel: the candidates view and the return figure as PNG, SVG and PDF (matplotlib, see
:mod:`workbench.reporting.figures`), the 3D scene as a standalone HTML page (``server.scene.as_html()``),
all under ``<run>/exports/`` with sanitised file names. ``workbench export`` writes the same files
headless (:mod:`workbench.commands.export`)."""

from __future__ import annotations

import re
import time
from pathlib import Path

from workbench.system.atomic import atomic_write_text

MAX_NAME = 80
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def sanitize_name(name: str, default: str = "export") -> str:
    """A file stem safe in any folder: letters, digits, ``._-`` only (others become ``_``), no
    leading dots (no hidden files, no ``..``), at most 80 characters; ``default`` if nothing is left."""
    stem = _UNSAFE.sub("_", str(name)).strip("._-")
    stem = re.sub(r"_+", "_", stem)[:MAX_NAME].strip("._-")
    return stem or default


def exports_dir(run_dir: Path | str) -> Path:
    d = Path(run_dir) / "exports"
    d.mkdir(parents=True, exist_ok=True)
    return d


def export_candidates(view, run_dir: Path | str, name: str = "candidates") -> list[Path]:
    from workbench.reporting.figures import candidates_figure, save_figure

    return save_figure(candidates_figure(view), exports_dir(run_dir), sanitize_name(name, "candidates"))


def export_returns_figure(fig, run_dir: Path | str, name: str = "returns") -> list[Path]:
    from workbench.reporting.figures import save_figure

    return save_figure(fig, exports_dir(run_dir), sanitize_name(name, "returns"))


def export_return_map(
    rmap, iteration: int, run_dir: Path | str, name: str = "return_map", end_effector: bool = True
) -> list[Path]:
    """The return map at ``iteration`` as PNG, SVG and PDF, and every iteration in one HTML page
    with a slider (:func:`workbench.reporting.figures.return_map_html`)."""
    from workbench.reporting.figures import return_map_figure, return_map_html, save_figure

    stem = sanitize_name(name, "return_map")
    paths = save_figure(return_map_figure(rmap, iteration, end_effector), exports_dir(run_dir), stem)
    out = exports_dir(run_dir) / f"{stem}.html"
    atomic_write_text(out, return_map_html(rmap, end_effector))
    return paths + [out]


def export_scene_html(server, run_dir: Path | str, name: str = "scene") -> Path:
    """The current 3D scene (meshes, ghosts, markers) as one HTML file (the viser client inlined)."""
    html = server.scene.as_html()
    out = exports_dir(run_dir) / f"{sanitize_name(name, 'scene')}.html"
    atomic_write_text(out, html)
    return out


class ExportPanel:
    def __init__(self, app, container):
        self.app = app
        gui = app.server.gui
        with container:
            gui.add_markdown("Files go to `<run>/exports/`; names are sanitised (letters, digits, `._-`).")
            self.name = gui.add_text("Name prefix", "fig", hint="becomes <prefix>_candidates.pdf etc.")
            self.cand_btn = gui.add_button("Candidates → PNG / SVG / PDF", icon="chart-dots")
            self.ret_btn = gui.add_button("Returns → PNG / SVG / PDF", icon="chart-line")
            self.map_btn = gui.add_button(
                "Return map → PNG / SVG / PDF / HTML", icon="map", hint="the Returns tab's map filters and iteration"
            )
            self.scene_btn = gui.add_button("Scene → HTML", icon="cube")
            self.out = gui.add_markdown("")
        self.cand_btn.on_click(lambda _: self._guard(self.do_candidates))
        self.ret_btn.on_click(lambda _: self._guard(self.do_returns))
        self.map_btn.on_click(lambda _: self._guard(self.do_return_map))
        self.scene_btn.on_click(lambda _: self._guard(self.do_scene))

    def on_run_changed(self, run_dir: Path) -> None:
        self.out.content = ""

    def _stem(self, what: str) -> str:
        return sanitize_name(f"{self.name.value}_{what}", what)

    def _guard(self, fn) -> None:
        try:
            paths = fn()
        except (ValueError, OSError, RuntimeError) as exc:
            self.out.content = f"⚠️ {exc}"
            return
        if paths:
            listing = "\n".join(f"- `{p}`" for p in paths)
            self.out.content = f"wrote ({time.strftime('%H:%M:%S')}):\n{listing}"

    def do_candidates(self) -> list[Path]:
        view = self.app.session.decision
        if view is None:
            raise ValueError("no decision to export yet (needs a policy; press Step)")
        return export_candidates(view, self.app.run_dir, self._stem("candidates"))

    def do_returns(self) -> list[Path]:
        fig = self.app.returns_panel.current_figure()
        if fig is None:
            raise ValueError("no return figure to export (no return files in this run)")
        return export_returns_figure(fig, self.app.run_dir, self._stem("returns"))

    def do_return_map(self) -> list[Path]:
        panel = self.app.returns_panel
        rmap = panel.current_return_map()
        if rmap is None:
            raise ValueError(f"no return map: {panel.map_caption.content.lstrip('⚠️ ') or 'no return files'}")
        return export_return_map(
            rmap, panel.map_iteration(), self.app.run_dir, self._stem("return_map"), bool(panel.map_ee.value)
        )

    def do_scene(self) -> list[Path]:
        return [export_scene_html(self.app.server, self.app.run_dir, self._stem("scene"))]
