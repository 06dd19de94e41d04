"""Load test of POST /api/v1/motion: 50 concurrent clients against `flowdir serve` on loopback.

Starts the server in a subprocess (a fresh temporary data directory), then runs, each
for ``--duration`` seconds and at most ``--max-requests`` requests per client:

1. ``GET /api/v1/info`` closed loop — the HTTP stack's floor (baseline, same run);
2. ``POST /api/v1/motion`` closed loop — every client sends its next request as soon as
   the last one is answered (saturation: latency = queueing, by Little's law);
3. ``POST /api/v1/motion`` paced — every client sends ``--rate`` requests/s (people
   typing into the page), so latency is service time plus what the load adds.

Each server stack runs all three: uvicorn's pure-Python one (``--loop asyncio --http
h11``) and, when uvloop and httptools are installed (the ``web`` extra), the compiled
one (``--loop uvloop --http httptools``), which ``flowdir serve`` picks by default.

It also times the calculator in-process (no HTTP) to show how much of a request is
arithmetic. Prints one table. Loopback only; the load generator shares the CPU with
the server, so compare rows of one run, not numbers across machines.

    .venv/bin/python bench/web_load.py                 # 2 stacks × 3 phases × 10 s
    .venv/bin/python bench/web_load.py --duration 5 --clients 50 --rate 4
    .venv/bin/python bench/web_load.py --stack asyncio/h11
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import importlib.util
import os
import random
import re
import statistics
import subprocess
import sys
import tempfile
import time
import timeit

import httpx

BODIES = [
    {"dx": 15, "dy": -8, "dt": 0.04},
    {"dx": -10, "dy": 15, "fps": 30, "reference": "down-cw"},
    {"dx": 3.5, "dy": 1.25, "fps": 25, "reference": "up-cw", "range": "unsigned", "sigma_px": 0.3},
    {"dx": 0, "dy": 0, "dt": 1},
]


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def start_server(extra: list[str], data: str | None = None) -> tuple[subprocess.Popen, str]:
    """`flowdir serve` on a free loopback port (a fresh data directory by default)."""
    data = data or tempfile.mkdtemp(prefix="flowdir-bench-")
    cmd = [sys.executable, "-m", "flowdir", "serve", "--port", "0", "--data-dir", data,
           "--no-access-log", "--log-level", "info", *extra]  # fmt: skip
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    deadline = time.monotonic() + 60
    for line in proc.stderr:
        m = re.search(r"running on (http://127\.0\.0\.1:\d+)", line)
        if m:
            return proc, m.group(1)
        if time.monotonic() > deadline:
            break
    proc.kill()
    raise SystemExit("flowdir serve did not start")


async def run_phase(
    url: str,
    method: str,
    path: str,
    *,
    clients: int,
    duration: float,
    max_requests: int,
    rate: float,
) -> dict:
    latencies: list[float] = []
    errors = 0

    async def client(i: int, http: httpx.AsyncClient) -> None:
        nonlocal errors
        rnd = random.Random(i)
        next_at = time.perf_counter() + (rnd.random() / rate if rate else 0)
        for _ in range(max_requests):
            if rate:
                delay = next_at - time.perf_counter()
                if delay > 0:
                    await asyncio.sleep(delay)
                next_at += 1 / rate
            if time.perf_counter() >= stop_at:
                return
            t0 = time.perf_counter()
            try:
                if method == "POST":
                    r = await http.post(path, json=BODIES[rnd.randrange(len(BODIES))])
                else:
                    r = await http.get(path)
                ok = r.status_code == 200
            except httpx.HTTPError:
                ok = False
            latencies.append(time.perf_counter() - t0)
            errors += not ok

    # One client object and keep-alive connection per client, as browser tabs would have.
    # They are made before the clock starts: each builds a TLS context (~10 ms of CPU), and
    # one shared pool serves 50 concurrent requests unfairly (seconds of tail latency).
    limits = httpx.Limits(max_connections=1)
    https = [httpx.AsyncClient(base_url=url, limits=limits, timeout=10) for _ in range(clients)]
    try:
        await asyncio.gather(*(h.get("/api/v1/info") for h in https))  # connect
        # A full GC pass over the generator's own heap would show as server latency.
        gc.collect()
        gc.freeze()
        stop_at = time.perf_counter() + duration
        t0 = time.perf_counter()
        await asyncio.gather(*(client(i, h) for i, h in enumerate(https)))
    finally:
        await asyncio.gather(*(h.aclose() for h in https))
    wall = time.perf_counter() - t0
    latencies.sort()
    q = statistics.quantiles(latencies, n=100, method="inclusive") if len(latencies) > 1 else [0]
    return {
        "requests": len(latencies),
        "rps": len(latencies) / wall,
        "p50": q[49] * 1e3 if len(q) > 1 else 0,
        "p99": q[98] * 1e3 if len(q) > 1 else 0,
        "max": latencies[-1] * 1e3 if latencies else 0,
        "errors": errors,
    }


def in_process() -> list[tuple[str, float]]:
    """µs per call without HTTP: the library alone, and the API's whole answer."""
    from flowdir import motion
    from flowdir.web.api_motion import MotionRequest, motion_answer

    body = BODIES[2]
    req = MotionRequest(**body)

    def lib() -> None:
        motion.compute(3.5, 1.25, fps=25, reference="up-cw", angle_range="unsigned",
                       sigma_px=0.3).to_dict()  # fmt: skip

    out = [("the ASGI app, no socket: " + path, us) for path, us in asgi_app()]
    for name, fn in [
        ("motion.compute(...).to_dict()", lib),
        ("MotionRequest(**body)", lambda: MotionRequest(**body)),
        ("motion_answer(request)", lambda: motion_answer(req)),
    ]:
        n, _ = timeit.Timer(fn).autorange()
        best = min(timeit.repeat(fn, number=n, repeat=3)) / n
        out.append((name, best * 1e6))
    return out


