"""Every fenced example of the docs runs as written: manifests parse, python snippets and
``flowdir …`` commands run (on tiny generated clips and the sample clip).

An example that cannot run here is marked in its page (``<!-- example: NAME (not run:
why) -->`` before the fence) and listed below by name; only those are skipped. Pages that
are not marked yet (README.md, docs/web.md) have their unrunnable examples listed by the
start of their first line.
"""

from __future__ import annotations

import doctest
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest
from _clips import constant_motion_clip, moving_texture

ROOT = Path(__file__).resolve().parents[1]
PAGES = ("docs/batch.md", "docs/video.md", "docs/web.md", "README.md")

#: (page, example name): why it is not run. Nothing else is skipped.
NOT_RUN = {
    ("docs/batch.md", "scheduler"): "needs a remote scheduler",
    ("docs/batch.md", "cluster"): "needs a remote scheduler and workers",
    ("docs/batch.md", "bench"): "a benchmark of minutes",
    ("README.md", "make run"): "installs and starts the web app",
    ("README.md", "$ flowdir pair RubberWhale/"): "needs the Middlebury frames",
    ("README.md", "dask scheduler"): "needs a remote scheduler and workers",
    ("README.md", "$ flowdir video ../shared/data/real/car-detection"): (
        "needs the shared real clips; tests/test_real_clips.py checks what it shows"
    ),
    ("docs/web.md", "curl -F frame0=@a.png"): "needs a running server",
    ("docs/web.md", "id=$(curl -s -F file=@traffic.mp4"): "needs a running server",
}

#: Fenced blocks in these languages are examples; others (a folder layout) are text.
LANGS = {"bash", "sh", "console", "python", "csv"}


@dataclass
class Example:
    page: str
    name: str
    lang: str
    text: str
    marked_not_run: bool

    @property
    def id(self) -> str:
        return f"{self.page}:{self.name}"


def examples(page: str) -> list[Example]:
    text = (ROOT / page).read_text(encoding="utf-8")
    out = []
    pat = re.compile(
        r"(?:<!-- example: (?P<mark>[^\n]*?) -->\n)?^```(?P<lang>\w*)\n(?P<body>.*?)^```$",
        re.M | re.S,
    )
    for m in pat.finditer(text):
        lang = m["lang"]
        if lang not in LANGS:
            continue
        body = m["body"]
        mark = m["mark"] or ""
        name = mark.split(" (")[0].strip() if mark else _first(body)
        out.append(Example(page, name, lang, body, "not run" in mark))
    return out


def _first(body: str) -> str:
    line = body.strip().splitlines()[0]
    for key in {k for p, k in NOT_RUN if not p.startswith("docs/batch")}:
        if line.startswith(key):
            return key
    return line[:50]


ALL = [e for p in PAGES for e in examples(p)]


def test_marked_examples_are_the_listed_ones():
    marked = {(e.page, e.name) for e in ALL if e.marked_not_run}
    assert marked == {k for k in NOT_RUN if k[0] == "docs/batch.md"}
    names = {(e.page, e.name) for e in ALL}
    assert set(NOT_RUN) <= names, set(NOT_RUN) - names  # every listed one still exists
    assert any(e.page == "docs/batch.md" and e.lang == "csv" for e in ALL)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """A folder where the docs' names exist: clips/, more/, the manifest's videos."""
    d = tmp_path_factory.mktemp("docs")
    for sub in ("clips", "more", "north", "frames/site2"):
        (d / sub).mkdir(parents=True)
    constant_motion_clip(d / "clips" / "a.mp4", velocity=(2.0, 0.0), n=10, shape=(120, 160))
    constant_motion_clip(d / "more" / "b.mp4", velocity=(0.0, -2.0), n=8, shape=(120, 160))
    constant_motion_clip(d / "north" / "cam1.mp4", velocity=(0, -2), n=8, shape=(120, 160))
    frames = moving_texture((60, 80), [(1.5 * k, 0) for k in range(6)])
    for k, f in enumerate(frames):
        cv2.imwrite(str(d / "frames/site2" / f"f{k}.png"), np.clip(f, 0, 255).astype(np.uint8))
    (d / "src").symlink_to(ROOT / "src")  # src/flowdir/data/sample.mp4
    for e in ALL:  # the manifests first: commands before them on a page name them
        if e.lang == "csv":
            (d / e.name).write_text(e.text, encoding="utf-8")
    return d


def _commands(e: Example) -> list[str]:
    lines = e.text.splitlines()
    if e.lang == "console":
        return [line[2:] for line in lines if line.startswith("$ ")]
    return [line for line in lines if line.strip() and not line.lstrip().startswith("#")]


namespaces: dict[str, dict] = {}


@pytest.mark.parametrize("e", ALL, ids=[e.id for e in ALL])
def test_example_runs(e, workspace, monkeypatch):
    if (e.page, e.name) in NOT_RUN:
        pytest.skip(f"not run: {NOT_RUN[e.page, e.name]}")
    monkeypatch.chdir(workspace)
    if e.lang == "csv":
        from flowdir import batch

        found = batch.find_inputs([workspace / e.name])
        assert len(found) == len(e.text.strip().splitlines()) - 1
        return
    if e.lang == "python":
        ns = namespaces.setdefault(e.page, {})  # a page's snippets build on each other
        if e.text.lstrip().startswith(">>>"):
            test = doctest.DocTestParser().get_doctest(e.text, ns, e.id, e.page, 0)
            runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
            runner.run(test)
            assert runner.failures == 0
        else:
            exec(compile(e.text, e.id, "exec"), ns)
        return
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    for cmd in _commands(e):
        words = shlex.split(cmd, comments=True)
        if words and words[0] == "flowdir":
            words = [sys.executable, "-m", "flowdir", *words[1:]]
            cmd = shlex.join(words)
        p = subprocess.run(
            cmd, shell=True, cwd=workspace, env=env, capture_output=True, text=True, timeout=180
        )
        assert p.returncode == 0, (cmd, p.stdout[-2000:], p.stderr[-2000:])
