"""The annotated video: tracks, counting lines and still pairs drawn; the threaded writer."""

from __future__ import annotations

import shutil
import stat
import time
import tracemalloc
from pathlib import Path

import av
import numpy as np
import pytest

from flowdir import viz
from flowdir.field import FlowField
from flowdir.motion import FlowdirError
from flowdir.objects.lines import CountingLine, LineCounter
from flowdir.objects.segment import MovingObject
from flowdir.objects.tracks import Tracker
from flowdir.overlay import LINE_COLOR
from flowdir.video.annotate import AnnotatedWriter

H, W = 240, 320
GRAY = 110


def _frame() -> np.ndarray:
    return np.full((H, W, 3), GRAY, np.uint8)


def _flow(dx: float = 0.0, dy: float = 0.0) -> FlowField:
    return FlowField(np.full((H, W), dx, np.float32), np.full((H, W), dy, np.float32), dt=0.04)


TRACKS = [
    {"id": 1, "box": (150, 95, 60, 30), "trail": [(150, 115), (165, 113), (180, 110)],
     "velocity": (120.0, 0.0)},
    {"id": 2, "box": (230, 150, 50, 40), "trail": [(270, 175), (262, 172), (255, 170)],
     "velocity": (-80.0, 0.0)},
]  # fmt: skip
LINE = CountingLine("V", 100, 60, 100, 220)


def _changed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a != b).any(axis=2)


