"""The real page in a real browser: Playwright driving Debian's chromium (SwiftShader WebGL).

One server for the whole module (building the SAPIEN scene is the slow part), on a tiny but real
run: synthetic demonstrations in the on-disk format, a flow-matching policy trained a few steps
on them and a critic trained with two planning iterations. Checks: the page loads and shows the
scene, "Step" produces a new decision with new candidates, the selector toggle moves the
highlighted chunk, the Export tab writes the figure files and the scene HTML, and a run without
checkpoints still opens with the smoke-pipeline button while the oracle expert drives the robot.
Screenshots go to test-artifacts/.

Slow machines: SwiftShader renders WebGL on the CPU, and at the page's native resolution one
frame of the scene took 1-5 s on 2 shared cores (load 8-10), which made every Playwright click
(it waits for animation frames) take 20-40 s. The interaction tests therefore load the page with
viser's ``?fixedDpr=0.25`` (a quarter-resolution WebGL drawing buffer; the page, its layout and
its CSS sizes are unchanged; measured: clicks 0.6 s), and every wait is a generous explicit wait
for the condition itself (``WAIT_S``), never a sleep. The screenshots are taken by a second page
at native size, its 3D view at half resolution (``?fixedDpr=0.5``), one page load for every tab;
that load is also the one the banner test watches, and the page is frozen between screenshots
(an open page redraws its scene at every scene update; what the two save: docs/benchmarks.md,
"The test suite").
"""

from __future__ import annotations

import json
import socket
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from spec_keys import with_spec_keys

from workbench.panels.headless import CHROMIUM, CHROMIUM_FLAGS

ARTIFACTS = Path(__file__).resolve().parents[1] / "test-artifacts"
RES = 32  # depth resolution of the tiny run (the env renders what the policy was trained on)
WAIT_S = 240  # every wait for the page; generous: a loaded 2-core machine renders WebGL in software
INTERACTIVE_QUERY = "?fixedDpr=0.25"  # see the module docstring
#: screenshots: the page at its native size, the 3D drawing buffer at half resolution (a quarter of
#: the software-WebGL work of a native frame; text and panels are the browser's own, at full size)
SCREENSHOT_QUERY = "?fixedDpr=0.5"


def make_tiny_run(run_dir: Path, seed: int = 0, num_episodes: int = 6, length: int = 20, res: int = RES) -> Path:
    """A small real run: synthetic demos, a policy trained 5 steps, a critic (uncertainty) with
    2 planning iterations. About 10 s on 2 cores."""
    import torch

    from workbench.data.demos import load_episodes, write_episodes
    from workbench.data.episodes import Episode
    from workbench.data.samples import build_sample_index, gather
    from workbench.models.critic import CriticConfig
    from workbench.models.policy import FlowMatchingPolicy, FlowPolicyConfig, save_policy_checkpoint
    from workbench.models.train_critic import train_critic

    torch.set_num_threads(2)
    rng = np.random.default_rng(seed)
    behaviours = ["nav_to_pick", "pick", "nav_to_place", "place"]
    eps, labels = [], []
    for e in range(num_episodes):
        t = length + int(rng.integers(0, 12))
        obs = {
            "object_pos": rng.normal(size=(t + 1, 3)),
            "target_pos": rng.normal(size=(t + 1, 3)),
            "arm_qpos": rng.normal(scale=0.3, size=(t + 1, 7)),
            "is_grasped": (rng.random((t + 1, 1)) > 0.5) * 1.0,
            "head_depth": rng.uniform(0.3, 4.0, (t + 1, res, res)),
            "hand_depth": rng.uniform(0.1, 2.0, (t + 1, res, res)),
        }
        obs = with_spec_keys({k: v.astype(np.float32) for k, v in obs.items()})
        rewards = np.zeros(t, np.float32)
        rewards[-1] = float(e % 2 == 0)
        eps.append(Episode(obs, np.clip(rng.normal(scale=0.5, size=(t, 10)), -1, 1).astype(np.float32), rewards, e))
        labels.append(behaviours[e % len(behaviours)])
    path = write_episodes(
        Path(run_dir) / "demos" / "trajectory.depth.pd_joint_delta_pos.physx_cpu.h5",
        eps,
        labels,
        episode_meta=[{"layout_seed": 0}] * len(eps),
    )
    write_world_poses(path, eps, rng)
    eps = load_episodes(path)
    cfg = FlowPolicyConfig(
        d_model=32, num_heads=2, cnn_channels=(8, 16), denoiser_layers=1, integration_steps=4, depth_shape=(res, res)
    )
    torch.manual_seed(seed)
    policy = FlowMatchingPolicy(cfg)
    policy.fit_normalization(eps)
    index = build_sample_index(eps, context=cfg.context, horizon=cfg.horizon)
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-3)
    for _ in range(5):
        b = gather(eps, index, rng.choice(len(index), 8))
        loss = policy.loss(
            {"obs": {k: torch.as_tensor(v) for k, v in b["obs"].items()}, "actions": torch.as_tensor(b["actions"])}
        )
        opt.zero_grad()
        loss.backward()
        opt.step()
    save_policy_checkpoint(Path(run_dir) / "policy", policy.eval(), step=5)
    ccfg = CriticConfig(
        d_model=16,
        hidden_dim=32,
        cnn_channels=(8, 16),
        iterations=2,
        epochs_per_iteration=1,
        num_candidates=4,
        mc_passes=2,
        batch_size=64,
        value_batch_size=64,
        depth_shape=(res, res),
    )
    train_critic(eps, policy, ccfg, Path(run_dir) / "critic-uncertainty", progress=False)
    return Path(run_dir)


