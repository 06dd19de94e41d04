"""Pictures: the Middlebury colour code against its published algorithm, legends, files."""

from __future__ import annotations

import numpy as np
import pytest

from flowdir import viz
from flowdir.field import FlowField
from flowdir.motion import FlowdirError


def test_colour_code_matches_the_middlebury_reference_points():
    # computeColor.m: a = atan2(-v, -u)/pi, fk = (a+1)/2*(ncols-1); ncols = 55.
    # Right (u>0): a = 1 → last wheel colour, magenta→red segment i=5: (255, 0, 255-floor(255*5/6)).
    # Left: a = 0 → fk = 27 → cyan→blue segment i=2: (0, 255-floor(255*2/11), 255).
    # Down (v>0, image axes): a = -1/2 → fk = 13.5 → between red→yellow i=13 and i=14.
    u = np.array([[1.0, -1.0, 0.0, 0.0]])
    v = np.array([[0.0, 0.0, 1.0, 0.0]])
    img = viz.flow_to_color(u, v, max_flow=1.0)
    assert img[0, 0].tolist() == [255, 0, 255 - 212]
    assert img[0, 1].tolist() == [0, 255 - 46, 255]
    g = (np.floor(255 * 13 / 15) + np.floor(255 * 14 / 15)) / 2 / 255
    assert img[0, 2].tolist() == [255, int(np.floor(255 * g)), 0]
    assert img[0, 3].tolist() == [255, 255, 255]  # no motion: white


def test_saturation_follows_length_and_valid_mask():
    u = np.array([[0.5, 1.0]])
    v = np.zeros((1, 2))
    img = viz.flow_to_color(u, v, valid=np.array([[True, False]]))
    # half length: halfway from white to the colour (255, 0, 43)
    assert img[0, 0].tolist() == [
        255,
        int(np.floor(255 * 0.5)),
        int(np.floor(255 * (1 - 0.5 * (1 - 43 / 255)))),
    ]
    assert img[0, 1].tolist() == [0, 0, 0]


def test_pictures_have_the_right_size_and_write(tmp_path):
    h, w = 90, 120
    f = FlowField(np.full((h, w), 1.5, np.float32), np.zeros((h, w), np.float32))
    legend = viz.flow_with_legend(f)
    assert legend.shape[1] == w and legend.shape[0] > h
    frame = np.random.default_rng(0).integers(0, 255, (h, w), dtype=np.uint8)
    a = viz.arrows(frame, f)
    assert a.shape[1] == w and a.dtype == np.uint8
    # arrows are drawn only where something moves: a still field leaves the frame faded
    still = viz.arrows(frame, FlowField(np.zeros((h, w)), np.zeros((h, w))))
    assert np.array_equal(still[:h], (frame[..., None].repeat(3, 2) * 0.75 + 64).astype(np.uint8))
    p = viz.save_png(tmp_path / "a.png", a)
    assert p.stat().st_size > 0
    viz.rose(f.histogram(), stats=f.statistics(), path=tmp_path / "rose.png")
    assert (tmp_path / "rose.png").read_bytes()[:4] == b"\x89PNG"


def test_arrows_frame_size_mismatch():
    f = FlowField(np.zeros((10, 10)), np.zeros((10, 10)))
    with pytest.raises(FlowdirError, match="frame is"):
        viz.arrows(np.zeros((20, 20), np.uint8), f)


def test_save_png_to_missing_folder(tmp_path):
    with pytest.raises(FlowdirError, match="cannot write"):
        viz.save_png(tmp_path / "nope" / "x.png", np.zeros((4, 4, 3), np.uint8))
