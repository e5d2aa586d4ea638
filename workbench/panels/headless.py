"""The headless Chromium that the browser tests and the UI benchmarks drive the page in.

Debian's Chromium, used as is by Playwright (``playwright install`` would download a browser
build, which this project never does), with WebGL drawn in software by SwiftShader through ANGLE:
a machine without a GPU renders the page's 3D view on its CPU.
"""

from __future__ import annotations

from pathlib import Path

#: the browser binary scripts/setup.sh installs
CHROMIUM = Path("/usr/bin/chromium")
#: headless, no GPU, no background traffic, WebGL on SwiftShader
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
]
