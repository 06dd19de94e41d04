"""Issue 15, video and CLI: out-of-order timestamps, a missing camera, the expected
pair count, picture formats, regions at the frame's edge, --expect normalised and
small wording (-0.00°, the timeline's direction axis)."""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import av
import numpy as np
import pytest
from _clips import constant_motion_clip, moving_texture

from flowdir import viz
from flowdir.cli import main
from flowdir.field import Region
from flowdir.video import AnalysisOptions, analyze_video, track
from flowdir.video.options import OptionError
from flowdir.video.sources import SourceInfo, _Options, _Source

N, FPS = 30, 25


def _bframes_mp4(path: Path) -> Path:
    """An H.264 mp4 with B-frames: packets in decode order, pts in presentation order."""
    frames = moving_texture((96, 128), [(2 * k, 0) for k in range(N)])
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=FPS)
        s.width, s.height, s.pix_fmt = 128, 96, "yuv420p"
        s.options = {"crf": "12", "preset": "veryfast", "bf": "3"}
        for k, img in enumerate(frames):
            g = np.clip(np.round(img), 0, 255).astype(np.uint8)
            f = av.VideoFrame.from_ndarray(np.dstack([g, g, g]), format="rgb24")
            f.pts = k
            for p in s.encode(f):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return path


def _remux(src: Path, dst: Path, new_pts) -> Path:
    """``src`` with each packet's pts replaced by ``new_pts(packet, sorted_pts)``."""
    with av.open(str(src)) as i:
        vals = sorted(p.pts for p in i.demux(i.streams.video[0]) if p.size)
    with av.open(str(src)) as i, av.open(str(dst), "w") as o:
        si = i.streams.video[0]
        so = o.add_stream_from_template(si)
        for p in i.demux(si):
            if not p.size:
                continue
            p.pts = new_pts(p, vals)
            p.stream = so
            o.mux(p)
    return dst


def _decoded_pts(path: Path) -> list[int]:
    with av.open(str(path)) as c:
        return [f.pts for f in c.decode(c.streams.video[0])]


@pytest.fixture(scope="module")
def bclip(tmp_path_factory):
    return _bframes_mp4(tmp_path_factory.mktemp("bf") / "b.mp4")


def _assert_in_order(res, n_pairs):
    ts = [r["t"] for r in res.rows]
    assert res.summary["pairs"] == n_pairs
    assert res.problem is None  # no false "truncated?"
    assert np.all(np.diff(ts) > 0)
    assert np.allclose(np.diff(ts), 1 / FPS, atol=1e-3)  # the true frame spacing
    assert res.summary["frames_skipped"] == {"repeated_timestamp": 0, "out_of_order": 0}


def test_decode_order_pts_are_put_in_order(bclip, tmp_path):
    # B-frames muxed with their dts as pts: the decoder's pictures carry scrambled times
    bad = _remux(bclip, tmp_path / "dts.mp4", lambda p, v: p.dts)
    pts = _decoded_pts(bad)
    assert any(b < a for a, b in itertools.pairwise(pts)), "the clip should be out of order"
    res = analyze_video(bad, method="fast", workers=1)
    _assert_in_order(res, len(pts) - 1)
    assert res.summary["frames_retimed"] > 0
    assert any("out-of-order timestamps" in w for w in res.summary["warnings"])
    # the motion is +2 px per frame to the right: right times give 50 px/s, direction 0
    assert res.summary["speed"] == pytest.approx(2 * FPS, rel=0.1)
    assert abs(res.summary["dominant_direction_deg"]) < 5


def test_non_monotonic_pts_at_the_end_are_not_truncation(bclip, tmp_path):
    # a muxer writing the last six pts backwards (and two swapped early on): the last
    # frame decoded is not the latest, which made a false "truncated?" and exit 1
    def scramble(p, vals):
        perm = {v: v for v in vals}
        for a, b in zip(vals[-6:], vals[-6:][::-1], strict=True):
            perm[a] = b
        perm[vals[3]], perm[vals[4]] = vals[4], vals[3]
        return perm[p.pts] + 8 * (vals[1] - vals[0])  # pts ≥ dts, as mp4 wants

    bad = _remux(bclip, tmp_path / "scrambled.mp4", scramble)
    pts = _decoded_pts(bad)
    assert pts[-1] < max(pts)
    res = analyze_video(bad, method="fast", workers=1)
    _assert_in_order(res, N - 1)
    assert res.summary["frames_retimed"] == 6


