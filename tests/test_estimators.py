"""Estimators against exact synthetic truth; the registry, presets and input checking."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from flowdir import evaluate
from flowdir.cli import main
from flowdir.estimators import (
    PRESETS,
    Bound,
    Tracks,
    estimate,
    get_method,
    measured,
    method_names,
    methods,
    track_features,
)
from flowdir.estimators.horn_schunck import horn_schunck
from flowdir.estimators.pyramid import coarse_to_fine, gaussian_pyramid, resize_flow, warp
from flowdir.field import FlowField
from flowdir.motion import FlowdirError

SHAPE = (96, 96)
SHIFT = (2.3, -1.4)  # px, right and up on screen


@pytest.fixture(scope="module")
def shifted() -> evaluate.Pair:
    """A periodic texture moved by SHIFT with a Fourier phase shift: exact truth."""
    a = evaluate.texture(SHAPE, seed=11)
    b = evaluate.fourier_shift(a, *SHIFT)
    truth = FlowField(np.full(SHAPE, SHIFT[0]), np.full(SHAPE, SHIFT[1]))
    return evaluate.Pair("shift", a, b, truth)


def _interior(f: FlowField, margin: int = 12) -> FlowField:
    s = np.s_[margin:-margin, margin:-margin]
    return FlowField(f.dx[s], f.dy[s])


# Direction tolerance (median over interior pixels, degrees) and EPE bound (px) per
# method for a 2.7 px shift of a well-textured image. Loose ones are the methods
# that are weak on this kind of input (sparse interpolation, coarse parameterisation).
TOLERANCE = {
    "pcaflow": (5.0, 0.5),
    "rlof": (5.0, 0.5),
    "lucas-kanade": (3.0, 0.3),
}


@pytest.mark.parametrize("name", method_names())
def test_every_method_recovers_a_rigid_shift(name: str, shifted: evaluate.Pair) -> None:
    flow = estimate(shifted.frame0, shifted.frame1, method=name)
    assert flow.shape == SHAPE and flow.method == name
    inner, truth = _interior(flow), _interior(shifted.truth)
    deg, px = TOLERANCE.get(name, (2.0, 0.2))
    assert np.median(evaluate.direction_error(inner, truth)) < deg
    assert np.median(evaluate.endpoint_error(inner, truth)) < px


def test_presets_are_ordered_on_synthetic_truth() -> None:
    pairs = evaluate.synthetic_suite((96, 128), seed=5)
    epe = {
        p: np.mean(
            [evaluate.score(estimate(q.frame0, q.frame1, method=p), q.truth).epe for q in pairs]
        )
        for p in PRESETS
    }
    assert PRESETS == ("fast", "balanced", "accurate")
    assert epe["accurate"] <= epe["balanced"] <= epe["fast"]


@pytest.mark.parametrize(
    ("preset", "baseline"),
    [("fast", "dis-fast"), ("balanced", "dis-medium"), ("accurate", "deepflow")],
)
def test_presets_beat_their_raw_baseline_on_synthetic_truth(preset: str, baseline: str) -> None:
    # The presets were tuned on Middlebury only; exact synthetic truth is held-out data.
    pairs = evaluate.synthetic_suite((96, 128), seed=6)

    def mean_epe(method: str) -> float:
        return float(np.mean([
            evaluate.score(estimate(q.frame0, q.frame1, method=method), q.truth).epe for q in pairs
        ]))  # fmt: skip

    assert mean_epe(preset) < mean_epe(baseline)


# --- the field it returns ------------------------------------------------------------------


def test_dt_fps_params_and_method_are_recorded(shifted: evaluate.Pair) -> None:
    f = estimate(shifted.frame0, shifted.frame1, method="dis-fast", fps=50, patch_stride=3)
    assert f.dt == pytest.approx(0.02)
    assert f.method == "dis-fast"
    assert f.params["patch_stride"] == 3 and f.params["preset"] == "fast"
    assert f.valid is None
    m = f.motion()
    assert np.median(m.vx) == pytest.approx(SHIFT[0] / 0.02, rel=0.05)
    # dy < 0 is up on screen: the default right-ccw direction is positive (~31°)
    expected = np.degrees(np.arctan2(-SHIFT[1], SHIFT[0]))
    assert np.nanmedian(m.direction) == pytest.approx(expected, abs=2)


def test_consistency_marks_pixels_that_leave_the_frame() -> None:
    a = evaluate.texture(SHAPE, seed=3)
    b = np.roll(a, 4, axis=1)  # exact 4 px shift to the right (periodic texture)
    f = estimate(a, b, method="dis-medium", consistency=True)
    assert f.valid is not None and f.valid.shape == SHAPE
    assert not f.valid[:, -3:].any()  # their flow lands outside frame1
    assert f.valid[8:-8, 8:-16].mean() > 0.95


def test_frame_dtypes_colour_and_paths_give_the_same_motion(
    shifted: evaluate.Pair, tmp_path
) -> None:
    a, b = shifted.frame0, shifted.frame1
    lo, hi = min(a.min(), b.min()), max(a.max(), b.max())
    ref = estimate(a, b, method="dis-medium")
    as_unit = estimate((a - lo) / (hi - lo), (b - lo) / (hi - lo), method="dis-medium")
    as_u16 = estimate(
        ((a - lo) * 200).astype(np.uint16), ((b - lo) * 200).astype(np.uint16), method="dis-medium"
    )
    for f in (as_unit, as_u16):
        assert np.abs(f.to_array() - ref.to_array()).mean() < 0.05
    u8 = [np.clip(np.rint(x), 0, 255).astype(np.uint8) for x in (a, b)]
    colour = [cv2.merge([x, x, x]) for x in u8]
    paths = []
    for i, img in enumerate(colour):
        p = tmp_path / f"f{i}.png"
        cv2.imwrite(str(p), img)
        paths.append(p)
    from_paths = estimate(*paths, method="dis-medium")
    from_colour = estimate(*colour, method="dis-medium")
    np.testing.assert_allclose(from_paths.to_array(), from_colour.to_array())
    assert np.median(from_paths.dx[12:-12, 12:-12]) == pytest.approx(SHIFT[0], abs=0.1)


# --- input errors -------------------------------------------------------------------------------


@pytest.fixture
def frame() -> np.ndarray:
    return evaluate.texture((32, 40), seed=1).astype(np.uint8)


@pytest.mark.parametrize(
    ("bad", "words"),
    [
        (np.zeros((0, 40), np.uint8), "empty"),
        (np.zeros((32, 41), np.uint8), "differs from frame0"),
        (np.zeros((32, 40), bool), "dtype bool"),
        (np.zeros((32, 40), np.complex64), "dtype complex64"),
        (np.zeros((32, 40), np.int64), "dtype int64"),
        (np.zeros(40, np.uint8), "shape (40,)"),
        (np.zeros((32, 40, 2), np.uint8), "shape (32, 40, 2)"),
        (np.zeros((2, 32, 40, 3), np.uint8), "shape (2, 32, 40, 3)"),
        (np.full((32, 40), np.nan, np.float32), "NaN"),
        ("no/such/frame.png", "no such file"),
        (3.5, "expected an image array or a path"),
    ],
)
def test_bad_frame1_is_named(frame: np.ndarray, bad, words: str) -> None:
    with pytest.raises(FlowdirError) as err:
        estimate(frame, bad, method="dis-fast")
    assert str(err.value).startswith("frame1: ") and words in str(err.value)


def test_unreadable_and_tiny_frames(frame: np.ndarray, tmp_path) -> None:
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image")
    with pytest.raises(FlowdirError, match=r"^frame0: .*junk.png.*not an image"):
        estimate(junk, frame)
    with pytest.raises(FlowdirError, match=r"^frame0: .*at least 16 px"):
        estimate(np.zeros((8, 40), np.uint8), np.zeros((8, 40), np.uint8))
    with pytest.raises(FlowdirError, match=r"at least 64 px"):
        estimate(frame, frame, method="pcaflow")


def test_unknown_method_and_parameters_list_the_allowed(frame: np.ndarray) -> None:
    with pytest.raises(
        FlowdirError, match=r"method='nope' is not known; choose one of: fast, balanced"
    ):
        estimate(frame, frame, method="nope")
    with pytest.raises(FlowdirError, match=r"no parameter 'patchsize'; allowed: finest_scale, "):
        estimate(frame, frame, method="dis-fast", patchsize=8)
    with pytest.raises(FlowdirError, match=r"'accurate' has no parameter 'alpha'; allowed: none"):
        estimate(frame, frame, method="accurate", alpha=1.0)
    with pytest.raises(FlowdirError, match="patch_size must be an integer"):
        estimate(frame, frame, method="dis-fast", patch_size=8.5)
    with pytest.raises(FlowdirError, match="mean_normalization must be true or false"):
        estimate(frame, frame, method="dis-fast", mean_normalization=1)
    with pytest.raises(
        FlowdirError, match="interpolation='cubic' is not allowed; choose one of: epic"
    ):
        estimate(frame, frame, method="rlof", interpolation="cubic")
    with pytest.raises(FlowdirError, match="patch_stride must be > 0 and < patch_size"):
        estimate(frame, frame, method="dis-fast", patch_stride=8)
    with pytest.raises(FlowdirError, match=r"either dt .* or fps"):
        estimate(frame, frame, method="dis-fast", dt=0.1, fps=10)
    with pytest.raises(FlowdirError, match="alpha must be > 0"):
        estimate(frame, frame, method="horn-schunck", alpha=-1.0)


def test_registry_entries_are_complete() -> None:
    names = method_names()
    assert names[:3] == ["fast", "balanced", "accurate"]
    for required in ("dis-ultrafast", "dis-fast", "dis-medium", "farneback", "lucas-kanade",
                     "tvl1", "deepflow", "pcaflow", "rlof", "horn-schunck"):  # fmt: skip
        m = get_method(required)
        assert m.summary and m.family
    for p in PRESETS:
        got = measured(p)
        assert got is not None and got.epe > 0 and got.ms > 0 and "bench/" in got.command


def test_methods_command_lists_every_method(capsys) -> None:
    assert main(["methods", "--verbose"]) == 0
    out = capsys.readouterr().out
    for name in method_names():
        assert f"\n{name} " in "\n" + out
    assert "reproduce:" in out and "patch_stride=" in out


# --- sparse tracks --------------------------------------------------------------------------------


def test_track_features_follow_a_shift_and_report_status(shifted: evaluate.Pair) -> None:
    t = track_features(shifted.frame0, shifted.frame1, fps=10, fb_threshold=0.5)
    assert isinstance(t, Tracks) and len(t) > 20
    assert t.status.dtype == bool and t.error.shape == (len(t),) and t.fb_error is not None
    g = t.good()
    assert len(g) >= 0.8 * len(t)
    assert np.median(g.dx) == pytest.approx(SHIFT[0], abs=0.05)
    assert np.median(g.dy) == pytest.approx(SHIFT[1], abs=0.05)
    assert np.median(g.motion().speed) == pytest.approx(10 * np.hypot(*SHIFT), rel=0.02)


def test_track_given_points_and_bad_points(shifted: evaluate.Pair) -> None:
    pts = np.array([[30.0, 40.0], [50.5, 60.25]])
    t = track_features(shifted.frame0, shifted.frame1, pts)
    np.testing.assert_array_equal(t.points0, pts.astype(np.float32))
    assert t.status.all()
    np.testing.assert_allclose(t.points1 - t.points0, [SHIFT, SHIFT], atol=0.1)
    with pytest.raises(FlowdirError, match=r"points must have shape \(N, 2\)"):
        track_features(shifted.frame0, shifted.frame1, [1.0, 2.0, 3.0])
    blank = np.full(SHAPE, 90, np.uint8)
    assert len(track_features(blank, blank)) == 0
    f = estimate(blank, blank, method="lucas-kanade")
    assert f.valid is not None and not f.valid.any()


# --- Horn–Schunck and the pyramid ---------------------------------------------------------


def test_horn_schunck_coarse_to_fine_recovers_a_large_shift() -> None:
    tex = evaluate.Texture.random(8)
    a = tex.render((96, 128))
    b = tex.render((96, 128), offset=(-7.5, -3.0))  # content moves (7.5, 3.0) px
    f = horn_schunck(a, b)
    inner = f[16:-16, 16:-16]
    np.testing.assert_allclose(np.median(inner, axis=(0, 1)), [7.5, 3.0], atol=0.1)
    single = horn_schunck(a, b, min_size=1000)  # no pyramid: the linearisation fails
    assert np.abs(np.median(single[16:-16, 16:-16, 0]) - 7.5) > 1.0


def test_pyramid_helpers() -> None:
    img = evaluate.texture((64, 80), seed=2)
    levels = gaussian_pyramid(img, downscale=0.5, min_size=16)
    assert [lv.shape for lv in levels] == [(64, 80), (32, 40), (16, 20)]
    flow = np.dstack([np.full((16, 20), 1.5, np.float32), np.full((16, 20), -0.5, np.float32)])
    big = resize_flow(flow, (64, 80))
    np.testing.assert_allclose(big[..., 0], 6.0) and np.testing.assert_allclose(big[..., 1], -2.0)
    moved = np.roll(img, (2, 3), axis=(0, 1))  # content moves 3 right, 2 down
    const = np.dstack([np.full(img.shape, 3.0, np.float32), np.full(img.shape, 2.0, np.float32)])
    back, inside = warp(moved, const)
    np.testing.assert_allclose(back[:-2, :-3], img[:-2, :-3], atol=1e-3)
    assert not inside[-1].any() and inside[:-2, :-3].all()
    calls = []

    def solver(a, b, f):
        calls.append(a.shape)
        return f + 1.0

    out = coarse_to_fine(img, img, solver, downscale=0.5, min_size=16)
    assert calls == [(16, 20), (32, 40), (64, 80)]
    np.testing.assert_allclose(out[..., 0], 4 * 1 + 2 * 1 + 1)  # upscaled twice, +1 per level


# --- pipeline stages --------------------------------------------------------------------------


def test_upsampling_rescales_vectors() -> None:
    from flowdir.estimators import refine

    a = evaluate.texture((200, 96), seed=4).astype(np.uint8)
    b = a[::-1].copy()

    def constant(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        h, w = x.shape
        return np.dstack(
            [np.full((h, w), w / 96 * 1.5, np.float32), np.full((h, w), h / 200 * -2.0, np.float32)]
        )

    up = refine.upsampled(constant, a, b, 1.5)
    np.testing.assert_allclose(up[..., 0], 1.5, rtol=1e-5)
    np.testing.assert_allclose(up[..., 1], -2.0, rtol=1e-5)


def test_weighted_median_removes_an_outlier_and_keeps_an_edge() -> None:
    from flowdir.estimators import refine

    guide = np.zeros((40, 40), np.uint8)
    guide[:, 20:] = 200
    flow = np.zeros((40, 40, 2), np.float32)
    flow[:, 20:, 0] = 3.0
    flow[10, 5, 0] = 50.0  # an outlier
    out = refine.weighted_median(guide, flow, radius=3, sigma=10.0)
    assert abs(out[10, 5, 0]) < 0.5
    np.testing.assert_allclose(out[:, 22:, 0], 3.0, atol=0.1)
    np.testing.assert_allclose(out[:, :18, 0], 0.0, atol=0.1)
    # A smooth sub-pixel ramp (a zoom) plus the outlier: with a threshold, only the
    # outlier changes, so the median's value quantisation cannot touch the ramp.
    ramp = np.dstack([np.tile(np.linspace(-2, 2, 40, dtype=np.float32), (40, 1))] * 2)
    ramp[10, 5] = 6.0  # (a small range: OpenCV quantises over the min..max of the input)
    kept = refine.weighted_median(guide, ramp, radius=3, sigma=10.0, threshold=0.3)
    mask = np.ones((40, 40), bool)
    mask[10, 5] = False
    np.testing.assert_array_equal(kept[mask], ramp[mask])
    assert abs(kept[10, 5, 0] - ramp[10, 4, 0]) < 0.5


def _integer_shift(shape: tuple[int, int], dx: int, dy: int) -> tuple[np.ndarray, np.ndarray]:
    """A texture and the same texture moved by whole pixels (frame1(x + d) = frame0(x))."""
    big = np.clip(np.rint(evaluate.texture((shape[0] + 20, shape[1] + 20), seed=8)), 0, 255)
    big = big.astype(np.uint8)
    a = big[10 : 10 + shape[0], 10 : 10 + shape[1]]
    b = big[10 - dy : 10 - dy + shape[0], 10 - dx : 10 - dx + shape[1]]
    return np.ascontiguousarray(a), np.ascontiguousarray(b)


def test_residual_is_zero_for_the_true_flow_even_under_a_lighting_ramp() -> None:
    from flowdir.estimators import refine

    a, b = _integer_shift((80, 96), 3, -2)
    true = np.dstack([np.full((80, 96), 3.0, np.float32), np.full((80, 96), -2.0, np.float32)])
    inner = np.s_[16:-16, 16:-16]  # away from where the blurs see different borders
    assert refine.residual(a, b, true)[inner].max() < 0.05
    assert np.median(refine.residual(a, b, np.zeros_like(true))[inner]) > 2.0
    # a linear additive ramp is all low-pass: the high-pass residual does not see it
    ramp = (b + np.linspace(0, 40, 96)[None, :]).astype(np.float32)
    assert refine.residual(a, ramp, true)[inner].max() < 0.05


def test_trusted_median_ignores_vectors_the_frames_contradict() -> None:
    from flowdir.estimators import refine

    a, b = _integer_shift((60, 60), 2, 1)
    flow = np.dstack([np.full((60, 60), 2.0, np.float32), np.full((60, 60), 1.0, np.float32)])
    flow[25:32, 25:32] = (-4.0, 5.0)  # 49 wrong vectors: most of a 9×9 window
    plain = refine.weighted_median(a, flow, radius=4, sigma=1000.0, threshold=0.5)
    np.testing.assert_allclose(plain[28, 28], (-4.0, 5.0), atol=0.1)  # the majority wins
    trusted = refine.weighted_median(
        a, flow, radius=4, sigma=1000.0, threshold=0.5, frame1=b, trust=2.0
    )
    np.testing.assert_allclose(trusted[25:32, 25:32], np.broadcast_to((2.0, 1.0), (7, 7, 2)),
                               atol=0.1)  # fmt: skip
    # Over a still background (residual 0 there, and so its median), an object's right
    # sub-pixel vectors (residual > 0 from rounding and resampling) keep their vote.
    tex = evaluate.texture((60, 60), seed=8)
    u8 = lambda x: np.clip(np.rint(x), 0, 255).astype(np.uint8)  # noqa: E731
    still, moved = u8(tex), u8(evaluate.fourier_shift(tex, 2.5, 1.0))
    after = still.copy()
    after[15:45, 15:45] = moved[15:45, 15:45]
    obj = np.zeros_like(flow)
    obj[15:45, 15:45] = (2.5, 1.0)
    obj[28:31, 28:31] = (-4.0, 5.0)
    kept = refine.weighted_median(
        still, obj, radius=4, sigma=1000.0, threshold=0.5, frame1=after, trust=2.0
    )
    np.testing.assert_allclose(kept[22:38, 22:38], np.broadcast_to((2.5, 1.0), (16, 16, 2)),
                               atol=0.1)  # fmt: skip
    with pytest.raises(FlowdirError, match="trust needs frame1"):
        refine.weighted_median(a, flow, trust=2.0)
    with pytest.raises(FlowdirError, match="frame must be 8-bit gray"):
        refine.weighted_median(a.astype(np.float32), flow)


@pytest.mark.parametrize("shift", [(1.3, -0.6), (2.0, 0.0), (4.0, -3.0)])
def test_half_resolution_returns_full_resolution_px(shift: tuple[float, float]) -> None:
    # the flow comes back on the full grid with its vectors in full-frame px; what is
    # left is DIS's sub-pixel error, doubled (≈ 0.05 px on this texture)
    from flowdir.estimators.presets import pipeline

    a = evaluate.texture((240, 320), seed=4)
    b = evaluate.fourier_shift(a, *shift)
    a, b = (np.clip(np.rint(x), 0, 255).astype(np.uint8) for x in (a, b))
    f = pipeline(a, b, half_resolution=True, dis={"preset": "medium", "finest_scale": 0})
    assert f.shape == (240, 320, 2)
    err = np.hypot(f[..., 0] - shift[0], f[..., 1] - shift[1])[16:-16, 16:-16]
    assert float(np.median(err)) < 0.1


def test_dis_from_an_initial_flow() -> None:
    # a good first estimate given to DIS's finest level alone is kept and refined; the
    # caller's array is not written to; later calls without one are as if it never was
    from flowdir.estimators.opencv import dis

    a = evaluate.texture((240, 320), seed=6)
    b = evaluate.fourier_shift(a, 6.0, -4.0)
    a, b = (np.clip(np.rint(x), 0, 255).astype(np.uint8) for x in (a, b))
    guess = np.zeros((240, 320, 2), np.float32)
    guess[..., 0], guess[..., 1] = 5.5, -3.5
    kept = guess.copy()
    f = dis(a, b, preset="medium", coarsest_scale=0, initial=guess)
    assert np.array_equal(guess, kept)
    err = np.hypot(f[..., 0] - 6.0, f[..., 1] + 4.0)[16:-16, 16:-16]
    assert float(np.median(err)) < 0.1  # from the guess's 0.71 px
    cold = dis(a, b, preset="fast")
    again = dis(a, b, preset="fast")
    assert np.array_equal(cold, again)
    with pytest.raises(FlowdirError, match="initial flow must have shape"):
        dis(a, b, preset="fast", initial=guess[:10])


def test_pipeline_initial_needs_dis() -> None:
    from flowdir.estimators.presets import pipeline

    a = evaluate.texture((64, 64), seed=1).astype(np.uint8)
    with pytest.raises(FlowdirError, match="deepflow takes no initial flow"):
        pipeline(a, a, initial={}, estimator="deepflow")


@pytest.mark.parametrize(
    ("preset", "shift"),
    [(p, s) for p in ("fast", "balanced", "accurate") for s in ((48.0, -20.0), (96.0, 0.0))]
    + [("accurate", (128.0, 0.0))],
)
def test_presets_find_large_shifts(preset: str, shift: tuple[float, float]) -> None:
    # the reach the README states: the large-displacement stage (before it fast and
    # balanced lost 32 px, accurate 48 px). Pixels whose true match leaves the frame
    # (the Fourier shift wraps around them) do not count.
    a = evaluate.texture((480, 640), seed=8)
    b = evaluate.fourier_shift(a, *shift)
    f = estimate(a, b, method=preset)
    ys, xs = np.mgrid[0:480, 0:640]
    keep = (xs + shift[0] <= 639) & (xs + shift[0] >= 0) & (ys + shift[1] >= 0)
    keep &= (ys + shift[1] <= 479) & (xs >= 16) & (xs < 624) & (ys >= 16) & (ys < 464)
    err = np.hypot(f.dx - shift[0], f.dy - shift[1])[keep]
    assert float(err.mean()) < 0.5 and float(np.median(err)) < 0.05


@pytest.mark.parametrize("magnitude", [96.0, 128.0])
def test_fast_finds_large_shifts_in_every_direction(magnitude: float) -> None:
    # Not only along the axes: the dominant shift that seeds the large-displacement
    # stage was found by one phase-correlation peak, and fast lost diagonal shifts of
    # 88 px ((88, -35.2)) while (96, 0) passed. Another texture than the reach test's.
    a = evaluate.texture((480, 640), seed=13)
    ys, xs = np.mgrid[0:480, 0:640]
    inner = (xs >= 16) & (xs < 624) & (ys >= 16) & (ys < 464)
    for angle in range(15, 360, 45):
        dx, dy = magnitude * np.cos(np.radians(angle)), -magnitude * np.sin(np.radians(angle))
        f = estimate(a, evaluate.fourier_shift(a, dx, dy), method="fast")
        keep = inner & (xs + dx >= 0) & (xs + dx <= 639) & (ys + dy >= 0) & (ys + dy <= 479)
        err = np.hypot(f.dx - dx, f.dy - dy)[keep]
        assert float(err.mean()) < 0.5, (angle, float(err.mean()))


def test_pipeline_rejects_an_unknown_estimator() -> None:
    from flowdir.estimators.presets import pipeline

    a = evaluate.texture((32, 32), seed=1).astype(np.uint8)
    with pytest.raises(FlowdirError, match="estimator='raft' is not allowed"):
        pipeline(a, a, estimator="raft")


@pytest.mark.parametrize("shape", [(32, 48), (48, 64), (64, 80), (96, 128), (200, 260)])
@pytest.mark.parametrize("shift", [(5.0, 3.0), (0.3, -0.7)])
@pytest.mark.parametrize("preset", ["fast", "balanced", "accurate"])
def test_presets_hold_on_small_frames(
    preset: str, shape: tuple[int, int], shift: tuple[float, float]
) -> None:
    # tuned on 584×388 frames, they must not break on a small crop (a shallow pyramid:
    # broken read 1.5 to 4.8 px off; fast's half resolution alone costs ≈ 0.05 px)
    a = evaluate.texture(shape, seed=2)
    b = evaluate.fourier_shift(a, *shift)
    f = estimate(a, b, method=preset)
    assert float(np.median(np.hypot(f.dx - shift[0], f.dy - shift[1]))) < 0.1


@pytest.mark.parametrize("method", ["dis-ultrafast", "dis-fast", "dis-medium", "fast"])
def test_dis_results_do_not_depend_on_earlier_calls(method: str) -> None:
    # DIS changes its own settings during a first call on a small frame; a result must
    # be the same whether it is a thread's first call or a later one
    import threading

    a = evaluate.texture((64, 80), seed=5)
    b = evaluate.fourier_shift(a, 1.5, 0.0)
    c = evaluate.fourier_shift(a, -2.0, 1.0)
    first: list = []
    t = threading.Thread(target=lambda: first.append(estimate(a, b, method=method)))
    t.start()
    t.join()
    estimate(a, c, method=method)
    later = estimate(a, b, method=method)
    assert np.array_equal(first[0].dx, later.dx) and np.array_equal(first[0].dy, later.dy)


# --- parameter bounds (issue 15) -------------------------------------------------------------


def _numeric(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _edges(b: Bound, whole: bool) -> list[tuple[float, bool]]:
    """(value, allowed) pairs just inside and just outside each finite limit of ``b``."""
    if b.values is not None:
        lo, hi = min(b.values), max(b.values)
        gaps = [v for v in range(int(lo), int(hi) + 1) if v not in b.values]
        return (
            [(v, True) for v in b.values]
            + [(lo - 1, False), (hi + 1, False)]
            + [(g, False) for g in gaps]
        )
    out = []
    for limit, is_open, down in ((b.low, b.low_open, -1), (b.high, b.high_open, +1)):
        if limit is None or isinstance(limit, str):
            continue
        if whole:
            inside, outside = (limit - down, limit) if is_open else (limit, limit + down)
        else:
            away = float(np.nextafter(limit, down * np.inf))
            back = float(np.nextafter(limit, -down * np.inf))
            inside, outside = (back, limit) if is_open else (limit, away)
        out += [(inside, True), (outside, False)]
    return out


BOUNDED = [
    pytest.param(m.name, k, value, ok, id=f"{m.name}-{k}-{value!r}-{'in' if ok else 'out'}")
    for m in methods()
    for k, b in m.bounds.items()
    for value, ok in _edges(b, isinstance(m.defaults[k], int))
]


@pytest.mark.parametrize("method", [m.name for m in methods()])
def test_every_numeric_parameter_declares_a_bound_its_default_meets(method: str) -> None:
    m = get_method(method)
    numeric = {k for k, v in m.defaults.items() if _numeric(v)}
    assert set(m.bounds) == numeric, "declare a Bound for each numeric parameter (only those)"
    for k, b in m.bounds.items():
        assert b.values is not None or b.low is not None or b.high is not None, k
        assert m.bind({k: m.defaults[k]})[k] == m.defaults[k]


@pytest.mark.parametrize("method, name, value, ok", BOUNDED)
def test_bounds_reject_just_outside_and_accept_just_inside(method, name, value, ok) -> None:
    m = get_method(method)
    if ok:
        assert m.bind({name: value})[name] == value
    else:
        with pytest.raises(FlowdirError, match=rf"^{method}: params\.{name} must be .*; got "):
            m.bind({name: value})


def test_bound_messages_name_the_parameter_and_the_limit() -> None:
    tvl1 = get_method("tvl1")
    with pytest.raises(FlowdirError, match=r"^tvl1: params\.tau must be in \(0, 0\.25\]; got -1$"):
        tvl1.bind({"tau": -1})  # an int where a float is expected is fine
    with pytest.raises(FlowdirError, match=r"params\.inner_iterations must be in 1\.\.100; got 0"):
        tvl1.bind({"inner_iterations": 0})
    with pytest.raises(FlowdirError, match=r"params\.poly_n must be one of 5, 7; got 6"):
        get_method("farneback").bind({"poly_n": 6})
    with pytest.raises(FlowdirError, match=r"params\.alpha must be > 0; got 0"):
        get_method("horn-schunck").bind({"alpha": 0})


def test_patch_stride_is_bounded_by_the_patch_size_given_with_it() -> None:
    dis = get_method("dis-fast")
    assert dis.bind({"patch_size": 16, "patch_stride": 10})["patch_stride"] == 10
    # alone, as the options layer binds each parameter, it is not held to the default size
    assert dis.bind({"patch_stride": 10})["patch_stride"] == 10
    with pytest.raises(
        FlowdirError, match=r"params\.patch_stride must be < patch_size \(16\); got 16"
    ):
        dis.bind({"patch_size": 16, "patch_stride": 16})
    with pytest.raises(FlowdirError, match=r"params\.patch_stride must be ≥ 1; got 0"):
        dis.bind({"patch_size": 16, "patch_stride": 0})
    with pytest.raises(FlowdirError, match=r"params\.patch_stride must be in \[1, patch_size\)"):
        dis.bind({"patch_stride": 0})


def test_out_of_bound_params_are_an_option_error_on_their_field() -> None:
    from flowdir.video.options import AnalysisOptions, OptionError

    with pytest.raises(OptionError) as info:
        AnalysisOptions(method="tvl1", params={"tau": -1})
    assert info.value.field == "params.tau"
    assert "params.tau must be in (0, 0.25]; got -1" in str(info.value)
    with pytest.raises(OptionError) as info:
        AnalysisOptions(method="horn-schunck", params={"alpha": 1.0, "iterations": 10**6})
    assert info.value.field == "params.iterations"
    ok = AnalysisOptions(method="dis-fast", params={"patch_size": 16, "patch_stride": 10})
    assert ok.params == {"patch_size": 16, "patch_stride": 10}


def test_methods_verbose_shows_the_bounds(capsys) -> None:
    assert main(["methods", "--verbose"]) == 0
    out = capsys.readouterr().out
    assert "tau=0.25 (in (0, 0.25])" in out and "poly_n=5 (one of 5, 7)" in out
    assert "inner_iterations=30 (in 1..100)" in out


def test_opencv_object_cache_evicts_the_least_recently_used_only():
    from flowdir.estimators import opencv

    hot = opencv.cached(("test-hot",), object)
    first = opencv.cached(("test-cold", 0), object)
    for i in range(1, 2 * opencv._CACHE_SIZE):
        opencv.cached(("test-cold", i), object)
        assert opencv.cached(("test-hot",), object) is hot  # used all along: kept
    assert opencv.cached(("test-cold", 0), object) is not first  # long unused: made again
