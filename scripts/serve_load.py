"""Load run against `workbench serve` on 127.0.0.1: concurrent page loads and websocket clients.

    .venv/bin/python scripts/serve_load.py                      # 50 page loads, 10 sockets, 60 s
    .venv/bin/python scripts/serve_load.py --loads 20 --sockets 4 --seconds 20

Starts the server on a fresh run folder (no trained models: the oracle expert drives), waits
until the page answers, then for ``--seconds`` keeps ``--sockets`` websocket clients connected
(each speaking viser's subprotocol and reading every message the server pushes) while
``--loads`` page loads run at once. Prints the median and worst page load, messages received,
errors, the server's resident memory (VmRSS) at the start and the end, and whether the page
still answers within 5 s afterwards. Exit code 0 only with no error and a responsive server.
"""

from __future__ import annotations

import argparse
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from workbench.system import environment

ROOT = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _load(url: str, timeout: float = 60.0) -> float:
    t0 = time.perf_counter()
    with urllib.request.urlopen(url, timeout=timeout) as r:
        body = r.read()
        if r.status != 200 or b"<html" not in body[:2000].lower():
            raise RuntimeError(f"page load: status {r.status}")
    return time.perf_counter() - t0


def _socket_client(url: str, until: float, counts: list, errors: list) -> None:
    from websockets.sync.client import connect

    try:
        with connect(url, subprotocols=["viser-v1.1.1"], open_timeout=60, max_size=None) as conn:
            n = 0
            while time.time() < until:
                try:
                    conn.recv(timeout=1.0)
                    n += 1
                except TimeoutError:
                    continue
            counts.append(n)
    except Exception as exc:  # noqa: BLE001 - counted and reported
        errors.append(f"socket: {exc!r}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--loads", type=int, default=50)
    ap.add_argument("--sockets", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args()
    port = _free_port()
    base = f"http://127.0.0.1:{port}/"
    with tempfile.TemporaryDirectory(prefix="workbench-load-") as tmp:
        server = subprocess.Popen(
            [sys.executable, "-m", "workbench.cli", "serve", "--run-dir", str(Path(tmp) / "run"), "--port", str(port)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            cwd=ROOT,
        )
        try:
            deadline = time.time() + 120
            while True:
                try:
                    _load(base, timeout=5)
                    break
                except OSError:
                    if time.time() > deadline or server.poll() is not None:
                        raise SystemExit("serve did not come up") from None
                    time.sleep(0.5)
            time.sleep(5)  # the simulator's first build
            rss0 = _rss_mb(server.pid)
            errors: list[str] = []
            counts: list[int] = []
            until = time.time() + args.seconds
            sockets = [
                threading.Thread(target=_socket_client, args=(f"ws://127.0.0.1:{port}/", until, counts, errors))
                for _ in range(args.sockets)
            ]
            for t in sockets:
                t.start()
            times: list[float] = []
            with ThreadPoolExecutor(args.loads) as pool:
                for fut in [pool.submit(_load, base) for _ in range(args.loads)]:
                    try:
                        times.append(fut.result())
                    except Exception as exc:  # noqa: BLE001
                        errors.append(f"load: {exc!r}")
            for t in sockets:
                t.join(args.seconds + 90)
            rss1 = _rss_mb(server.pid)
            try:
                after = _load(base, timeout=5)
                responsive = True
            except Exception:  # noqa: BLE001
                after, responsive = float("nan"), False
        finally:
            server.terminate()
            server.wait(30)
    med = statistics.median(times) if times else float("nan")
    print(f"{args.loads} concurrent page loads: median {med:.2f} s, worst {max(times, default=float('nan')):.2f} s")
    print(
        f"{args.sockets} websocket clients for {args.seconds:.0f} s: {sum(counts)} messages received "
        f"({len(counts)} stayed connected)"
    )
    print(
        f"server RSS {rss0:.0f} MB at the start, {rss1:.0f} MB at the end; afterwards the page loads in "
        f"{after:.2f} s ({'responsive' if responsive else 'NOT responsive'})"
    )
    print(f"errors: {len(errors)}" + (f" (first: {errors[0]})" if errors else ""))
    sys.exit(0 if not errors and responsive and len(counts) == args.sockets else 1)


if __name__ == "__main__":
    environment.prepare()  # the verbs' thread defaults and numeric mode, before torch computes
    main()
