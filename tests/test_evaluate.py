"""Metrics against closed forms; synthetic generators against their advertised motion."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from flowdir import evaluate
from flowdir.cli import main
from flowdir.estimators import estimate
from flowdir.field import FlowField
from flowdir.io import write_flow
from flowdir.motion import FlowdirError

# --- metrics -----------------------------------------------------------------------------------


def test_epe_of_a_constant_offset() -> None:
    truth = np.random.default_rng(0).normal(size=(5, 6, 2))
    assert evaluate.endpoint_error(truth + np.array([3.0, -4.0]), truth) == pytest.approx(
        np.full((5, 6), 5.0)
    )


def test_angular_error_matches_baker_formula() -> None:
    rng = np.random.default_rng(1)
    w = rng.normal(0, 3, (50, 40, 2))
    g = rng.normal(0, 3, (50, 40, 2))
    u, v, ug, vg = w[..., 0], w[..., 1], g[..., 0], g[..., 1]
    cos = (1 + u * ug + v * vg) / (np.sqrt(1 + u**2 + v**2) * np.sqrt(1 + ug**2 + vg**2))
    expected = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    np.testing.assert_allclose(evaluate.angular_error(w, g), expected, atol=1e-6)
    # closed forms: (1, 0) against zero motion is 45°; identical flows give 0°
    assert evaluate.angular_error(np.array([[[1.0, 0.0]]]), np.zeros((1, 1, 2)))[
        0, 0
    ] == pytest.approx(45.0)
    assert evaluate.angular_error(g, g).max() < 1e-6


def test_direction_error_cases() -> None:
    truth = np.array([[[2.0, 0.0], [2.0, 0.0], [2.0, 0.0], [0.3, 0.0], [0.0, -3.0]]])
    flow = np.array([[[0.0, 5.0], [-1.0, 0.0], [0.0, 0.0], [1.0, 1.0], [1.0, -1.0]]])
    err = evaluate.direction_error(flow, truth, min_speed=0.5)
    np.testing.assert_allclose(err[0, [0, 1, 2, 4]], [90.0, 180.0, 180.0, 45.0])
    assert np.isnan(err[0, 3])  # true speed 0.3 px < 0.5 px: not judged


def test_score_uses_the_known_pixels_only() -> None:
    truth = FlowField(np.zeros((4, 4)), np.zeros((4, 4)), valid=np.eye(4, dtype=bool))
    flow = np.zeros((4, 4, 2))
    flow[~np.eye(4, dtype=bool)] = 100.0  # only unknown pixels are wrong
    s = evaluate.score(flow, truth)
    assert (s.epe, s.ae, s.pixels) == (0.0, 0.0, 4) and math.isnan(s.direction)
    with pytest.raises(FlowdirError, match="differ in shape"):
        evaluate.score(np.zeros((3, 4, 2)), truth)


# --- synthetic truth ------------------------------------------------------------------------------


def test_fourier_shift_by_integers_is_np_roll() -> None:
    img = evaluate.texture((40, 56), seed=3)
    np.testing.assert_allclose(
        evaluate.fourier_shift(img, 5, -3), np.roll(img, (-3, 5), axis=(0, 1)), atol=1e-3
    )


def test_fourier_shift_of_a_periodic_texture_equals_analytic_rendering() -> None:
    shape = (48, 64)
    tex = evaluate.Texture.random(4, periodic=shape)
    moved = tex.render(shape, offset=(-1.37, 0.62))  # content moves (1.37, −0.62) px
    np.testing.assert_allclose(
        evaluate.fourier_shift(tex.render(shape), 1.37, -0.62), moved, atol=2e-3
    )


def test_render_samples_the_texture_at_transformed_coordinates() -> None:
    tex = evaluate.Texture.random(5)
    m = np.array([[0.98, -0.05], [0.07, 1.02]])
    off = np.array([3.2, -1.1])
    img = tex.render((20, 30), matrix=m, offset=off)
    ys, xs = np.mgrid[0:20, 0:30]
    pts = np.einsum("ij,jhw->ihw", m, np.stack([xs, ys])) + off[:, None, None]
    np.testing.assert_allclose(img, tex.sample(pts[0], pts[1]), atol=1e-3)
    # periodic textures tile the frame exactly
    per = evaluate.Texture.random(6, periodic=(20, 30))
    np.testing.assert_allclose(
        per.render((20, 30), offset=(30, -20)), per.render((20, 30)), atol=1e-3
    )


def test_affine_pair_truth_maps_frame0_onto_frame1() -> None:
    th = math.radians(3)
    a = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    t = np.array([0.5, -0.25])
    pair = evaluate.affine_pair((24, 32), a, t, seed=7)
    tex = evaluate.Texture.random(7)  # the texture affine_pair renders
    ys, xs = np.mgrid[0:24, 0:32].astype(float)
    c = np.array([15.5, 11.5])  # the frame centre
    np.testing.assert_allclose(pair.frame0, tex.sample(xs, ys), atol=1e-3)
    # the truth is p ↦ c + A(p − c) + t minus p
    rel = np.stack([xs - c[0], ys - c[1]])
    q = np.einsum("ij,jhw->ihw", a, rel) + (c + t)[:, None, None]
    np.testing.assert_allclose(pair.truth.dx, q[0] - xs, atol=1e-9)
    np.testing.assert_allclose(pair.truth.dy, q[1] - ys, atol=1e-9)
    # frame1 at pixel q shows the texture at p = c + A⁻¹(q − c − t)
    p = np.einsum("ij,jhw->ihw", np.linalg.inv(a), np.stack([xs, ys]) - (c + t)[:, None, None])
    p += c[:, None, None]
    np.testing.assert_allclose(pair.frame1, tex.sample(p[0], p[1]), atol=1e-3)


def test_scene_moves_object_and_background_as_advertised() -> None:
    scene = evaluate.Scene.random(
        (64, 80), seed=2, velocity=(3.0, -2.0), pan=(-1.0, 1.0), radius=14
    )
    f0, f1, truth = scene.frame(0), scene.frame(1), scene.flow(0)
    obj = np.argwhere((truth.dx == 3.0) & (truth.dy == -2.0))
    bg = np.argwhere((truth.dx == -1.0) & (truth.dy == 1.0))
    assert len(obj) > 400 and len(bg) > 3000
    c = np.array([39.5, 31.5])
    for y, x in obj[::25]:
        if np.hypot(x - c[0], y - c[1]) < 11:  # clear of the soft edge
            assert f1[y - 2, x + 3] == pytest.approx(f0[y, x], abs=1e-3)
    for y, x in bg[::97]:
        if np.hypot(x - c[0], y - c[1]) > 22 and 0 < x < 79 and y < 63:
            assert f1[y + 1, x - 1] == pytest.approx(f0[y, x], abs=1e-3)
    still = evaluate.Scene.random((32, 32), seed=1, velocity=(1.5, 0.5), background=False)
    np.testing.assert_allclose(still.flow().dx, 1.5)
    assert still.frame(2).shape == (32, 32)


def test_synthetic_suite_is_exact() -> None:
    pairs = evaluate.synthetic_suite((48, 64))
    assert [p.name for p in pairs] == [
        "shift-subpixel", "shift-large", "rotation", "affine", "object", "pan-object"
    ]  # fmt: skip
    for p in pairs:
        assert p.frame0.shape == p.frame1.shape == p.truth.shape == (48, 64)
        assert p.dataset == "synthetic"
    sub = pairs[0]
    np.testing.assert_allclose(sub.truth.dx, 0.37) and np.testing.assert_allclose(
        sub.truth.dy, -0.81
    )
    np.testing.assert_allclose(
        evaluate.fourier_shift(sub.frame1, -0.37, 0.81), sub.frame0, atol=2e-3
    )


# --- Middlebury and the benchmark ----------------------------------------------------------------


def test_find_middlebury_explicit_and_env(tmp_path: Path, monkeypatch) -> None:
    with pytest.raises(FlowdirError, match=r"--data .*nowhere: no such folder"):
        evaluate.find_middlebury(tmp_path / "nowhere")
    monkeypatch.setenv(evaluate.DATA_ENV, str(tmp_path))
    assert evaluate.find_middlebury() == tmp_path
    with pytest.raises(FlowdirError, match="no Middlebury sequence"):
        evaluate.load_middlebury(tmp_path)


def _fake_middlebury(root: Path) -> Path:
    """A one-sequence folder in Middlebury layout with exact truth (a 1.5 px shift)."""
    import cv2

    d = root / "Fake"
    d.mkdir(parents=True)
    a = evaluate.texture((64, 80), seed=9)
    b = evaluate.fourier_shift(a, 1.5, 0.0)
    cv2.imwrite(str(d / "gray_frame10.png"), np.clip(np.rint(a), 0, 255).astype(np.uint8))
    cv2.imwrite(str(d / "gray_frame11.png"), np.clip(np.rint(b), 0, 255).astype(np.uint8))
    write_flow(d / "flow10.flo", FlowField(np.full((64, 80), 1.5), np.zeros((64, 80))))
    return root


def test_benchmark_and_summary_on_exact_truth(tmp_path: Path) -> None:
    pairs = evaluate.load_middlebury(_fake_middlebury(tmp_path))
    truth = pairs[0].truth
    results = evaluate.benchmark(
        pairs, {"oracle": lambda a, b: truth, "zero": lambda a, b: np.zeros((64, 80, 2))}, repeat=2
    )
    by = {r.method: r for r in results}
    assert by["oracle"].epe == 0.0 and by["oracle"].direction == 0.0
    assert by["zero"].epe == pytest.approx(1.5) and by["zero"].direction == 180.0
    assert by["zero"].ae == pytest.approx(math.degrees(math.atan(1.5)))
    summary = evaluate.summarize(results)
    assert {s.method for s in summary} == {"oracle", "zero"} and summary[0].pairs == 1
    table = evaluate.markdown_table(summary)
    assert table.splitlines()[0].startswith("| method | mean EPE (px) | mean AE (°)")


def test_bench_accuracy_command(tmp_path: Path, capsys) -> None:
    root = _fake_middlebury(tmp_path / "mb")
    out_csv = tmp_path / "out.csv"
    rc = main(["bench", "accuracy", "--data", str(root), "--methods", "dis-fast,dis-medium",
               "--no-synthetic", "--repeat", "1", "--csv", str(out_csv)])  # fmt: skip
    assert rc == 0
    out = capsys.readouterr().out
    assert "| dis-fast |" in out and "| dis-medium |" in out
    rows = out_csv.read_text().splitlines()
    assert rows[0] == "data,sequence,method,epe_px,ae_deg,direction_deg,ms" and len(rows) == 3
    assert float(rows[1].split(",")[3]) < 0.2
    assert main(["bench", "accuracy", "--methods", "nope", "--no-synthetic"]) == 2


MIDDLEBURY = evaluate.find_middlebury()


@pytest.mark.skipif(MIDDLEBURY is None, reason="Middlebury data (../shared/data/middlebury) absent")
def test_middlebury_loader_and_a_preset_bound() -> None:
    pairs = evaluate.load_middlebury(MIDDLEBURY)
    sizes = {p.name: p.frame0.shape for p in pairs}
    assert len(pairs) == 8
    assert sizes["Venus"] == (380, 420) and sizes["Grove2"] == (480, 640)
    assert sizes["Dimetrodon"] == (388, 584)
    rw = next(p for p in pairs if p.name == "RubberWhale")
    # The preset must beat the raw OpenCV preset it is timed against, on real data.
    balanced = evaluate.score(estimate(rw.frame0, rw.frame1, method="balanced"), rw.truth).epe
    raw = evaluate.score(estimate(rw.frame0, rw.frame1, method="dis-medium"), rw.truth).epe
    assert balanced < 0.9 * raw


def test_load_dataset_reads_sintel_and_kitti_layouts(tmp_path: Path) -> None:
    import cv2

    a = evaluate.texture((40, 48), seed=1).astype(np.uint8)
    b = np.roll(a, 2, axis=1)
    truth = FlowField(np.full((40, 48), 2.0), np.zeros((40, 48)))
    sintel = tmp_path / "sintel"
    for name in ("p1", "p0"):
        (sintel / name).mkdir(parents=True)
        cv2.imwrite(str(sintel / name / "frame0.png"), a)
        cv2.imwrite(str(sintel / name / "frame1.png"), b)
        write_flow(sintel / name / "flow.flo", truth)
    pairs = evaluate.load_dataset(sintel)
    assert [p.name for p in pairs] == ["p0", "p1"] and pairs[0].dataset == "sintel"
    assert pairs[0].frame0.shape == (40, 48) and pairs[0].truth.dx[0, 0] == 2.0
    kitti = tmp_path / "kitti"
    (kitti / "image_2").mkdir(parents=True)
    (kitti / "flow_occ").mkdir()
    cv2.imwrite(str(kitti / "image_2" / "000003_10.png"), cv2.cvtColor(a, cv2.COLOR_GRAY2BGR))
    cv2.imwrite(str(kitti / "image_2" / "000003_11.png"), cv2.cvtColor(b, cv2.COLOR_GRAY2BGR))
    valid = np.ones((40, 48), bool)
    valid[:5] = False
    write_flow(kitti / "flow_occ" / "000003_10.png", FlowField(truth.dx, truth.dy, valid=valid))
    (k,) = evaluate.load_dataset(kitti, name="kitti-test")
    assert k.name == "000003" and k.dataset == "kitti-test" and k.frame0.ndim == 2
    np.testing.assert_array_equal(k.truth.mask, valid)
    assert evaluate.score(np.dstack([k.truth.dx, k.truth.dy]), k.truth).epe == 0
    with pytest.raises(FlowdirError, match="no pair found"):
        evaluate.load_dataset(tmp_path / "kitti" / "flow_occ")
