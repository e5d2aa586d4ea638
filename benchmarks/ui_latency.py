"""How fast a K=16 decision reaches the page (target: within 200 ms of its result on this CPU).

Each decision is the Scene panel's "Step" (run in the session's worker thread: the rest of the
chunk is executed, then ``agent.decide``). Times are measured from the decision's result
(``agent.decide`` returned, :attr:`DecisionView.result_time`) to

* ``nodes``: ghosts computed (kinematics), the scene nodes (line segments, points) and the
  Candidates GUI (summary, legend, score table) updated: :attr:`CandidatesPanel.last_update_ms`;
* ``sent``: every listener done (depth images too) and ``server.flush()`` returned, i.e. the
  messages are handed to the websocket (phase 1: Step + explicit flush);
* ``browser`` (with ``--browser``, phase 2: plain Step, as a click does, viser's own batching):
  a headless chromium showing the page has the new decision's summary text in its DOM. A
  ``MutationObserver`` installed in the page stamps the first mutation that carries
  "Decision N at" with ``performance.timeOrigin + performance.now()``; the server's result time is
  put on the same wall clock (same machine), so this is the time until the browser has received
  *and applied* the update, not a Playwright polling bound.

The 3D canvas of the browser renders with SwiftShader (software WebGL) on the same 2 cores; at
native resolution one frame takes seconds on a loaded machine and the DOM update queues behind
it, which a GPU does not do. ``--dpr 0.25`` (viser's ``?fixedDpr``) renders a quarter-resolution
drawing buffer so the number is about the page, not the software rasteriser; run both.

First paint (``--first-paint``): ``workbench serve`` is started as a user starts it (a fresh
process: imports, viser, then the simulator in the background) and timed from the spawn to

* ``http``: the page's address answers (HTTP 200);
* ``status`` (with ``--browser``): a headless chromium, open before the spawn as a user's browser
  is, loads the page once it answers and shows its status: the banner the page paints before
  viser's client has booted (``workbench/panels/boot_page.py``); then, for reference, the time
  until viser's own GUI shows its status line;
* ``scene``: the scene is built and the first decision made (the server prints "scene ready").

Targets: the page answers and shows its status within 2 s, the scene is ready within 20 s, on a
quiet machine.

Usage::

    python benchmarks/ui_latency.py [--run-dir runs/NAME] [--decisions 10] [--browser [--dpr 0.25]]
    python benchmarks/ui_latency.py --first-paint [--browser] [--run-dir runs/NAME]

Without ``--run-dir`` a tiny real run (synthetic demos, briefly trained policy and critic) is
built in a temporary folder. Prints CPU time of this process next to wall time, since the
machine is shared.
"""

from __future__ import annotations

import argparse
import resource
import socket
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from workbench.panels.boot_page import BANNER_ID, BANNER_PAINT_JS
from workbench.panels.headless import CHROMIUM, CHROMIUM_FLAGS
from workbench.system import environment

TARGET_MS = 200.0
WAIT_MS = 300_000  # page waits; a loaded machine renders WebGL in software

