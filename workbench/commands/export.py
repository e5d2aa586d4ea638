"""`workbench export`: the Export panel's files, headless (same builders, same <run>/exports/)."""

from __future__ import annotations

import socket
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

from workbench.presets import NUM_CANDIDATES
from workbench.vocabulary import DEFAULT_RUN_DIR, Aggregation, PageSelector, Task


@dataclass
class ExportArgs:
    """Write the candidates figure, the return figure, the return map (PNG, SVG, PDF; the map also as
    HTML with an iteration slider) or the 3D scene (HTML) of a run."""

    run_dir: Path = Path(DEFAULT_RUN_DIR)
    """Run folder (policy/, critic-*/, demos/); files go to <run-dir>/exports/."""
    what: Literal["candidates", "returns", "return-map", "scene"] = "candidates"
    """candidates: the first decision of an episode; returns: one demo's return targets; return-map: every
    demo's path coloured by its return target (needs `workbench data world-poses`); scene: 3D HTML."""
    name: str = ""
    """File stem (sanitised); default: the value of --what."""
    task: Task = "nav-pick-nav-place"
    """Task of the episode (candidates, scene)."""
    layout_seed: int = 0
    """Layout seed (candidates, scene; return-map: the demos of this layout)."""
    all_layouts: bool = False
    """return-map: every demo, each in its own house's frame, instead of one layout's."""
    label: Optional[str] = None
    """return-map: only the demos of this hidden behaviour label (a diagnostic filter)."""
    color_scale: Literal["log", "linear"] = "log"
    """return-map: colour scale of the return targets (log keeps the small far-from-reward targets visible)."""
    episode_seed: int = 0
    """Episode seed (candidates, scene)."""
    selector: PageSelector = "uncertainty"
    """Candidate selector (candidates, scene)."""
    num_candidates: int = NUM_CANDIDATES
    """K candidates of the decision (candidates, scene)."""
    decisions: int = 1
    """Decisions to run before exporting (1 = the one at the episode's start)."""
    aggregation: Aggregation = "uncertainty"
    """Critic folder critic-<aggregation> whose return files are drawn (returns)."""
    episode: int = -1
    """Demonstration id (returns); -1 = the first listed."""
    mode: Literal["line", "heatmap"] = "line"
    """Return figure style (returns)."""
    iteration: int = -1
    """Draw planning iterations 0..this one (returns; return-map: the PNG/SVG/PDF show the last); -1 = all."""
    device: str = "cpu"
    """Torch device of policy and critic."""


def _export_returns(args: ExportArgs, stem: str) -> list[Path]:
    from workbench.panels.export import export_returns_figure
    from workbench.panels.returns import load_episode_iterations, load_returns_data
    from workbench.reporting.figures import returns_figure

    data = load_returns_data(args.run_dir)
    if args.aggregation not in data.iterations:
        raise FileNotFoundError(f"{args.run_dir}/critic-{args.aggregation}/returns: no iter_*.npz (run train-critic)")
    demos = {d.episode_id: d for d in data.demos}
    eid = args.episode if args.episode >= 0 else (data.demos[0].episode_id if data.demos else -1)
    if eid not in demos:
        raise ValueError(f"--episode {args.episode}: not in {args.run_dir} (ids {sorted(demos)[:10]} ...)")
    its = [i for i in data.iterations[args.aggregation] if args.iteration < 0 or i <= args.iteration]
    per_it = load_episode_iterations(args.run_dir, args.aggregation, eid, its)
    if not per_it:
        raise ValueError(f"demo {eid} has no return targets in critic-{args.aggregation}")
    fig = returns_figure(per_it, eid, mode=args.mode, label=demos[eid].label, aggregation=args.aggregation)
    return export_returns_figure(fig, args.run_dir, stem)


def _export_return_map(args: ExportArgs, stem: str) -> list[Path]:
    from workbench.panels.export import export_return_map
    from workbench.reporting.return_map import build_return_map

    if args.aggregation == "none":
        raise ValueError("--aggregation none: the return map needs a critic's return files (uncertainty or softmax)")
    rmap = build_return_map(
        args.run_dir,
        args.aggregation,
        None if args.all_layouts else args.layout_seed,
        args.label,
        scale=args.color_scale,
    )
    if args.iteration >= 0:
        its = [i for i in rmap.iterations if i <= args.iteration]
        if not its:
            raise ValueError(
                f"--iteration {args.iteration}: critic-{args.aggregation} has iterations {rmap.iterations}"
            )
        rmap.iterations = its
    return export_return_map(rmap, rmap.iterations[-1], args.run_dir, stem)


def _export_with_scene(args: ExportArgs, stem: str) -> list[Path]:

    from workbench.panels.export import export_candidates, export_scene_html
    from workbench.panels.server import WorkbenchApp
    from workbench.panels.session import EpisodeSettings

    with socket.socket() as s:  # a private port for the throw-away server
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    app = WorkbenchApp(
        args.run_dir,
        port=port,
        device=args.device,
        num_candidates=args.num_candidates,
        selector=args.selector,
        settings=EpisodeSettings(args.task, args.layout_seed, args.episode_seed),
    )
    try:
        app.start()
        if not app.session.wait_ready(900):
            raise RuntimeError("the simulator did not start within 15 minutes")
        for _ in range(args.decisions - 1):
            app.session.call(lambda s: s.run_to_next_decision(), timeout=900)
        if args.what == "scene":
            return [export_scene_html(app.server, args.run_dir, stem)]
        view = app.session.decision
        if view is None:
            raise FileNotFoundError(f"{args.run_dir}: no decision to draw ({app.session.models.message})")
        return export_candidates(view, args.run_dir, stem)
    finally:
        app.stop()


def run(args: ExportArgs) -> None:
    from workbench.system.checks import check_run_dir

    check_run_dir(args.run_dir)
    if args.num_candidates < 1 or args.decisions < 1:
        raise ValueError("--num-candidates and --decisions must be >= 1")
    from workbench.panels.export import sanitize_name

    stem = sanitize_name(args.name or args.what, args.what)
    if args.what == "returns":
        paths = _export_returns(args, stem)
    elif args.what == "return-map":
        paths = _export_return_map(args, stem)
    else:
        paths = _export_with_scene(args, stem)
    for p in paths:
        print(f"wrote {p}")
