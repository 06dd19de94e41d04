"""Clip summaries from rows (video/results.summarize_rows) and alert gating (video/temporal)."""

from __future__ import annotations

import math

import pytest

from flowdir.video.results import EVENT_COLUMNS, ROW_COLUMNS, summarize, summarize_rows
from flowdir.video.temporal import Expectation, Temporal


def row(t, direction=None, speed=0.0, area=0.0, dt=0.1, **kw):
    r = {
        "pair": round(t / dt),
        "t": t,
        "dt": dt,
        "scope": "frame",
        "direction_deg": direction,
        "speed": speed,
        "speed_unit": "px/s",
        "coherence": kw.pop("coherence", None if direction is None else 0.9),
        "moving_area": area,
        "direction_share": None if direction is None else kw.pop("share", 1.0),
        "direction2_deg": kw.pop("d2", None),
        "direction2_share": kw.pop("share2", 0.0),
        "still": direction is None,
        "camera_kind": kw.pop("kind", "still"),
        "camera_ambiguous": kw.pop("ambiguous", False),
    }
    r.update(kw)
    return r


def test_schema_appends_new_columns():
    assert ROW_COLUMNS[-7:] == (
        "moving_area",
        "direction_share",
        "direction2_deg",
        "direction2_share",
        "still",
        "camera_kind",
        "camera_ambiguous",
    )
    assert ROW_COLUMNS[:3] == ("pair", "t", "dt") and EVENT_COLUMNS[-1] == "track_id"


def test_two_streams_give_two_modes():
    # people walking both ways: each pair sees 48 % up (90°) and 45 % down (−90°)
    rows = [
        row(0.1 * k, 90.0, 50.0, 4000, share=0.52, d2=-90.0, share2=0.48, coherence=0.1)
        for k in range(20)
    ]
    s = summarize_rows(rows, reference="right-ccw")
    assert len(s["modes"]) == 2
    dirs = sorted(m["direction_deg"] for m in s["modes"])
    assert dirs == pytest.approx([-90, 90], abs=1)
    assert s["modes"][0]["share"] == pytest.approx(0.52, abs=0.01)
    assert s["dominant_direction_deg"] == pytest.approx(90, abs=1)
    assert s["streams"].startswith("two streams: 90° 52%, −90° 48%")
    assert s["coherence"] == pytest.approx(0.1)


def test_long_still_stretch_and_one_car():
    # 20 s of nothing, then a car going up (90°, 160 px/s) for 2 s, then 8 s of nothing;
    # the still pairs carry small junk speeds that must not count
    rows = [row(0.1 * k, None, 6.0) for k in range(200)]
    rows += [row(20 + 0.1 * k, 90.0 + (k % 3 - 1), 160.0, 9000, kind="still") for k in range(20)]
    rows += [row(22 + 0.1 * k, None, 5.0) for k in range(80)]
    s = summarize_rows(rows, reference="right-ccw")
    assert s["still_s"] == pytest.approx(28.0)
    assert s["moving_s"] == pytest.approx(2.0)
    assert s["moving_share"] == pytest.approx(2 / 30)
    assert s["dominant_direction_deg"] == pytest.approx(90, abs=1.5)
    assert s["compass"] == "N"
    assert s["speed"] == pytest.approx(160.0)
    assert s["modes"] == [] and s["streams"].startswith("one stream: 90°")
    assert s["camera"]["moving_share"] == 0.0
    assert s["camera"]["kinds"] == {"still": pytest.approx(1.0)}


def test_area_weighting_lets_the_big_motion_win():
    rows = [row(0.1 * k, 0.0, 10.0, 100) for k in range(30)]  # a small thing, long
    rows += [row(3 + 0.1 * k, 180.0, 80.0, 20000) for k in range(10)]  # a bus, briefly
    s = summarize_rows(rows, reference="right-ccw")
    assert abs(s["dominant_direction_deg"]) == pytest.approx(180, abs=1)
    assert s["speed"] == 80.0