def asgi_app(n: int = 1000) -> list[tuple[str, float]]:
    """µs per request through the whole ASGI app (routing, validation, JSON), no HTTP server."""
    import json

    from flowdir.web import create_app

    app = create_app(data_dir=tempfile.mkdtemp(prefix="flowdir-bench-"))

    async def call(method: str, path: str, data: bytes) -> None:
        headers = [(b"host", b"bench"), (b"content-type", b"application/json"),
                   (b"content-length", str(len(data)).encode())]  # fmt: skip
        scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1",
                 "method": method, "path": path, "raw_path": path.encode(), "query_string": b"",
                 "headers": headers, "scheme": "http", "server": ("127.0.0.1", 80),
                 "client": ("127.0.0.1", 1), "root_path": "", "state": {}}  # fmt: skip
        status = []

        async def receive() -> dict:
            return {"type": "http.request", "body": data, "more_body": False}

        async def send(message: dict) -> None:
            if message["type"] == "http.response.start":
                status.append(message["status"])

        await app(scope, receive, send)
        assert status == [200], status

    async def timed(method: str, path: str, data: bytes) -> float:
        for _ in range(50):
            await call(method, path, data)
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            for _ in range(n):
                await call(method, path, data)
            best = min(best, (time.perf_counter() - t0) / n)
        return best * 1e6

    body = json.dumps(BODIES[2]).encode()
    return [
        ("GET /api/v1/info", asyncio.run(timed("GET", "/api/v1/info", b""))),
        ("POST /api/v1/motion", asyncio.run(timed("POST", "/api/v1/motion", body))),
    ]


