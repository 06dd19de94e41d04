"""AnalysisOptions: every documented bound, the text forms, the round trip, the pipeline."""

from __future__ import annotations

import math

import numpy as np
import pytest

import flowdir
from flowdir.field import Region
from flowdir.motion import FlowdirError
from flowdir.video import AnalysisOptions, Expectation, OptionError, track

FLOAT_FIELDS = [
    "fps",
    "start",
    "end",
    "scale",
    "noise_floor",
    "alert_after",
    "hysteresis",
    "m_per_px",
]
NOT_FINITE = [math.inf, -math.inf, math.nan, 1e309, 10**400]


def field_of(**kw):
    with pytest.raises(OptionError) as info:
        AnalysisOptions(**kw)
    return info.value.field


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"step": 0}, "step"),
        ({"step": 1.5}, "step"),
        ({"step": True}, "step"),
        ({"scale": 0}, "scale"),
        ({"scale": 4.01}, "scale"),
        ({"start": -1}, "start"),
        ({"end": -0.1}, "end"),
        ({"start": 2, "end": 2}, "end"),
        ({"start": 2, "end": 1}, "end"),
        ({"max_frames": 1}, "max_frames"),
        ({"smooth": 0}, "smooth"),
        ({"noise_floor": -0.01}, "noise_floor"),
        ({"m_per_px": 0}, "m_per_px"),
        ({"m_per_px": -1}, "m_per_px"),
        ({"fps": 0}, "fps"),
        ({"grid": (0, 2)}, "grid"),
        ({"grid": (2, 65)}, "grid"),
        ({"grid": (2,)}, "grid"),
        ({"alert_after": -0.5}, "alert_after"),
        ({"hysteresis": -1}, "hysteresis"),
        ({"stats_step": 0}, "stats_step"),
        ({"workers": 0}, "workers"),
        ({"camera": "perspective"}, "camera"),
        ({"reference": "north"}, "reference"),
        ({"compensate": "yes"}, "compensate"),
        ({"method": "no-such-method"}, "method"),
        ({"params": {"tau": 1}}, "params.tau"),
        ({"method": "horn-schunck", "params": {"tau": 1}}, "params.tau"),
        ({"method": "horn-schunck", "params": {"iterations": 2.5}}, "params.iterations"),
        ({"method": "horn-schunck", "params": {"alpha": math.nan}}, "params.alpha"),
        ({"regions": (Region("a", (0, 0, 4, 4)), Region("a", (4, 4, 4, 4)))}, "roi"),
        ({"regions": (Region("frame", (0, 0, 4, 4)),)}, "roi"),
        ({"regions": (Region("r0c0", (0, 0, 4, 4)),), "grid": (2, 2)}, "roi"),
        ({"regions": ("0,0,4,4",)}, "roi"),
        ({"expect": {"nowhere": Expectation(0, 30)}}, "expect"),
        ({"expect": {"r2c0": Expectation(0, 30)}, "grid": (2, 2)}, "expect"),
        ({"expect": Expectation(0, 10), "hysteresis": 10}, "hysteresis"),
        ({"expect": 90}, "expect"),
        ({"expect": "north"}, "expect"),
    ],
)
def test_each_bound_names_its_field(kw, field):
    assert field_of(**kw) == field


@pytest.mark.parametrize("name", FLOAT_FIELDS)
@pytest.mark.parametrize("bad", NOT_FINITE, ids=repr)
def test_non_finite_numbers_are_refused_everywhere(name, bad):
    assert field_of(**{name: bad}) == name


@pytest.mark.parametrize("name", FLOAT_FIELDS)
def test_non_finite_text_numbers_are_refused(name):
    with pytest.raises(OptionError) as info:
        AnalysisOptions.parse({name: "1e309"})
    assert info.value.field == name


def test_non_finite_direction_and_calibration_are_refused():
    with pytest.raises(OptionError) as info:
        AnalysisOptions(expect=Expectation(math.inf, 30))
    assert info.value.field == "expect"
    with pytest.raises(OptionError) as info:
        AnalysisOptions.parse({"expect": "9" * 400 + "±30"})
    assert info.value.field == "expect"
    with pytest.raises(OptionError) as info:
        AnalysisOptions.parse({"calibrate": "0,0,3,4,1e309"})
    assert info.value.field == "calibrate"


def test_the_bounds_themselves_are_allowed():
    o = AnalysisOptions(
        step=1, scale=4, start=0, end=0.001, max_frames=2, smooth=1, noise_floor=0,
        grid=(64, 1), alert_after=0, hysteresis=0, m_per_px=1e-9,
    )  # fmt: skip
    assert (o.scale, o.grid, o.hysteresis) == (4.0, (64, 1), 0.0)


def test_option_error_is_a_flowdir_error():
    assert issubclass(OptionError, FlowdirError)
    assert flowdir.OptionError is OptionError
    assert flowdir.AnalysisOptions is AnalysisOptions


def test_frozen_and_keyword_only():
    o = AnalysisOptions()
    with pytest.raises(AttributeError):
        o.step = 2  # type: ignore[misc]
    with pytest.raises(TypeError):
        AnalysisOptions(2)  # type: ignore[misc]