def write_world_poses(path: Path, eps, rng) -> None:
    """World poses of the synthetic demos (what `workbench data world-poses` writes for collected
    ones): random walks across layout 0's house, the scene the page opens."""
    from workbench.data.world_poses import layout_file

    arrays = {}
    for ep in eps:
        n = ep.length + 1
        xy = np.array([2.0, 2.0]) + np.cumsum(rng.normal(scale=0.08, size=(n, 2)), 0)
        base = np.column_stack([xy, np.linspace(0, 1, n)]).astype(np.float32)
        arrays[f"base_{ep.episode_id}"] = base
        arrays[f"tcp_{ep.episode_id}"] = np.column_stack([xy + 0.3, np.full(n, 0.8)]).astype(np.float32)
        arrays[f"error_{ep.episode_id}"] = np.float32(0.0)
    out = layout_file(path, 0)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez(out, **arrays)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    if not CHROMIUM.exists():
        pytest.skip("/usr/bin/chromium missing (apt-get install chromium)")
    pytest.importorskip("playwright.sync_api", reason="playwright missing (pip install playwright)")
    from workbench.panels.server import WorkbenchApp

    root = tmp_path_factory.mktemp("ui")
    run = make_tiny_run(root / "runs" / "tiny")
    (root / "runs" / "empty").mkdir()
    app = WorkbenchApp(run, port=_free_port(), runs_root=root / "runs").start()
    assert app.session.wait_ready(600), "scene session did not start"
    assert app.session.decision is not None, app.session.state.message
    yield app
    app.stop()


@pytest.fixture(scope="module")
def browser(app):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_FLAGS, headless=True)
        yield browser
        browser.close()


@pytest.fixture(scope="module")
def page(app, browser):
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    page.set_default_timeout(WAIT_S * 1000)
    page.goto(app.url() + INTERACTIVE_QUERY)
    page.get_by_text("Implicit-behaviour workbench").wait_for()
    _wait(lambda: app.server.get_clients(), what="the browser's websocket client")
    yield page
    page.close()


@pytest.fixture(scope="module")
def shot_load(app, browser):
    """The page the screenshots are taken from, as a user sees it (native size, see
    :data:`SCREENSHOT_QUERY`): a second client of the same run, loaded once for the whole module
    (loading the client and its scene is what costs in software WebGL: 10-20 s of CPU a load on
    these cores). Its load is also the one the banner test watches, from the first response
    (``commit``) on: the banner's paint time (-1: never painted), then viser's own status line
    naming the run, then the banner gone. Frozen once loaded (:func:`_set_frozen`)."""
    from workbench.panels.boot_page import BANNER_ID, BANNER_PAINT_JS

    shot = browser.new_page(viewport={"width": 1400, "height": 900})
    shot.set_default_timeout(WAIT_S * 1000)
    shot.goto(app.url() + SCREENSHOT_QUERY, wait_until="commit")
    _, painted_ms = shot.evaluate(BANNER_PAINT_JS, WAIT_S * 1000)
    shot.locator("#root").get_by_text(str(app.run_dir)).first.wait_for()  # viser's own status line ...
    shot.locator(f"#{BANNER_ID}").wait_for(state="detached")  # ... and the banner is gone
    shot.get_by_text("Implicit-behaviour workbench").wait_for()
    _wait_canvas(shot)
    shot.wait_for_timeout(1000)  # the first scene messages land
    _set_frozen(shot, True)
    yield shot, painted_ms
    shot.close()


