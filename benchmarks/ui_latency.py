"""How fast a K=16 decision reaches the page (target: within 200 ms of its result on this CPU).

For each of N decisions (the Scene panel's "Step", run in the session's worker thread) it records
the time from the decision's result (``agent.decide`` returned) to

* ``nodes``: ghosts computed (kinematics), the scene nodes (line segments, points) and the GUI
  (summary, legend, score table) updated: :attr:`CandidatesPanel.last_update_ms`;
* ``sent``: additionally ``server.flush()`` returned (the messages are handed to the websocket);
* ``page`` (with ``--browser``): a headless chromium showing the page has the new decision's
  text in its DOM (Playwright polling, so an upper bound).

Usage::

    python benchmarks/ui_latency.py [--run-dir runs/NAME] [--decisions 10] [--browser]

Without ``--run-dir`` a tiny real run (synthetic demos, briefly trained policy and critic) is
built in a temporary folder.
"""
from __future__ import annotations

import argparse
import socket
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run-dir", type=Path, default=None, help="a trained run (default: build a tiny one)")
    ap.add_argument("--decisions", type=int, default=10, help="decisions to time")
    ap.add_argument("--num-candidates", type=int, default=16, help="K")
    ap.add_argument("--browser", action="store_true", help="also time the DOM update in headless chromium")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(2)
    run = args.run_dir
    if run is None:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
        from test_ui_browser import make_tiny_run

        run = make_tiny_run(Path(tempfile.mkdtemp(prefix="ui_latency_")) / "runs" / "tiny")
    from workbench.panels.server import WorkbenchApp

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    app = WorkbenchApp(run, port=port, num_candidates=args.num_candidates).start()
    if not app.session.wait_ready(900) or app.session.decision is None:
        raise SystemExit(f"no decision: {app.session.state.message}")
    pw = browser = page = None
    if args.browser:
        from playwright.sync_api import sync_playwright

        pw = sync_playwright().start()
        browser = pw.chromium.launch(executable_path="/usr/bin/chromium", args=FLAGS)
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.goto(app.url())
        page.get_by_role("tab", name="Candidates").click()
        page.get_by_text(f"Decision {app.session.decision.number}").first.wait_for(timeout=120_000)

    nodes, sent, dom, decide = [], [], [], []

    def step_and_flush(session):
        session._cmd_step()
        app.server.flush()
        return time.perf_counter()

    for _ in range(args.decisions):
        if app.session.state.finished:
            app.session.call(lambda s: s._cmd_reset(s.settings))
        t_flushed = app.session.call(step_and_flush, timeout=600)
        view = app.session.decision
        nodes.append(app.candidates_panel.last_update_ms)
        sent.append((t_flushed - view.result_time) * 1000.0)
        decide.append(view.decide_ms)
        if page is not None:
            page.get_by_text(f"Decision {view.number} at").first.wait_for(timeout=60_000)
            dom.append((time.perf_counter() - view.result_time) * 1000.0)
    app.stop()
    if browser is not None:
        browser.close()
        pw.stop()

    def row(name, xs):
        xs = np.asarray(xs)
        return f"{name:<34} median {np.median(xs):7.1f} ms   p90 {np.percentile(xs, 90):7.1f} ms   max {xs.max():7.1f} ms"

    k = args.num_candidates
    print(f"run {run} · K = {k} · {args.decisions} decisions · torch threads {torch.get_num_threads()}")
    print(row("decide (policy + critic)", decide))
    print(row("result -> scene nodes + GUI set", nodes))
    print(row("result -> messages flushed", sent))
    if dom:
        print(row("result -> text in browser DOM", dom))
    worst = max(sent + dom)
    print(f"{'PASS' if worst <= 200 else 'FAIL'}: worst {worst:.1f} ms (target 200 ms)")


if __name__ == "__main__":
    main()
