"""`workbench serve`: the viser workbench page for one run folder."""

from __future__ import annotations

import signal
import socket
from dataclasses import dataclass
from pathlib import Path

from workbench.presets import NUM_CANDIDATES
from workbench.vocabulary import DEFAULT_RUN_DIR, PageSelector, Task


@dataclass
class ServeArgs:
    """Serve the viser workbench (scene, candidates, depth, returns, episodes, jobs, export) for a run."""

    run_dir: Path = Path(DEFAULT_RUN_DIR)
    """Run folder (created if missing). The page opens without trained checkpoints too."""
    host: str = "127.0.0.1"
    """Interface to bind; the default keeps the page local (use `ssh -L 8080:localhost:8080`).
    Any other address needs --allow-remote."""
    allow_remote: bool = False
    """Expose the page on a non-loopback --host. Anyone who reaches it could then start jobs and
    write exports in the run folder, so a secret token is required (printed in the URL)."""
    port: int = 8080
    """TCP port of the page."""
    device: str = "cpu"
    """Torch device of policy and critic (cpu or cuda)."""
    num_candidates: int = NUM_CANDIDATES
    """K: candidate chunks per decision."""
    selector: PageSelector = "uncertainty"
    """Initial candidate selector (the page can switch it)."""
    task: Task = "nav-pick-nav-place"
    """Initial task."""
    layout_seed: int = 0
    """Initial layout seed."""
    episode_seed: int = 0
    """Initial episode seed."""


REMOTE_WARNING = (
    "WARNING: the page is reachable beyond this machine. A visitor with the token can drive the "
    "simulator, start collect/train/eval jobs that use this machine's CPU and write into {run}, "
    "and create exports there. Share the URL only with people you would give a shell."
)


def _interrupt(signum, frame) -> None:

    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second SIGTERM must not cut the shutdown short
    raise KeyboardInterrupt


def check_port_free(host: str, port: int) -> None:
    """One-line error if ``host:port`` is taken (viser would silently move to the next port)."""

    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError as exc:
            raise OSError(
                f"--port {port}: cannot listen on {host} ({exc.strerror or exc}); is another server running there?"
            ) from None


def run(args: ServeArgs) -> None:

    from workbench.panels.gate import TokenGate, is_loopback, new_token

    if not 0 < args.port < 65536:
        raise ValueError(f"--port must be in 1..65535, got {args.port}")
    remote = not is_loopback(args.host)
    if remote and not args.allow_remote:
        raise ValueError(
            f"--host {args.host}: not a loopback address; the page would be open to anyone who reaches "
            "it. Pass --allow-remote to expose it behind a token, or use ssh -L 8080:localhost:8080"
        )
    if args.num_candidates < 1:
        raise ValueError(f"--num-candidates must be >= 1, got {args.num_candidates}")
    if args.layout_seed < 0 or args.episode_seed < 0:
        raise ValueError("--layout-seed and --episode-seed must be >= 0")
    from workbench.panels.server import WorkbenchApp
    from workbench.panels.session import EpisodeSettings
    from workbench.system.checks import check_run_dir

    check_run_dir(args.run_dir, must_exist=False)
    check_port_free(args.host, args.port)
    args.run_dir.mkdir(parents=True, exist_ok=True)
    # remote: viser listens on loopback only (a free port) and the token gate on the public address
    app = WorkbenchApp(
        args.run_dir,
        host="127.0.0.1" if remote else args.host,
        port=0 if remote else args.port,
        device=args.device,
        num_candidates=args.num_candidates,
        selector=args.selector,
        settings=EpisodeSettings(args.task, args.layout_seed, args.episode_seed),
    )
    if not remote and app.server.get_port() != args.port:
        app.stop()
        raise OSError(f"--port {args.port}: taken while starting (viser moved to {app.server.get_port()})")
    gate = None
    if remote:
        token = new_token()
        gate = TokenGate(args.host, args.port, app.server.get_port(), token).start()
        print(REMOTE_WARNING.format(run=args.run_dir), flush=True)
        app.public_url = f"http://{args.host}:{args.port}/?token={token}"
    # SIGTERM (a service manager, `kill`) stops as ctrl-c does: jobs, simulator and server
    signal.signal(signal.SIGTERM, _interrupt)
    app.start()
    try:
        app.serve_forever()
    finally:
        if gate is not None:
            gate.stop()