# stamps, per decision number, when its summary first appears in the DOM (browser wall clock, ms)
OBSERVER_JS = """
window.__decisionSeen = {};
const __stamp = (text) => {
  if (!text) return;
  const re = /Decision (\\d+) at/g;
  let m;
  while ((m = re.exec(text)) !== null) {
    if (!(m[1] in window.__decisionSeen)) window.__decisionSeen[m[1]] = performance.timeOrigin + performance.now();
  }
};
// markdown renders "**Decision 12** at t = 8" as <p><strong>Decision 12</strong> at ...</p>: a React
// update may touch only the <strong>'s text node, so read the text of the enclosing block
const __block = (node) => {
  const el = node.nodeType === 1 ? node : node.parentElement;
  return el ? (el.closest("p, li, td, div") || el).textContent : "";
};
new MutationObserver((muts) => {
  for (const mu of muts) {
    __stamp(__block(mu.target));
    for (const n of mu.addedNodes) __stamp(n.textContent);
  }
}).observe(document, {subtree: true, childList: true, characterData: true});
"""


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def first_paint(run: Path, browser: bool, dpr: float | None) -> None:
    """Time ``workbench serve`` from the spawn to HTTP, the status line in a browser and the scene."""
    import os
    import subprocess
    import threading
    import urllib.request

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    exe = Path(sys.executable).with_name("workbench")
    url = f"http://127.0.0.1:{port}"
    pw = b = page = None
    if browser:  # a browser already open, as a user's is: its start is not the page's time
        from playwright.sync_api import sync_playwright

        pw = sync_playwright().start()
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_FLAGS, headless=True)
        page = b.new_page(viewport={"width": 1400, "height": 900})
        page.set_default_timeout(WAIT_MS)
    t0, t0_wall = time.perf_counter(), time.time()
    proc = subprocess.Popen(
        [str(exe), "serve", "--run-dir", str(run), "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    scene_at: list[float] = []
    lines: list[str] = []

    def read() -> None:
        for line in proc.stdout:
            lines.append(line.rstrip())
            if "scene ready" in line and not scene_at:
                scene_at.append(time.perf_counter() - t0)

    threading.Thread(target=read, daemon=True).start()
    http_s = status_s = gui_s = None
    try:
        while http_s is None and proc.poll() is None and time.perf_counter() - t0 < 300:
            try:
                with urllib.request.urlopen(url, timeout=1) as r:
                    if r.status == 200:
                        http_s = time.perf_counter() - t0
            except OSError:
                time.sleep(0.02)
        if http_s is None:
            raise SystemExit("the page never answered:\n" + "\n".join(lines[-20:]))
        if page is not None:
            # "commit": from the first response byte, not the load event (the banner paints before it)
            page.goto(url + (f"?fixedDpr={dpr}" if dpr else ""), wait_until="commit")
            # the status banner painted before viser's client boots (workbench/panels/boot_page.py),
            # then viser's own status line in the GUI: both name the run
            # painted when the browser says so (Element Timing of the banner, on the wall clock of
            # this machine): Playwright's own checks run on the page's main thread, which is busy
            # unpacking viser's client for the next 1-1.5 s, so they see the banner that much later
            origin_ms, paint_ms = page.evaluate(BANNER_PAINT_JS, 120_000)
            status_s = (origin_ms + paint_ms) / 1000 - t0_wall if paint_ms >= 0 else float("nan")
            assert str(run) in page.locator(f"#{BANNER_ID}").inner_text()
            page.locator("#root").get_by_text(str(run)).first.wait_for()
            gui_s = time.perf_counter() - t0
        while not scene_at and proc.poll() is None and time.perf_counter() - t0 < 900:
            time.sleep(0.05)
    finally:
        proc.terminate()
        proc.wait(30)
        if b is not None:
            b.close()
            pw.stop()
    scene_s = scene_at[0] if scene_at else float("nan")
    load = os.getloadavg()[0]
    print(f"first paint of `workbench serve --run-dir {run}` (load average {load:.2f} at the end)")
    print(f"  page answers (HTTP 200)      {http_s:6.2f} s   {'PASS' if http_s <= 2 else 'FAIL'} (target 2 s)")
    if status_s is not None:
        print(
            f"  status in the browser        {status_s:6.2f} s   {'PASS' if status_s <= 2 else 'FAIL'} (target 2 s)"
            "  (the banner before viser's client boots)"
        )
        print(f"  viser's GUI status line      {gui_s:6.2f} s")
    print(f"  scene ready                  {scene_s:6.2f} s   {'PASS' if scene_s <= 20 else 'FAIL'} (target 20 s)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run-dir", type=Path, default=None, help="a trained run (default: build a tiny one)")
    ap.add_argument("--decisions", type=int, default=10, help="decisions to time (per phase)")
    ap.add_argument("--num-candidates", type=int, default=16, help="K")
    ap.add_argument("--browser", action="store_true", help="also time the DOM update in headless chromium")
    ap.add_argument("--dpr", type=float, default=None, help="viser ?fixedDpr for the browser (default: native)")
    ap.add_argument("--first-paint", action="store_true", help="time `workbench serve` to its page and its scene")
    args = ap.parse_args()
    if args.decisions < 1 or args.num_candidates < 1:
        raise SystemExit("--decisions and --num-candidates must be >= 1")

    import torch

    torch.set_num_threads(2)
    run = args.run_dir
    if run is None:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
        from test_ui_browser import make_tiny_run

        run = make_tiny_run(Path(tempfile.mkdtemp(prefix="ui_latency_")) / "runs" / "tiny")
    if args.first_paint:
        first_paint(run, args.browser, args.dpr)
        return
    from workbench.panels.server import WorkbenchApp

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    app = WorkbenchApp(run, port=port, num_candidates=args.num_candidates).start()
    if not app.session.wait_ready(900) or app.session.decision is None:
        raise SystemExit(f"no decision: {app.session.state.message}")
    # perf_counter -> wall clock of this machine (what the browser's timeOrigin is on)
    wall_minus_perf = time.time() - time.perf_counter()

    def step(session, flush: bool):
        if session.state.finished:
            session._cmd_reset(session.settings)
        session._cmd_step()
        if flush:
            app.server.flush()
        return time.perf_counter()

    # phase 1: in-process, Step + explicit flush
    nodes, sent, decide = [], [], []
    cpu0, wall0 = _cpu_s(), time.perf_counter()
    for _ in range(args.decisions):
        t_flushed = app.session.call(lambda s: step(s, True), timeout=600)
        view = app.session.decision
        nodes.append(app.candidates_panel.last_update_ms)
        sent.append((t_flushed - view.result_time) * 1000.0)
        decide.append(view.decide_ms)
    cpu1, wall1 = _cpu_s(), time.perf_counter()

    dom, nodes2 = [], []
    if args.browser:
        from playwright.sync_api import sync_playwright

        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_FLAGS)
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.set_default_timeout(WAIT_MS)
            page.add_init_script(OBSERVER_JS)
            page.goto(app.url() + (f"?fixedDpr={args.dpr:g}" if args.dpr else ""))
            page.get_by_text("Implicit-behaviour workbench").wait_for()
            tab = page.get_by_role("tab", name="Candidates")
            tab.click()
            page.get_by_text(f"Decision {app.session.decision.number} at").first.wait_for()
            for _ in range(args.decisions):
                app.session.call(lambda s: step(s, False), timeout=600)
                view = app.session.decision
                nodes2.append(app.candidates_panel.last_update_ms)
                page.wait_for_function("(n) => String(n) in window.__decisionSeen", arg=view.number, polling=50)
                seen_ms = page.evaluate("(n) => window.__decisionSeen[String(n)]", view.number)
                dom.append(seen_ms - (view.result_time + wall_minus_perf) * 1000.0)
            browser.close()
    app.stop()

    def row(name, xs):
        xs = np.asarray(xs)
        return (
            f"{name:<44} median {np.median(xs):7.1f} ms   p90 {np.percentile(xs, 90):7.1f} ms   max {xs.max():7.1f} ms"
        )

    k = args.num_candidates
    print(f"run {run} · K = {k} · {args.decisions} decisions per phase · torch threads {torch.get_num_threads()}")
    print(
        f"phase 1 (Step + flush): wall {wall1 - wall0:.1f} s, CPU of this process {cpu1 - cpu0:.1f} s "
        f"(CPU/wall {(cpu1 - cpu0) / max(wall1 - wall0, 1e-9):.2f}: the machine's share we got)"
    )
    print(row("decide (policy + critic)", decide))
    print(row("result -> scene nodes + GUI set", nodes))
    print(row("result -> messages flushed to websocket", sent))
    if dom:
        dpr = f"fixedDpr {args.dpr:g}" if args.dpr else "native DPR"
        print(row("phase 2: result -> scene nodes + GUI set", nodes2))
        print(row(f"phase 2: result -> in browser DOM ({dpr})", dom))
    worst_sent = max(sent)
    print(
        f"{'PASS' if worst_sent <= TARGET_MS else 'FAIL'}: worst result -> sent {worst_sent:.1f} ms "
        f"(target {TARGET_MS:.0f} ms)"
    )
    if dom:
        med = float(np.median(dom))
        print(
            f"{'PASS' if max(dom) <= TARGET_MS else ('MEDIAN PASS' if med <= TARGET_MS else 'FAIL')}: "
            f"result -> browser DOM median {med:.1f} ms, worst {max(dom):.1f} ms (target {TARGET_MS:.0f} ms)"
        )


if __name__ == "__main__":
    environment.prepare()  # the verbs' thread defaults and numeric mode, before torch computes
    main()