@pytest.fixture(scope="module")
def shot(shot_load):
    return shot_load[0]


def _set_frozen(page, frozen: bool) -> None:
    """Freeze a page between its uses (Chromium's page lifecycle, over CDP): a frozen page runs no
    script and draws no frame, where an open one redraws its software-WebGL scene at every scene
    update, a core's share taken from the tests beside it; its websocket messages wait and are
    handled when it thaws."""
    cdp = page.context.new_cdp_session(page)
    cdp.send("Page.setWebLifecycleState", {"state": "frozen" if frozen else "active"})
    cdp.detach()


def screenshot_tabs(shot, paths: dict[str, Path]) -> None:
    """Thaw the screenshot page, shoot every tab, freeze it again."""
    _set_frozen(shot, False)
    try:
        for tab, path in paths.items():
            _tab(shot, tab)
            shot.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")  # paint
            shot.screenshot(path=str(path))
    finally:
        _set_frozen(shot, True)


def _wait_canvas(page, min_width: int = 300) -> None:
    """Wait until the 3D canvas has a drawing buffer and a CSS box wider than ``min_width`` px
    (R3F sizes it from a ResizeObserver; viser also keeps a 0x0 helper canvas)."""
    page.wait_for_function(
        """(w) => [...document.querySelectorAll('canvas')].some(
               c => c.width > 0 && c.getBoundingClientRect().width > w)""",
        arg=min_width,
        polling=250,
        timeout=WAIT_S * 1000,
    )


def _wait(cond, timeout=WAIT_S, what="condition"):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if cond():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def _tab(page, name):
    tab = page.get_by_role("tab", name=name)
    tab.click()
    page.wait_for_function("(el) => el.getAttribute('aria-selected') === 'true'", arg=tab.element_handle(), polling=250)


def test_page_loads_with_scene(app, page):
    assert app.server.get_clients(), "browser never connected"
    _wait(lambda: app.scene_panel.mirror._nodes, what="scene meshes")
    assert len(app.scene_panel.mirror._nodes) > 20  # Fetch links + walls, furniture, object, target
    page.get_by_text("policy ✓").first.wait_for()
    _wait_canvas(page)
    widths = page.evaluate(
        "() => [...document.querySelectorAll('canvas')].filter(c => c.width > 0)"
        ".map(c => c.getBoundingClientRect().width)"
    )
    assert max(widths) > 300


def test_status_banner_paints_before_the_client_and_gives_way_to_its_status_line(app, shot_load):
    """The page as served holds the banner and the status file; a page watched from its first
    response paints the banner, then viser's status line replaces it (the ``shot_load`` fixture
    waited for both: it fails if either never comes)."""
    from workbench.panels.boot_page import BANNER_ID, STATUS_FILE, plain_status

    with urllib.request.urlopen(app.url(), timeout=30) as r:  # the page as served: the banner is in it
        assert f'id="{BANNER_ID}"' in r.read().decode()
    with urllib.request.urlopen(f"{app.url()}/{STATUS_FILE}", timeout=30) as r:
        served = json.loads(r.read())
    assert served == {"status": plain_status(app.status.content), "run": str(app.run_dir)}
    _, painted_ms = shot_load
    assert painted_ms > 0, f"the banner was never painted in {WAIT_S} s"


def test_step_changes_candidates(app, page):
    _tab(page, "Candidates")
    before = app.session.decision
    page.get_by_text(f"Decision {before.number}").first.wait_for()
    _tab(page, "Scene")
    page.get_by_role("button", name="Step", exact=True).click()
    _wait(lambda: app.session.decision.number == before.number + 1, what="a new decision after Step")
    after = app.session.decision
    assert after.t == before.t + len(before.candidates[0])  # executed the whole chosen chunk
    assert not np.allclose(after.candidates, before.candidates)
    _tab(page, "Candidates")
    page.get_by_text(f"Decision {after.number}").first.wait_for()
    pts = np.asarray(app.candidates_panel._handles["base"].points)
    assert pts.shape == ((len(after.candidates) - 1) * len(after.candidates[0]), 2, 3)