def test_a_monotonic_clip_is_not_retimed(bclip):
    res = analyze_video(bclip, method="fast", workers=1, keep_rows=False)
    assert res.summary["pairs"] == N - 1 and res.summary["frames_retimed"] == 0
    assert res.summary["warnings"] == []


class _Listed(_Source):
    """A source of given times (what a file with broken timestamps hands on)."""

    def __init__(self, times):
        self.times = times
        self.opts = _Options()
        self.info = SourceInfo("listed", "file", 64, 48, None, None, len(times))
        self.tex = moving_texture((48, 64), [(k, 0) for k in range(len(times))])

    def _frames(self):
        for i, t in enumerate(self.times):
            yield i, t, i

    def _convert(self, i):
        return np.clip(self.tex[i], 0, 255).astype(np.uint8), None


def test_skipped_frames_are_counted_by_reason():
    src = _Listed([0.0, 0.04, 0.04, 0.08, 0.02, 0.12])
    pairs = list(track(src, method="fast", workers=1))
    assert len(pairs) == 3
    assert src.skipped == {"repeated_timestamp": 1, "out_of_order": 1}
    from flowdir.video.pipeline import _warnings

    (w,) = _warnings(src, AnalysisOptions())
    assert "2 frame(s) skipped" in w and "same time" in w and "before" in w


def test_missing_camera_is_one_line_on_stderr():
    p = subprocess.run(
        [sys.executable, "-m", "flowdir", "video", "7", "--quiet"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().splitlines() == ["flowdir: error: 7: cannot open the camera or stream"]


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """25 fps, 20 frames."""
    return constant_motion_clip(tmp_path_factory.mktemp("clip") / "c.mp4")


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"max_frames": 5},
        {"end": 0.4},
        {"start": 0.2},
        {"start": 0.2, "end": 0.5, "step": 2},
        {"step": 3, "max_frames": 4},
        {"end": 0.41, "step": 2},
    ],
)
def test_the_expected_pair_count_honours_the_range(clip, kw):
    totals = []
    res = analyze_video(
        clip, method="fast", workers=1, keep_rows=False,
        progress=lambda done, total: totals.append(total), **kw,
    )  # fmt: skip
    assert set(totals) == {res.summary["pairs"]}, (kw, totals, res.summary["pairs"])


@pytest.mark.parametrize(("name", "magic"), [("t.png", b"\x89PNG"), ("t.jpg", b"\xff\xd8"),
                                             ("t.JPEG", b"\xff\xd8")])  # fmt: skip
def test_plot_is_written_in_the_format_its_suffix_names(clip, tmp_path, name, magic):
    analyze_video(clip, method="fast", workers=1, max_frames=4, plot=tmp_path / name)
    assert (tmp_path / name).read_bytes().startswith(magic)


def test_an_unknown_plot_suffix_is_refused_before_the_work(clip, tmp_path):
    with pytest.raises(OptionError, match=r"plot .*t\.gif.*\.png, \.jpg, \.jpeg") as e:
        analyze_video(clip, plot=tmp_path / "t.gif", progress=lambda *a: pytest.fail("ran"))
    assert e.value.field == "plot"
    assert not (tmp_path / "t.gif").exists()


def test_save_png_writes_jpeg_for_a_jpg_name(tmp_path):
    img = np.zeros((8, 8, 3), np.uint8)
    assert viz.save_png(tmp_path / "a.jpg", img).read_bytes().startswith(b"\xff\xd8")
    assert viz.save_png(tmp_path / "a.png", img).read_bytes().startswith(b"\x89PNG")


@pytest.mark.parametrize(
    "region",
    [
        Region("edge", rect=(100, 10, 50, 20)),  # 128 px wide: reaches x = 150
        Region("top", rect=(10, -5, 20, 20)),
        Region("poly", polygon=((10, 10), (140, 10), (10, 40))),
    ],
)
def test_a_region_partly_outside_the_frame_is_an_error(clip, region):
    with pytest.raises(OptionError, match=rf"region {region.name} .*128×96 frame") as e:
        next(track(clip, method="fast", regions=[region]))
    assert e.value.field == "roi"


def test_a_region_on_the_frame_edge_is_fine(clip):
    p = next(track(clip, method="fast", workers=1, regions=[Region("all", rect=(0, 0, 128, 96))]))
    assert "all" in p.regions


@pytest.mark.parametrize(("text", "centre"), [("400±30", 40.0), ("270±30", -90.0),
                                              ("-190±20", 170.0)])  # fmt: skip
