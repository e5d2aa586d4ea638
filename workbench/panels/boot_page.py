"""The page's status before viser's client has booted.

viser serves one ``index.html`` that carries its whole client (~0.8 MB, zstd-packed in an
attribute and unpacked by WebAssembly); on a 2-core machine a browser takes seconds from the
page's answer to the first GUI element, and the scene much longer (docs/benchmarks.md,
"Timings behind the presets and defaults"). So the server serves a copy of that file with a
small status banner in front of the client's root: plain HTML the browser paints as soon as it
has parsed the body, updated from a
``workbench-status.json`` the server rewrites beside it, and removed once viser's own status
line (which names the run folder) is on the page.

viser 1.1 builds its websocket server inside ``ViserServer.__init__`` with the client folder as
its HTTP root and no way to pass another, so :func:`serve_from` swaps that one argument while
the server is constructed (and does nothing if viser's internals changed: the page then simply
has no banner).
"""

from __future__ import annotations

import contextlib
import html
import inspect
import json
import re
import tempfile
import threading
import time
from pathlib import Path

from workbench.system.atomic import atomic_write_text

STATUS_FILE = "workbench-status.json"
BANNER_ID = "workbench-boot"

_BANNER = """<div id="{id}" elementtiming="{id}" style="position:fixed;top:0;left:0;right:0;z-index:100000;padding:8px 14px;
font:14px/1.4 system-ui,sans-serif;background:#eef2f8;color:#1d2b44;border-bottom:1px solid #c5d0e0">
<b>workbench</b> &middot; <span id="{id}-status">{status}</span></div>
<script>(function () {{
  var box = document.getElementById("{id}"), text = document.getElementById("{id}-status");
  function poll() {{
    fetch("{file}?t=" + Date.now(), {{cache: "no-store"}}).then(function (r) {{ return r.json(); }}).then(function (s) {{
      text.textContent = s.status;
      var root = document.getElementById("root");
      // viser's own status line names the run folder: from then on the GUI says it
      if (root && s.run && root.innerText.indexOf(s.run) >= 0) {{ box.remove(); return; }}
      setTimeout(poll, 400);
    }}).catch(function () {{ setTimeout(poll, 800); }});
  }}
  poll();
}})();</script>
"""


#: Page script, called with a timeout in ms: [performance.timeOrigin, the banner's render time] in
#: ms (the Element Timing API: when the browser painted it, which a check run on the busy main
#: thread sees over a second later: docs/benchmarks.md, "Timings behind the presets and defaults");
#: after the timeout with no paint, [timeOrigin, -1] (a page that never painted the banner, e.g.
#: a client that replaced it first on an overloaded machine, answers instead of hanging the caller).
BANNER_PAINT_JS = f"""timeoutMs => new Promise(done => {{
  const obs = new PerformanceObserver(list => {{
    const e = list.getEntries().find(x => x.identifier === "{BANNER_ID}");
    if (e) {{ obs.disconnect(); done([performance.timeOrigin, e.renderTime || e.loadTime]); }}
  }});
  obs.observe({{type: "element", buffered: true}});
  setTimeout(() => {{ obs.disconnect(); done([performance.timeOrigin, -1]); }}, timeoutMs);
}})"""


def plain_status(markdown: str) -> str:
    """The status line's markdown as one line of plain text (the banner is not markdown)."""
    text = re.sub(r"<[^>]+>", "", markdown).replace("**", "").replace("`", "")
    return " ".join(text.split())


class BootPage:
    """A folder served instead of viser's client folder: its ``index.html`` with the banner,
    and the status file (``status``: the line as plain text; ``run``: the folder viser's status
    line names). :meth:`set_status` rewrites the file (temporary file + rename, so a
    poll never reads half of it), at most every ``min_interval_s`` unless ``force``."""

    def __init__(self, client_index: Path, run: str, status: str, min_interval_s: float = 0.5):
        self._dir = tempfile.TemporaryDirectory(prefix="workbench-page-")
        self.root = Path(self._dir.name)
        self.run = run
        self.min_interval_s = min_interval_s
        self._lock = threading.Lock()
        self._last_write = 0.0
        self._pending: str | None = None
        self._written: tuple[str, str] | None = None
        self._timer: threading.Timer | None = None
        page = client_index.read_text(encoding="utf-8")
        anchor = page.find('<div id="root"')
        if anchor < 0:
            raise ValueError(f'{client_index}: no <div id="root"> to put the status banner in front of')
        banner = _BANNER.format(id=BANNER_ID, file=STATUS_FILE, status=html.escape(plain_status(status)))
        (self.root / "index.html").write_text(page[:anchor] + banner + page[anchor:], encoding="utf-8")
        self.set_status(status, force=True)

    def set_status(self, markdown: str, run: str | None = None, force: bool = False) -> None:
        """``run``: the folder the page shows now (a tab opened after "Open run" waits for that one).
        An update inside the interval is written when the interval ends (the file never stays
        behind the last status)."""
        with self._lock:
            if run is not None and run != self.run:
                self.run, force = run, True
            self._pending = plain_status(markdown)
            wait = self.min_interval_s - (time.monotonic() - self._last_write)
            if force or wait <= 0:
                self._write_pending()
            elif self._timer is None:
                self._timer = threading.Timer(wait, self._flush)
                self._timer.daemon = True
                self._timer.start()

    def _flush(self) -> None:
        with self._lock:
            self._timer = None
            self._write_pending()

    def _write_pending(self) -> None:  # with the lock held
        if self._pending is None or (self._pending, self.run) == self._written:
            return
        atomic_write_text(self.root / STATUS_FILE, json.dumps({"status": self._pending, "run": self.run}))
        self._last_write, self._written = time.monotonic(), (self._pending, self.run)

    def read(self) -> dict:
        return json.loads((self.root / STATUS_FILE).read_text(encoding="utf-8"))

    def close(self) -> None:
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
        self._dir.cleanup()


def client_index() -> Path:
    import viser

    return Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"


@contextlib.contextmanager
def serve_from(root: Path):
    """While the block constructs a ``viser.ViserServer``, its websocket server serves HTTP from
    ``root`` instead of viser's client folder."""
    try:
        import viser.infra as infra
    except ImportError:
        yield False
        return
    base = getattr(infra, "WebsockServer", None)
    if base is None or "http_server_root" not in inspect.signature(base.__init__).parameters:
        yield False
        return

    class _FromRoot(base):  # type: ignore[misc, valid-type]
        def __init__(self, *args, **kwargs):
            kwargs["http_server_root"] = root
            super().__init__(*args, **kwargs)

    infra.WebsockServer = _FromRoot
    try:
        yield True
    finally:
        infra.WebsockServer = base


__all__ = ["BANNER_ID", "BANNER_PAINT_JS", "STATUS_FILE", "BootPage", "client_index", "plain_status", "serve_from"]