def stacks(chosen: list[str]) -> list[str]:
    if chosen:
        return chosen
    fast = all(importlib.util.find_spec(m) for m in ("uvloop", "httptools"))
    return ["asyncio/h11", "uvloop/httptools"] if fast else ["asyncio/h11"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--clients", type=int, default=50)
    ap.add_argument("--duration", type=float, default=10.0, help="seconds per phase")
    ap.add_argument("--max-requests", type=int, default=20_000, help="per client and phase")
    ap.add_argument("--rate", type=float, default=4.0, help="requests/s per client when paced")
    ap.add_argument(
        "--stack",
        action="append",
        default=[],
        metavar="LOOP/HTTP",
        help="server stack(s) to run, e.g. uvloop/httptools (default: both)",
    )
    ap.add_argument("--serve-arg", action="append", default=[], help="extra `flowdir serve` arg")
    args = ap.parse_args()

    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; "
          f"python {sys.version.split()[0]}")  # fmt: skip
    calls = in_process()
    rows = []
    for stack in stacks(args.stack):
        loop, http = stack.split("/")
        rows += [(stack, *r) for r in run_stack(args, ["--loop", loop, "--http", http])]
    report(args, rows, calls)


def run_stack(args: argparse.Namespace, serve_args: list[str]) -> list[tuple[str, dict]]:
    proc, url = start_server([*serve_args, *args.serve_arg])
    try:
        # warm up: first requests import and compile things
        with httpx.Client(base_url=url) as http:
            for body in BODIES * 20:
                http.post("/api/v1/motion", json=body).raise_for_status()
        phases = [
            ("GET /api/v1/info (baseline)", "GET", "/api/v1/info", 0.0),
            ("POST /api/v1/motion, closed loop", "POST", "/api/v1/motion", 0.0),
            (f"POST /api/v1/motion, {args.rate:g} req/s per client", "POST", "/api/v1/motion",
             args.rate),
        ]  # fmt: skip
        rows = []
        for name, method, path, rate in phases:
            cpu0 = cpu_seconds(proc.pid)
            r = asyncio.run(
                run_phase(
                    url,
                    method,
                    path,
                    clients=args.clients,
                    duration=args.duration,
                    max_requests=args.max_requests,
                    rate=rate,
                )
            )
            r["cpu_us"] = (cpu_seconds(proc.pid) - cpu0) / max(r["requests"], 1) * 1e6
            rows.append((name, r))
    finally:
        proc.terminate()
        proc.wait(10)
    return rows


def report(args: argparse.Namespace, rows: list[tuple[str, str, dict]], calls: list) -> None:
    print(f"\n{args.clients} concurrent clients, {args.duration:g} s per phase, loopback\n")
    head = (
        f"{'stack':<17} {'phase':<44} {'requests':>8} {'req/s':>7} {'p50 ms':>7} {'p99 ms':>7} "
        f"{'max ms':>7} {'errors':>6} {'server CPU µs/req':>17}"
    )
    print(head)
    print("-" * len(head))
    for stack, name, r in rows:
        print(
            f"{stack:<17} {name:<44} {r['requests']:>8} {r['rps']:>7.0f} {r['p50']:>7.2f} "
            f"{r['p99']:>7.2f} {r['max']:>7.1f} {r['errors']:>6} {r['cpu_us']:>17.0f}"
        )
    print("\nin-process, one call (best of 3):")
    for name, us in calls:
        print(f"  {name:<48} {us:>8.1f} µs")
    by_stack: dict[str, list[dict]] = {}
    for stack, _name, r in rows:
        by_stack.setdefault(stack, []).append(r)
    for stack, phases in by_stack.items():
        paced = phases[2]
        verdict = "met" if paced["p99"] < 20 and paced["errors"] == 0 else "MISSED"
        print(f"{stack}: target p99 < 20 ms with zero errors (paced phase): {verdict}")
    if len(by_stack) == 2:
        (a, pa), (b, pb) = by_stack.items()
        for i, what in ((1, "closed loop"), (2, "paced")):
            ratio = pb[i]["cpu_us"] / pa[i]["cpu_us"]
            print(f"server CPU per /api/v1/motion request, {what}: {b} = {ratio:.2f} × {a}")


if __name__ == "__main__":
    main()