def test_expect_is_normalised_and_said(text, centre):
    o = AnalysisOptions(expect=text)
    assert o.expect.center == centre
    (n,) = o.notices
    assert text in n and f"{centre:g}±" in n
    # kept through a replace that leaves expect alone, and as a dict per scope
    from flowdir.video.options import resolve

    assert resolve(o, {"smooth": 3}).notices == o.notices
    assert AnalysisOptions(expect={"frame": text}).expect["frame"].center == centre
    assert AnalysisOptions(expect="90±30").notices == ()
    assert AnalysisOptions(expect="180±30").expect.center == 180


def test_expect_normalised_shows_in_the_summary(clip):
    res = analyze_video(clip, method="fast", workers=1, max_frames=3, expect="400±30")
    assert any("read as 40±30" in w for w in res.summary["warnings"])


@pytest.mark.parametrize(
    ("args", "shown"),
    [
        (["--dx", "5", "--dy", "0.00001"], "0.00°"),
        (["--dx", "5", "--dy", "0.00001", "--range", "unsigned"], "0.00°"),
        (["--dx", "-5", "--dy", "-0.00001"], "180.00°"),
    ],
)
def test_calc_prints_no_negative_zero(capsys, args, shown):
    assert main(["calc", *args, "--dt", "1"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("direction"))
    assert line.split()[1] == shown, line


@pytest.mark.parametrize("direction", [0.0, 90.0, 135.0, -100.0, 179.0])
def test_timeline_axis_labels_one_turn(direction):
    rows = [
        {"t": k * 0.04, "scope": "frame", "direction_deg": direction, "speed": 1.0,
         "reference": "right-ccw", "speed_unit": "px/s"}
        for k in range(5)
    ]  # fmt: skip
    fig = viz.timeline(rows)
    try:
        labels = [t.get_text() for t in fig.axes[0].get_yticklabels()]
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)
    assert len(set(labels)) == len(labels), labels
    shown = [float(x.split()[0]) for x in labels]
    assert np.all(np.diff(shown) == 45) and shown[-1] - shown[0] == 360
    for x in labels:  # the wrapped equivalent, where given, is the same direction
        if "(=" in x:
            v, w = float(x.split()[0]), float(x.split("(=")[1].rstrip(")"))
            assert (v - w) % 360 == 0 and -180 < w <= 180


def test_pair_says_camera_still_or_the_scene_moves(tmp_path, capsys):
    import cv2

    from flowdir import evaluate

    a = evaluate.texture((96, 128), seed=3)
    for name, img in (("a.png", a), ("b.png", evaluate.fourier_shift(a, 2.0, -1.0))):
        cv2.imwrite(str(tmp_path / name), np.clip(np.round(img), 0, 255).astype(np.uint8))

    def camera_line(second):
        assert main(["pair", str(tmp_path / "a.png"), str(tmp_path / second)]) == 0
        out = capsys.readouterr().out
        return next(x for x in out.splitlines() if x.startswith("camera"))

    still, moving = camera_line("a.png"), camera_line("b.png")
    assert "moves still" not in still and still.split()[1] == "still,", still
    assert "the scene moves" in moving and "°" in moving, moving


@pytest.mark.parametrize("kw", [{"start": 0.17}, {"start": 0.2, "end": 0.33}, {"end": 0.4}])
def test_the_expected_pair_count_of_an_image_sequence(tmp_path, kw):
    import cv2

    for k, img in enumerate(moving_texture((48, 64), [(k, 0) for k in range(12)])):
        cv2.imwrite(str(tmp_path / f"f{k}.png"), np.clip(img, 0, 255).astype(np.uint8))
    totals = []
    res = analyze_video(
        tmp_path, method="fast", workers=1, keep_rows=False, fps=25,
        progress=lambda done, total: totals.append(total), **kw,
    )  # fmt: skip
    assert set(totals) == {res.summary["pairs"]}, (kw, totals, res.summary["pairs"])


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "flowdir", "video", *map(str, args), "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_cli_refuses_an_unknown_plot_suffix_naming_the_flag(clip, tmp_path):
    p = _cli(clip, "--plot", tmp_path / "t.gif")
    assert p.returncode == 2
    (line,) = p.stderr.strip().splitlines()
    assert line.startswith("flowdir: error: --plot ") and ".jpg" in line, line


def test_cli_says_the_expectation_was_normalised(clip):
    p = _cli(clip, "--expect", "400±30", "--max-frames", "3")
    assert p.returncode == 0, p.stderr
    assert "flowdir: warning: expect 400±30 is read as 40±30" in p.stderr