def test_frozen_clip_is_all_still():
    rows = [row(0.1 * k, None, 0.0) for k in range(50)]
    s = summarize_rows(rows, reference="right-ccw")
    assert s["still_s"] == pytest.approx(s["duration_s"]) == pytest.approx(5.0)
    assert s["dominant_direction_deg"] is None and s["compass"] == ""
    assert s["speed"] == 0.0 and s["coherence"] is None and s["steadiness"] is None
    assert "nothing moved" in s["warnings"][0]


def test_ambiguous_camera_warns_and_old_signature_still_works():
    rows = [row(0.1 * k, 45.0, 20.0, 500, ambiguous=k < 5, kind="pan") for k in range(10)]
    s = summarize_rows(rows, reference="right-ccw")
    assert s["camera"]["ambiguous_share"] == pytest.approx(0.5)
    assert s["camera"]["moving_share"] == pytest.approx(1.0)
    assert any("ambiguous in 50 %" in w and "read as pan" in w for w in s["warnings"])
    # a fixed camera whose background a large mover hid says so
    rows = [row(0.1 * k, 45.0, 20.0, 500, ambiguous=k < 5, kind="still") for k in range(10)]
    w = summarize_rows(rows, reference="right-ccw")["warnings"]
    assert any("ambiguous in 50 %" in x and "read as a still camera" in x for x in w)
    old = summarize(
        [0, 1], [1, 1], [90.0, math.nan], [2.0, 0.0], reference="right-ccw", speed_unit="px/s"
    )
    assert old["dominant_direction_deg"] == pytest.approx(90) and old["moving_share"] == 0.5


# --- alerts only where motion is (video/temporal) -----------------------------------


def test_still_or_small_motion_never_alerts():
    tm = Temporal({"frame": Expectation(90, 30, min_duration=0.2)}, min_area=100, min_speed=5)
    for k in range(20):  # a junk direction against the expectation, but tiny or slow
        area = 50 if k < 10 else 5000
        spd = 20.0 if k < 10 else 1.0
        tm.update(0.1 * k, {"frame": (-90.0, spd, 0.5, None, None, area)})
    assert tm.events() == []
    tm2 = Temporal({"frame": Expectation(90, 30, min_duration=0.2)}, min_area=100, min_speed=5)
    for k in range(10):
        tm2.update(0.1 * k, {"frame": (-90.0, 20.0, 0.5, None, None, 5000)})
    assert len(tm2.events()) == 1
    # without a moving area (old rows) the gate is speed only: today's behaviour
    tm3 = Temporal({"frame": Expectation(90, 30, min_duration=0.2)})
    for k in range(10):
        tm3.update(0.1 * k, {"frame": (-90.0, 20.0, 0.5, None, None)})
    assert len(tm3.events()) == 1


class _Track:
    def __init__(self, tid, direction, speed=50.0):
        self.id, self.flow_direction, self.speed = tid, direction, speed
        self.history = []

    def against(self, *, center, tolerance, alert_after, hysteresis):
        from flowdir import motion

        return abs(float(motion.angle_difference(self.flow_direction, center))) > tolerance


def test_a_track_against_the_expectation_raises_an_event_with_its_id():
    tm = Temporal({"frame": Expectation(90, 30, min_duration=0.3)})
    good, bad = _Track(1, 90.0), _Track(2, -90.0)
    for k in range(10):
        live = [good, bad] if k < 6 else [good]
        assert tm.update_tracks(0.1 * k, live) == ([2] if k < 6 else [])
    evs = [e.to_dict() for e in tm.events()]
    assert len(evs) == 1
    e = evs[0]
    assert e["track_id"] == 2 and e["scope"] == "frame"
    assert e["start"] == 0.0 and e["end"] == pytest.approx(0.6) and e["pairs"] == 6
    assert e["max_deviation_deg"] == pytest.approx(180)
    assert set(e) == set(EVENT_COLUMNS)