def test_text_forms():
    o = AnalysisOptions.parse(
        {
            "roi": ["0,0,8,8", "left=1,2 5,6 3,9", "2,2,4,4"],
            "grid": "2x3",
            "expect": ["frame:90±30", "left:10+-20"],
            "alert_after": "1.5",
            "hysteresis": "2",
            "camera": "none",
            "calibrate": "0,0,300,400,10",  # 500 px apart
            "step": "2",
            "start": "1",
            "end": "",  # an empty manifest cell: not given
            "compensate": "true",
            "method": "horn-schunck",
            "params": {"iterations": 5},
        }
    )
    assert [r.name for r in o.regions] == ["roi1", "left", "roi3"]
    assert o.regions[0].rect == (0, 0, 8, 8)
    assert o.regions[1].polygon == ((1.0, 2.0), (5.0, 6.0), (3.0, 9.0))
    assert o.grid == (2, 3)
    assert o.expect == {
        "frame": Expectation(90, 30, min_duration=1.5, hysteresis=2),
        "left": Expectation(10, 20, min_duration=1.5, hysteresis=2),
    }
    assert o.camera is None
    assert o.m_per_px == pytest.approx(10 / 500)
    assert (o.step, o.start, o.end, o.compensate) == (2, 1.0, None, True)
    assert o.params == {"iterations": 5}


def test_expect_forms():
    one = Expectation(90, 30)
    for form in ("90±30", "90+-30", ["90±30"]):
        assert AnalysisOptions.parse({"expect": form}).expect == one
    assert AnalysisOptions.parse({"expect": {"frame": "90±30"}}).expect == {"frame": one}


def test_str_expect_is_one_expectation():
    assert AnalysisOptions(expect="90±45").expect == Expectation(90, 45)
    assert AnalysisOptions(expect="90±45", alert_after=2).expect == Expectation(
        90, 45, min_duration=2
    )


def test_expectation_objects_keep_their_timing():
    e = Expectation(90, 30, min_duration=2.0, hysteresis=10)
    o = AnalysisOptions(expect=e)
    assert (o.expect, o.alert_after, o.hysteresis) == (e, 2.0, 10.0)
    with pytest.raises(OptionError) as info:
        AnalysisOptions(
            expect={"frame": e, "left": Expectation(0, 30)}, regions=(Region("left", (0, 0, 4, 4)),)
        )
    assert info.value.field == "alert_after"


def test_unknown_key_names_it_and_lists_the_options():
    with pytest.raises(OptionError) as info:
        AnalysisOptions.parse({"speed": 3})
    assert info.value.field == "speed"
    assert "roi" in str(info.value) and "expect" in str(info.value)


def test_calibrate_and_m_per_px_exclude_each_other():
    with pytest.raises(OptionError) as info:
        AnalysisOptions.parse({"calibrate": "0,0,3,4,1", "m_per_px": 0.1})
    assert info.value.field == "calibrate"


@pytest.mark.parametrize(
    "o",
    [
        AnalysisOptions(),
        AnalysisOptions(
            fps=29.97, start=1.25, end=9, step=3, scale=0.5, max_frames=100,
            method="horn-schunck", params={"alpha": 1, "iterations": 7},
            reference="up-cw", camera="homography", compensate=True, noise_floor=0.3,
            smooth=2, stats_step=4, workers=2,
            regions=(Region("a", (1, 2, 3, 4)), Region(polygon=((0, 0), (1e-5, 3), (4.5, 1e20)))),
            grid=(2, 2),
            expect={"frame": Expectation(-1e-7, 30), "r1c1": Expectation(359.5, 0.5, hysteresis=0)},
            alert_after=0.25, hysteresis=0, m_per_px=0.02,
        ),
        AnalysisOptions(camera=None, expect=Expectation(26.57, 30, min_duration=3, hysteresis=7)),
    ],
)  # fmt: skip
def test_parse_to_dict_round_trip(o):
    import json

    d = o.to_dict()
    assert json.loads(json.dumps(d, allow_nan=False)) == d
    assert AnalysisOptions.parse(d) == o
    assert AnalysisOptions.parse(json.loads(json.dumps(d))).to_dict() == d


def test_kwargs_build_the_options_and_the_rest_are_params(tmp_path):
    from flowdir.video.options import resolve

    o = resolve(None, {"method": "horn-schunck", "iterations": 3, "step": 2})
    assert (o.method, o.params, o.step) == ("horn-schunck", {"iterations": 3}, 2)
    base = AnalysisOptions(method="horn-schunck", params={"alpha": 1.0})
    o = resolve(base, {"start": 5, "iterations": 3})
    assert (o.start, o.params) == (5.0, {"alpha": 1.0, "iterations": 3})
    with pytest.raises(OptionError) as info:
        resolve(None, {"method": "fast", "tau": 1})
    assert info.value.field == "params.tau"


def _frames(tmp_path, n=4):
    import cv2

    from flowdir import evaluate

    a = evaluate.texture((64, 64), seed=1)
    for i in range(n):
        cv2.imwrite(
            str(tmp_path / f"f{i}.png"),
            evaluate.fourier_shift(a, 2.0 * i, 0.0).clip(0, 255).astype(np.uint8),
        )
    return str(tmp_path / "f*.png")


def test_track_takes_the_options_whole_and_as_keywords(tmp_path):
    src = _frames(tmp_path)
    o = AnalysisOptions(fps=10, expect="0±45", regions=(Region("left", (0, 0, 32, 64)),), workers=1)
    whole = [(p.t, p.stats.dominant_direction, p.alerts) for p in track(src, o)]
    kw = [
        (p.t, p.stats.dominant_direction, p.alerts)
        for p in track(
            src, fps=10, expect="0±45", regions=[Region("left", (0, 0, 32, 64))], workers=1
        )
    ]
    assert whole == kw and len(whole) == 3
    assert set(whole[0][2]) == {"frame", "left"}
    with pytest.raises(OptionError):
        next(track(src, fps=10, smooth=0))