def test_selector_toggle_moves_highlight(app, page):
    _tab(page, "Candidates")
    start = app.session.decision
    chosen_pts = np.asarray(app.candidates_panel._handles["chosen_base"].points).copy()
    # "single" executes candidate 0; "random" a uniform pick: at least one differs from the critic's argmax
    for selector in ("single", "random", "uncertainty"):
        page.get_by_role("button", name=selector, exact=True).click()
        _wait(lambda selector=selector: app.session.decision.selector == selector, what=f"selector {selector}")
        d = app.session.decision
        page.get_by_text(f"chosen #{d.chosen} by {selector}").first.wait_for()
        assert d.number == start.number and np.array_equal(d.candidates, start.candidates)  # same candidates
        if d.chosen != start.chosen:
            moved = np.asarray(app.candidates_panel._handles["chosen_base"].points)
            assert not np.allclose(moved, chosen_pts) or np.allclose(
                d.candidates[d.chosen, :, :2], start.candidates[start.chosen, :, :2]
            )
            break
    else:
        pytest.fail("no selector changed the chosen candidate")


def test_export_writes_files(app, page):
    _tab(page, "Export")
    exports = app.run_dir / "exports"
    page.get_by_role("button", name="Candidates → PNG / SVG / PDF").click()
    _wait(
        lambda: all((exports / f"fig_candidates.{x}").exists() for x in ("png", "svg", "pdf")), what="candidate figures"
    )
    page.get_by_role("button", name="Returns → PNG / SVG / PDF").click()
    _wait(lambda: all((exports / f"fig_returns.{x}").exists() for x in ("png", "svg", "pdf")), what="return figures")
    page.get_by_role("button", name="Scene → HTML").click()
    _wait(lambda: (exports / "fig_scene.html").exists(), what="scene html")
    assert (exports / "fig_candidates.pdf").read_bytes()[:4] == b"%PDF"
    assert b"<svg" in (exports / "fig_candidates.svg").read_bytes()[:2000]
    assert "__VISER_EMBED_DATA__" in (exports / "fig_scene.html").read_text()
    page.get_by_text("fig_scene.html").first.wait_for()


def test_return_map_colours_follow_the_iteration_slider(app, page, shot):
    panel = app.returns_panel
    # the tiny run's targets sit near 0 or near 1, where the default log scale clips the small ones
    panel.map_scale.value = "linear"
    _tab(page, "Returns")
    page.get_by_text("Show in the scene").first.click()
    _wait(lambda: panel.map_colors() is not None, what="the return map in the scene")
    top = panel.map_iteration()
    assert top == max(panel.rmap.iterations) > 0
    at_top = panel.map_colors().copy()
    assert len(at_top) == sum(len(p.base) - 1 for p in panel.rmap.paths)
    page.get_by_text("6 demos (layout 0) at planning iteration 2; one linear colour scale").first.wait_for()
    slider = page.get_by_role("slider").filter(visible=True).last  # the tab's "Planning iteration"
    slider.focus()
    slider.press("Home")  # iteration 0: the plain returns
    _wait(lambda: panel.map_iteration() == 0, what="the slider at iteration 0")
    page.get_by_text("at planning iteration 0").first.wait_for()
    assert not np.array_equal(panel.map_colors(), at_top), "the map's colours did not change with the iteration"
    lo, hi = panel.rmap.vmin, panel.rmap.vmax
    slider.press("End")
    _wait(lambda: panel.map_iteration() == top, what="the slider back at the last iteration")
    # the slider's value changes at once, the scene's colours when the redraw has run (later on a busy machine)
    page.get_by_text("6 demos (layout 0) at planning iteration 2; one linear colour scale").first.wait_for()
    _wait(lambda: np.array_equal(panel.map_colors(), at_top), what="the map's colours back at the last iteration")
    assert (panel.rmap.vmin, panel.rmap.vmax) == (lo, hi)  # one colour scale for every iteration
    screenshot_tabs(shot, {"Returns": ARTIFACTS / "ui_return_map.png"})
    # the same view exported for papers
    _tab(page, "Export")
    page.get_by_role("button", name="Return map → PNG / SVG / PDF / HTML").click()
    exports = app.run_dir / "exports"
    _wait(
        lambda: all((exports / f"fig_return_map.{x}").exists() for x in ("png", "svg", "pdf", "html")),
        what="return map files",
    )
    assert (exports / "fig_return_map.pdf").read_bytes()[:4] == b"%PDF"
    assert (exports / "fig_return_map.png").read_bytes()[:4] == b"\x89PNG"
    html = (exports / "fig_return_map.html").read_text()
    assert html.count("<svg") == len(panel.rmap.iterations) and 'type="range"' in html


