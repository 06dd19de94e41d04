"""One `flowdir serve` and one headless Chromium for the browser tests (tests/test_web_*.py).

The test modules wrap these generators in their module-scoped ``server`` and ``browser``
fixtures; each module keeps its own skip when Chromium or playwright is absent.
"""

from __future__ import annotations

import re
import select
import subprocess
import sys
import time

import pytest

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]  # fmt: skip


def serve(tmp_path_factory, *, start_s=60.0):
    """Yield the URL of `flowdir serve` on a free loopback port (port 0; read from its log).

    Fails the test when the server has not said where it runs within ``start_s`` seconds;
    terminates it after the yield.
    """
    data = tmp_path_factory.mktemp("data")
    cmd = [sys.executable, "-m", "flowdir", "serve", "--port", "0", "--data-dir", str(data),
           "--no-access-log", "--log-level", "info"]  # fmt: skip
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    url, log, deadline = None, [], time.monotonic() + start_s
    while url is None and time.monotonic() < deadline:
        if select.select([proc.stderr], [], [], 0.5)[0]:
            line = proc.stderr.readline()
            if not line and proc.poll() is not None:
                break
            log.append(line)
            m = re.search(r"running on (http://127\.0\.0\.1:\d+)", line)
            url = m.group(1) if m else None
    if url is None:
        proc.kill()
        pytest.fail("flowdir serve did not start:\n" + "".join(log))
    yield url
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()


def launch():
    """Yield a headless Chromium (playwright) browser; closed after the yield."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()