def test_track_boxes_have_their_colour_at_the_edges():
    flow = _flow(2.0, 0.0)
    img = viz.annotate_frame(_frame(), flow, flow.statistics(), t=0.0, tracks=TRACKS)
    for tr in TRACKS:
        x, y, w, h = tr["box"]
        col = viz.track_color(tr["id"])
        # the middle of the edges the velocity arrow does not cross
        back = x + w if tr["velocity"][0] < 0 else x
        for px, py in ((back, y + h // 2), (x + w // 2, y + h)):
            assert tuple(img[py, px]) == col, (tr["id"], px, py)
    assert viz.track_color(1) != viz.track_color(2)
    assert viz.track_color(7) == viz.track_color(7)  # stable


def test_a_track_label_under_the_info_panel_stays_visible():
    # the id label sits just above the box's top-left corner; with the box right under
    # the dial's text panel (top left of the frame), the panel used to darken it away
    flow = _flow(2.0, 0.0)
    track = {"id": 3, "box": (90, 40, 80, 60), "trail": [], "velocity": (50.0, 0.0)}
    img = viz.annotate_frame(_frame(), flow, flow.statistics(), t=0.0, tracks=[track])
    col = np.array(viz.track_color(3))
    # the label's filled background: just above and right of the corner
    patch = img[26:40, 89:100].reshape(-1, 3)
    assert (np.abs(patch.astype(int) - col).max(axis=1) <= 1).mean() > 0.5


def _obj(x: float) -> MovingObject:
    """A 20 × 20 px object centred at (x, 160), moving right at 100 px/s."""
    return MovingObject((int(x) - 10, 150, 20, 20), 400.0, (x, 160.0), 100.0, 0.0, 100.0,
                        0.0, 1.0, 1.0, 0.1, 0.1, 25, 4)  # fmt: skip


def _tracked():
    """A tracker that has followed one such object over 5 pairs, and its live tracks."""
    tracker = Tracker(min_hits=2)
    for k in range(5):
        live = tracker.update([_obj(60 + 4 * k)], t=k * 0.04)
    return tracker, live


def test_real_tracks_are_drawn_from_their_attributes():
    _, live = _tracked()
    assert [t.id for t in live] == [1]
    flow = _flow()
    img = viz.annotate_frame(_frame(), flow, flow.statistics(), tracks=live, still=True)
    bx, by, bw, bh = live[0].box
    assert tuple(img[int(round(by + bh)), int(round(bx + bw / 2))]) == viz.track_color(1)


def test_line_counts_are_written_and_change():
    flow = _flow()
    stats = flow.statistics()
    base = viz.annotate_frame(_frame(), flow, stats, still=True)
    zero = viz.annotate_frame(_frame(), flow, stats, lines=[LINE], line_counts={"V": (0, 0)})
    some = viz.annotate_frame(_frame(), flow, stats, lines=[LINE], line_counts={"V": (3, 12)})
    # the segment itself, in the line colour
    assert tuple(zero[140, 100]) == LINE_COLOR
    assert _changed(base, zero)[100:200, 98:103].all()
    # only the count labels differ, beside the two heading arrows (right: 0°, left: 180°)
    diff = _changed(zero, some)
    ys = np.nonzero(diff)[0]
    assert diff.any() and ys.min() > 110 and ys.max() < 170
    assert diff[:, 100:].any() and diff[:, :100].any()  # both headings' labels
    # a LineCounter gives its own counts
    counter = LineCounter([LINE])
    for k, x in enumerate([90, 95, 104, 108, 112]):
        counter.update([(1, (x, 140.0))], t=k * 0.04)
    assert counter.counts("V") == (1, 0)
    one = viz.annotate_frame(_frame(), flow, stats, lines=counter)
    assert _changed(zero, one)[:, 100:].any() and not _changed(zero, one)[:, :95].any()


def test_still_pair_has_no_arrows_outside_the_boxes():
    flow = _flow(3.0, 1.0)  # the flow moves, but the pair is judged still
    stats = flow.statistics()
    frame = _frame()
    moving = viz.annotate_frame(frame, flow, stats, tracks=TRACKS)
    still = viz.annotate_frame(frame, flow, stats, tracks=TRACKS, still=True)
    outside = np.ones((H, W), bool)
    outside[:80, :] = False  # the compass and its panel
    for tr in TRACKS:
        x, y, w, h = tr["box"]
        outside[max(0, y - 20) : y + h + 6, max(0, x - 20) : x + w + 6] = False  # + trail, id
    assert not _changed(frame, still)[outside].any()
    assert _changed(frame, moving)[outside].any()  # the flow's arrows and the tracks'
    assert np.array_equal(frame, _frame())  # drawn on a copy


def test_camera_note_and_gray_input():
    flow = _flow(2.0, 0.0)
    stats = flow.statistics(camera="affine")
    gray = np.full((H, W), GRAY, np.uint8)
    img = viz.annotate_frame(gray, flow, stats)
    assert img.shape == (H, W, 3)
    from flowdir.overlay import _camera_note

    note = _camera_note(stats)
    assert note is not None and note.startswith("camera: ")
    with pytest.raises(FlowdirError, match="flow is"):
        viz.annotate_frame(np.zeros((10, 10, 3), np.uint8), flow, stats)


# --- the writer ---------------------------------------------------------------------


def _decode(path: Path) -> tuple[list[np.ndarray], list[float]]:
    with av.open(str(path)) as c:
        frames = list(c.decode(video=0))
    return [f.to_ndarray(format="rgb24") for f in frames], [float(f.time) for f in frames]


def test_writer_keeps_frame_count_and_true_times(tmp_path):
    times = [0.0, 0.04, 0.081, 0.12, 0.2, 0.24, 0.3, 0.34, 0.38, 0.5, 0.54, 0.58]
    out = tmp_path / "a.mp4"
    with AnnotatedWriter(out, 96, 64, 25.0) as w:
        for k, t in enumerate(times):
            img = np.zeros((64, 96, 3), np.uint8)
            img[:, : 8 * (k + 1)] = (220, 40, 30)
            w.write(img, t)
    frames, got = _decode(out)
    assert len(frames) == len(times)
    assert got == pytest.approx(times, abs=5e-4)
    assert frames[3][30, 20] == pytest.approx((220, 40, 30), abs=12)
    assert not list(tmp_path.glob(".*tmp*"))  # the temporary file became the video


class _SlowStream:
    """An encoder that takes its time: the producer must wait for it."""

    def __init__(self, stream, delay: float) -> None:
        self._s, self.delay = stream, delay

    def encode(self, frame=None):
        time.sleep(self.delay)
        return self._s.encode(frame)


def test_writer_500_frames_memory_bounded(tmp_path):
    out = tmp_path / "long.mp4"
    n, h, w = 500, 240, 320  # 230 kB a frame: 115 MB if nothing held the producer back
    tracemalloc.start()
    try:
        wr = AnnotatedWriter(out, w, h, 30.0, queue_size=4)
        wr.s = _SlowStream(wr.s, 0.002)
        most = 0
        start = time.perf_counter()
        for k in range(n):
            img = np.full((h, w, 3), k % 256, np.uint8)
            wr.write(img, k / 30)
            most = max(most, wr._q.qsize())
        took = time.perf_counter() - start
        wr.close()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert most <= 4
    assert took >= (n - 8) * 0.002  # the producer waited for the slow encoder
    assert peak < 40e6, peak
    frames, times = _decode(out)
    assert len(frames) == n
    assert times[-1] == pytest.approx((n - 1) / 30, abs=1e-3)


def _unwritable_folder(tmp_path: Path) -> Path:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(stat.S_IRUSR | stat.S_IXUSR)
    for folder in (ro, Path("/sys")):  # root writes anywhere but in /sys
        try:
            (folder / ".flowdir-probe").touch()
        except OSError:
            return folder
        (folder / ".flowdir-probe").unlink()
    pytest.skip("no folder this user cannot write to")


def test_writer_unwritable_folder_is_one_error_naming_the_path(tmp_path):
    target = _unwritable_folder(tmp_path) / "out.mp4"
    try:
        with pytest.raises(FlowdirError, match=r"out\.mp4") as info:
            AnnotatedWriter(target, 64, 48, 25.0)
        assert str(target) in str(info.value)
    finally:
        (tmp_path / "ro").chmod(stat.S_IRWXU)


def test_writer_error_in_the_thread_surfaces_once(tmp_path):
    folder = tmp_path / "gone"
    folder.mkdir()
    target = folder / "out.mp4"
    wr = AnnotatedWriter(target, 64, 48, 25.0)
    shutil.rmtree(folder)  # the encoder's first packet cannot be written
    errors = []
    try:
        for k in range(200):
            wr.write(np.zeros((48, 64, 3), np.uint8), k * 0.04)
            time.sleep(0.001)
    except FlowdirError as exc:
        errors.append(exc)
    try:
        wr.close()
    except FlowdirError as exc:
        errors.append(exc)
    wr.close()  # closed: nothing more
    assert len(errors) == 1 and str(target) in str(errors[0])


def test_static_layer_blends_as_alpha_over_the_frame():
    """The dial's disc is white at alpha 0.7 over the frame: inside it, away from the
    ring and the letters, a pixel is 0.3 · frame + 0.7 · 255 (±1 for rounding), whatever
    the frame there; outside the layer the frame is untouched."""
    from flowdir.overlay import _dial, _dial_geometry

    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    before = img.copy()
    _dial(H, W).blend(img)
    r, (cx, cy), _ = _dial_geometry(H, W)
    ys, xs = np.mgrid[:H, :W]
    d = np.hypot(xs - cx, ys - cy)
    inside = (d < r - 3) & (np.abs(xs - cx) < 0.3 * r) & (np.abs(ys - cy) < 0.3 * r)
    want = 0.3 * before[inside].astype(float) + 0.7 * 255
    assert inside.sum() > 50
    assert np.abs(img[inside].astype(float) - want).max() <= 1.0
    far = d > r + 8  # beyond the disc's anti-aliased edge
    assert np.array_equal(img[far], before[far])


def test_annotation_draws_later_what_was_there_when_it_was_read():
    """viz.annotation reads the tracks, the counts and the flow when called: what changes
    before the drawing (the next pairs' tracking, counting, a new flow) is not drawn."""

    tracker, live = _tracked()
    counter = LineCounter([LINE])
    flow = _flow(2.0, 1.0)
    stats = flow.statistics()
    kw = {"t": 0.2, "tracks": live, "lines": counter.lines, "line_counts": counter}
    now = viz.annotate_frame(_frame(), flow, stats, **kw)
    draw = viz.annotation(_frame(), flow, stats, **kw)
    for k in range(5, 16):  # the track moves on and crosses the line
        live = tracker.update([_obj(60 + 4 * k)], t=k * 0.04)
        counter.update([(tr.id, tr.position) for tr in live], t=k * 0.04)
    flow.dx[:] = -3.0  # a flow must not be read after annotation() returns
    assert counter.counts("V") != (0, 0)
    assert np.array_equal(draw(), now)
    assert not np.array_equal(viz.annotate_frame(_frame(), flow, stats, **kw), now)


def test_writer_takes_a_function_that_draws_the_frame(tmp_path):
    out = tmp_path / "f.mp4"
    with AnnotatedWriter(out, 96, 64, 25.0) as w:
        for k in range(4):
            w.write(lambda k=k: np.full((64, 96, 3), 60 * k, np.uint8), k * 0.04)
    frames, got = _decode(out)
    assert len(frames) == 4 and got == pytest.approx([0.0, 0.04, 0.08, 0.12], abs=5e-4)
    assert frames[3][30, 20] == pytest.approx((180, 180, 180), abs=6)
    w = AnnotatedWriter(tmp_path / "g.mp4", 96, 64, 25.0)
    w.write(lambda: np.zeros((64, 96), np.uint8), 0.0)  # not RGB: the encoder's error
    with pytest.raises(FlowdirError, match=r"g\.mp4.*RGB uint8"):
        w.close()
    assert not (tmp_path / "g.mp4").exists()