def test_an_episode_opened_from_a_results_file_replays_to_its_outcome(app, page, shot):
    """Episodes tab: a results.json of the run, one of its episodes opened in the scene, stepped
    through (candidates per decision) and replayed to the end: the recorded outcome and end state."""
    from workbench.runners.evaluation import EvalSpec, evaluate_method

    spec = EvalSpec(task="nav-place", method="ours", seeds=[1], episodes=1, max_steps=24, num_layouts=1, scale="smoke")
    res = evaluate_method(spec, app.run_dir, progress=False, num_candidates=4)
    record = res["episodes"][0]
    panel = app.episodes_panel
    _tab(page, "Episodes")
    page.get_by_role("button", name="Refresh list").click()
    _wait(lambda: any("nav-place_ours" in o for o in panel.file.options), what="the results file in the list")
    panel.select(app.run_dir / "eval" / spec.name / "results.json")
    page.get_by_text(f"episode seed {record['episode_seed']} · agent seed 1").first.wait_for()
    page.get_by_role("button", name="Open in scene").click()
    _wait(lambda: app.session.replaying is not None, what="the episode in the scene")
    first = app.session.decision
    assert first is not None and first.number == 1 and first.t == 0 and len(first.candidates) == 4  # K as eval ran it
    _tab(page, "Scene")
    page.get_by_role("button", name="Step", exact=True).click()  # one decision of the replay
    _wait(lambda: app.session.decision.number == first.number + 1, what="the replay's next decision")
    _tab(page, "Episodes")
    page.get_by_role("button", name="Replay to the end").click()
    _wait(lambda: panel.report is not None, what="the replay report")
    assert panel.report["matches"], panel.report
    assert panel.report["steps"] == (record["steps"], record["steps"])
    page.get_by_text("matches the record").first.wait_for()
    screenshot_tabs(shot, {"Episodes": ARTIFACTS / "ui_episodes.png"})


def test_screenshot_and_untrained_run(app, page, shot):
    ARTIFACTS.mkdir(exist_ok=True)
    tabs = ("Candidates", "Scene", "Depth", "Returns", "Jobs", "Export")  # every tab as a user sees it
    for tab in (*tabs, "untrained"):
        (ARTIFACTS / f"ui_{tab.lower()}.png").unlink(missing_ok=True)

    screenshot_tabs(shot, {tab: ARTIFACTS / f"ui_{tab.lower()}.png" for tab in tabs})
    # the untrained run, from the same screenshot page
    # a folder outside runs/ is refused; an untrained one inside opens with the pipeline button
    page.get_by_text("Run folder").first.click()
    app.open_run("/etc")
    assert "outside" in app.run_msg.content
    app.open_run(str(app.runs_root / "empty"))
    _wait(
        lambda: not app.session.agent_ready and app.session.state.t == 0 and app.session.env is not None,
        what="the untrained run",
    )
    _tab(page, "Candidates")
    page.get_by_text("No trained policy in this run").first.wait_for()
    _tab(page, "Jobs")
    page.get_by_role("button", name="Run smoke pipeline").wait_for()
    # without a policy the oracle expert drives: the status line says so and Step moves the robot
    page.get_by_text("driven by the oracle expert").first.wait_for()
    before = app.session.state.base_pose.copy()
    _tab(page, "Scene")
    page.get_by_role("button", name="Step", exact=True).click()
    _wait(lambda: app.session.state.t == 8, what="an oracle-driven Step")
    assert np.abs(app.session.state.base_pose - before).max() > 1e-3, "the oracle expert did not move the robot"
    assert app.session.decision is None  # no policy: no candidates
    # the screenshot page is a client of the same server: it follows the run it switched to
    _set_frozen(shot, False)
    _tab(shot, "Candidates")
    shot.get_by_text("No trained policy in this run").first.wait_for()
    screenshot_tabs(shot, {"Candidates": ARTIFACTS / "ui_untrained.png"})

    assert all((ARTIFACTS / f"ui_{tab.lower()}.png").stat().st_size > 0 for tab in (*tabs, "untrained"))
