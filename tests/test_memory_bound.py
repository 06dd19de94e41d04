"""refine.halved's reused flow buffer on large frames (the 1080p memory bound, issue 14).

The buffer reuse must not be visible: the same flow as a freshly allocated buffer, bit
for bit, and a flow (or any view of it) that the caller still holds is never written
again by a later call, in this thread or another.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from flowdir.estimators import opencv, refine

H, W = 720, 1280  # a float32 plane of 3.7 MB: reused (refine.REUSE_PLANE)


def _frames(seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    a = rng.integers(0, 256, (H, W), dtype=np.uint8)
    return a, np.roll(a, (2, 3), axis=(0, 1))


def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A solver whose flow depends on every pixel of both frames (a new array per call)."""
    return np.dstack([a * np.float32(0.01), b * np.float32(-0.02)]).astype(np.float32)


def _fresh(a: np.ndarray, b: np.ndarray, monkeypatch: pytest.MonkeyPatch) -> np.ndarray:
    """The flow with a new buffer of its own (reuse off)."""
    with monkeypatch.context() as m:
        m.setattr(refine, "REUSE_PLANE", 1 << 62)
        return refine.halved(_solve, a, b).copy()


def test_large_frames_reuse_a_dropped_buffer() -> None:
    assert H * W * 4 >= refine.REUSE_PLANE
    a, b = _frames(0)
    first = refine.halved(_solve, a, b)
    ptr = first.__array_interface__["data"][0]
    del first
    second = refine.halved(_solve, *_frames(1))
    assert second.__array_interface__["data"][0] == ptr  # the same pages again


def test_reused_buffer_gives_the_fresh_buffers_flow(monkeypatch: pytest.MonkeyPatch) -> None:
    for seed in range(3):  # the second and third reuse the first's buffer
        a, b = _frames(seed)
        flow = refine.halved(_solve, a, b)
        assert flow.shape == (H, W, 2) and flow.dtype == np.float32
        np.testing.assert_array_equal(flow, _fresh(a, b, monkeypatch))
        del flow


def test_reused_buffer_gives_dis_flow_bit_for_bit(monkeypatch: pytest.MonkeyPatch) -> None:
    a, b = _frames(3)

    def dis(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return opencv.dis(x, y, preset="ultrafast")

    with monkeypatch.context() as m:
        m.setattr(refine, "REUSE_PLANE", 1 << 62)
        want = refine.halved(dis, a, b).copy()
    refine.halved(dis, *_frames(4))  # leaves this thread a buffer to reuse
    np.testing.assert_array_equal(refine.halved(dis, a, b), want)


@pytest.mark.parametrize("keep", ["flow", "view", "plane"])
def test_a_held_flow_is_never_overwritten(keep: str) -> None:
    a, b = _frames(5)
    flow = refine.halved(_solve, a, b)
    want = flow.copy()
    # the flow itself, a slice of it, or one component (a strided view of its plane)
    held = {"flow": flow, "view": flow[100:200, 50:], "plane": flow[..., 0]}[keep]
    copy = np.array(held)
    del flow
    later = [refine.halved(_solve, *_frames(seed)) for seed in (6, 7)]
    np.testing.assert_array_equal(held, copy)
    for f in later:
        assert not np.shares_memory(f, held)
    if keep == "flow":
        np.testing.assert_array_equal(held, want)


def test_other_threads_never_write_a_held_flow() -> None:
    a, b = _frames(8)
    flow = refine.halved(_solve, a, b)
    want = flow.copy()
    out: list[np.ndarray] = []

    def work() -> None:
        for seed in (9, 10, 11):
            out.append(refine.halved(_solve, *_frames(seed)))
            out[-1] = out[-1].copy()  # drops the flow: the thread's buffer is free again

    threads = [threading.Thread(target=work) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    np.testing.assert_array_equal(flow, want)
    assert len(out) == 6


def test_small_frames_get_a_new_buffer_each_call() -> None:
    rng = np.random.default_rng(12)
    a = rng.integers(0, 256, (480, 640), dtype=np.uint8)
    assert 480 * 640 * 4 < refine.REUSE_PLANE
    flows = [refine.halved(_solve, a, a) for _ in range(2)]
    assert not np.shares_memory(flows[0], flows[1])
    kept = getattr(refine._buffers, "flow", None)  # this thread's large buffer, if any
    del flows
    refine.halved(_solve, a, a)
    assert getattr(refine._buffers, "flow", None) is kept  # small buffers are not kept
