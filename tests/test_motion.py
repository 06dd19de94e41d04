"""The calculator against closed-form truth, the seed page's examples and properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from flowdir import motion
from flowdir.motion import FlowdirError

REFS = list(motion.REFERENCES)
finite = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)
angle = st.floats(-720, 720, allow_nan=False)


def ang_diff(a: float, b: float) -> float:
    """Smallest absolute difference of two angles in degrees."""
    return abs((a - b + 180.0) % 360.0 - 180.0)


# --- the seed page's two worked examples ---------------------------------------------


def test_car_example_image_axes():
    m = motion.compute(15, -8, dt=0.04)
    assert (float(m.vx), float(m.vy), float(m.speed)) == pytest.approx((375, -200, 425))
    assert float(m.direction) == pytest.approx(math.degrees(math.atan2(8, 15)))  # +28.07°
    assert round(float(m.direction), 2) == 28.07
    assert m.description() == "up and to the right, 28.1° above horizontal"


def test_car_example_as_the_page_printed_it_is_y_up():
    m = motion.compute(15, -8, dt=0.04, y_axis="up")
    assert round(float(m.direction), 1) == -28.1
    assert m.description().startswith("down and to the right")


def test_drone_example():
    m = motion.compute(-10, 15, dt=1 / 30, reference="down-cw")
    assert float(m.vx) == pytest.approx(-300)
    assert float(m.vy) == pytest.approx(450)
    assert float(m.speed) == pytest.approx(math.sqrt(300**2 + 450**2))  # 540.83
    assert round(float(m.speed), 2) == 540.83
    assert round(float(m.direction), 2) == 33.69  # not the page's 32.7°
    # it moved down and to the left, not "upwards"
    assert m.description().startswith("down and to the left")
    # the page's rounded dt reproduces its own numbers
    m2 = motion.compute(-10, 15, dt=0.0333)
    assert (round(float(m2.vx), 1), round(float(m2.vy), 2)) == (-300.3, 450.45)
    assert round(float(m2.speed), 1) == 541.4


def test_fps_equals_dt():
    a = motion.compute(-10, 15, fps=30)
    b = motion.compute(-10, 15, dt=1 / 30)
    assert float(a.speed) == pytest.approx(float(b.speed))


# --- each reference's zero and turn on screen -------------------------------------------

# unit displacements in image axes (y down): right, up, left, down on screen
SCREEN = {"right": (1, 0), "up": (0, -1), "left": (-1, 0), "down": (0, 1)}
CCW_NEXT = {"right": "up", "up": "left", "left": "down", "down": "right"}
CW_NEXT = {v: k for k, v in CCW_NEXT.items()}


@pytest.mark.parametrize("ref", REFS)
def test_each_reference_zero_and_positive_turn(ref):
    zero, turn = ref.split("-")
    nxt = (CCW_NEXT if turn == "ccw" else CW_NEXT)[zero]
    assert float(motion.direction(*SCREEN[zero], reference=ref)) == 0
    assert float(motion.direction(*SCREEN[nxt], reference=ref)) == pytest.approx(90)
    opposite = CCW_NEXT[CCW_NEXT[zero]]
    assert float(motion.direction(*SCREEN[opposite], reference=ref)) == 180  # not −180
    assert float(motion.direction(*SCREEN[opposite], reference=ref, angle_range="unsigned")) == 180


def test_known_conventions():
    # OpenCV's cartToPolar on image coordinates is right-cw (angle of (dx, dy) as given).
    assert float(motion.direction(1, 1, reference="right-cw")) == pytest.approx(45)
    # compass bearing: moving right is 90° (east), moving down-left is 225°
    assert float(motion.direction(1, 0, reference="up-cw", angle_range="unsigned")) == 90
    assert float(
        motion.direction(-1, 1, reference="up-cw", angle_range="unsigned")
    ) == pytest.approx(225)


def test_signed_range_is_half_open_even_for_negative_zero():
    for dy in (0.0, -0.0, -1e-30, 1e-30):
        d = float(motion.direction(-1.0, dy))
        assert -180 < d <= 180
    d32 = motion.direction(np.float32([-1, -1]), np.float32([-1e-30, 1e-30]))
    assert ((d32 > -180) & (d32 <= 180)).all()


def test_unsigned_range_below_360():
    d = motion.direction(np.float32([1, 1]), np.float32([1e-30, -1e-30]), angle_range="unsigned")
    assert ((d >= 0) & (d < 360)).all()


def test_radians():
    d = float(motion.direction(0, -1, units="rad"))
    assert d == pytest.approx(math.pi / 2)
    assert float(motion.direction(-1, 0, units="rad")) == pytest.approx(math.pi)


# --- zero motion, noise floor ----------------------------------------------------------


def test_zero_motion_has_no_direction():
    m = motion.compute(0, 0, dt=1)
    assert math.isnan(float(m.direction)) and not bool(m.moving)
    assert m.to_dict()["direction_deg"] is None
    assert m.to_dict()["compass"] == ""
    assert m.description() == "no motion (direction undefined)"


def test_noise_floor():
    s, d, mv = motion.polar([0.05, 0.2, 3.0], [0.0, 0.0, 4.0], noise_floor=0.1)
    assert mv.tolist() == [False, True, True]
    assert math.isnan(d[0]) and not math.isnan(d[1])
    assert s.tolist() == pytest.approx([0.05, 0.2, 5.0])  # speed is still reported


# --- dtypes, broadcasting, per frame -----------------------------------------------------


def test_float32_stays_float32():
    m = motion.compute(np.float32([1, 2]), np.float32([3, 4]), dt=0.5)
    for arr in (m.vx, m.vy, m.speed, m.direction):
        assert arr.dtype == np.float32


def test_float64_and_int_inputs_give_float64():
    assert motion.compute(np.array([1, 2]), np.array([3, 4])).speed.dtype == np.float64
    assert motion.compute([1.0], [2.0]).speed.dtype == np.float64


def test_broadcasting_and_per_element_dt():
    m = motion.compute(np.ones((2, 3)), np.array([0.0, 1.0, 2.0]), dt=np.array([[1.0], [2.0]]))
    assert m.speed.shape == (2, 3)
    assert m.speed[1, 2] == pytest.approx(math.hypot(1, 2) / 2)
    assert m.vx[1, 0] == pytest.approx(0.5)


def test_per_frame_without_time():
    m = motion.compute(3, 4)
    assert m.per_frame and m.speed_unit == "px/frame" and float(m.speed) == 5
    assert motion.compute(3, 4, dt=1).speed_unit == "px/s"


def test_inputs_are_not_changed():
    dx, dy = np.array([1.0, -2.0]), np.array([3.0, 4.0])
    m = motion.compute(dx, dy, dt=0.5)
    m.vx[:] = 99
    assert dx.tolist() == [1.0, -2.0] and dy.tolist() == [3.0, 4.0]


def test_chunked_kernel_matches_numpy_across_chunk_borders():
    rng = np.random.default_rng(1)
    n = 3 * (1 << 14) + 17
    dx, dy = rng.normal(size=n), rng.normal(size=n)
    dx[5] = dy[5] = 0
    s, d, mv = motion.polar(dx, dy, dt=0.25, reference="right-cw")
    np.testing.assert_allclose(s, np.hypot(dx, dy) / 0.25)
    ok = mv
    np.testing.assert_allclose(d[ok], np.degrees(np.arctan2(dy, dx))[ok], atol=1e-12)
    assert not mv[5] and math.isnan(d[5])


# --- words and compass -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("dx", "dy", "words"),
    [
        (1, 0, "to the right"),
        (-1, 0, "to the left"),
        (0, -1, "straight up"),
        (0, 1, "straight down"),
        (1, -1, "up and to the right, 45.0° above horizontal"),
        (-1, 1, "down and to the left, 45.0° below horizontal"),
        (-math.sqrt(3), -1, "up and to the left, 30.0° above horizontal"),
    ],
)
def test_words(dx, dy, words):
    assert motion.compute(dx, dy).description() == words


@pytest.mark.parametrize(
    ("dx", "dy", "c8", "c16"),
    [
        (0, -1, "N", "N"),
        (1, 0, "E", "E"),
        (0, 1, "S", "S"),
        (-1, 0, "W", "W"),
        (1, -1, "NE", "NE"),
        (-1, 1, "SW", "SW"),
        (15, -8, "NE", "ENE"),
    ],
)
def test_compass_names_n_is_up_on_screen(dx, dy, c8, c16):
    m = motion.compute(dx, dy, reference="left-cw")  # the reference must not matter
    assert m.compass(8) == c8 and m.compass(16) == c16


def test_compass_array():
    names = motion.compass(np.array([0.0, 90.0, np.nan]))
    assert names.tolist() == ["E", "N", ""]


# --- uncertainty ---------------------------------------------------------------------------


def test_uncertainty_closed_form():
    m = motion.compute(30, 40, dt=2.0, sigma_px=0.5, sigma_dt=0.01)
    v = 25.0
    assert float(m.speed_sigma) == pytest.approx(math.hypot(0.5 / 2, v * 0.01 / 2))
    assert float(m.direction_sigma) == pytest.approx(math.degrees(0.5 / 50))
    assert bool(m.determined)


def test_velocity_component_uncertainty():
    m = motion.compute(30, -40, dt=2.0, sigma_px=0.5, sigma_dt=0.01)
    assert float(m.vx_sigma) == pytest.approx(math.hypot(0.25, 15 * 0.01 / 2))
    assert float(m.vy_sigma) == pytest.approx(math.hypot(0.25, 20 * 0.01 / 2))
    rng = np.random.default_rng(5)
    n = 400_000
    mc = motion.velocity(
        30 + rng.normal(0, 0.5, n), -40 + rng.normal(0, 0.5, n), dt=2.0 + rng.normal(0, 0.01, n)
    )
    assert np.std(mc[0]) == pytest.approx(float(m.vx_sigma), rel=0.03)
    assert np.std(mc[1]) == pytest.approx(float(m.vy_sigma), rel=0.03)


def test_velocity_overflow_is_an_error():
    with pytest.raises(FlowdirError, match="overflows"):
        motion.compute(1e308, 1.0, dt=1e-300)


def test_components_name_the_formula():
    for ref in REFS:
        for y in ("down", "up"):
            p, q = motion.components(ref, y)
            val = {"dx": 3.0, "dy": -7.0, "-dx": -3.0, "-dy": 7.0}
            want = math.degrees(math.atan2(val[q], val[p]))
            assert float(motion.direction(3.0, -7.0, reference=ref, y_axis=y)) == pytest.approx(
                want
            )


def test_direction_not_determined_near_zero():
    m = motion.compute(0.3, 0.2, dt=1, sigma_px=0.5)
    assert not bool(m.determined)
    assert m.to_dict()["direction_determined"] is False


@pytest.mark.parametrize(
    ("dx", "dy", "sig", "sig_t"), [(12.0, -5.0, 0.4, 0.0), (-3.0, 8.0, 0.2, 0.002)]
)
def test_uncertainty_matches_monte_carlo(dx, dy, sig, sig_t):
    dt = 0.1
    m = motion.compute(dx, dy, dt=dt, sigma_px=sig, sigma_dt=sig_t or None)
    rng = np.random.default_rng(7)
    n = 400_000
    sx = dx + rng.normal(0, sig, n)
    sy = dy + rng.normal(0, sig, n)
    st_ = dt + rng.normal(0, sig_t, n) if sig_t else dt
    mc = motion.compute(sx, sy, dt=st_)
    assert np.std(mc.speed) == pytest.approx(float(m.speed_sigma), rel=0.03)
    # circular standard deviation of the sampled directions
    ux, uy = motion.unit_vector(mc.direction)
    r = math.hypot(np.mean(ux), np.mean(uy))
    circ_sd = math.degrees(math.sqrt(-2 * math.log(r)))
    assert circ_sd == pytest.approx(float(m.direction_sigma), rel=0.03)


# --- properties ----------------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(finite, finite, st.floats(-360, 360), st.sampled_from(REFS), st.sampled_from(["down", "up"]))
def test_rotating_the_displacement_rotates_the_direction(dx, dy, theta, ref, y_axis):
    assume(math.hypot(dx, dy) > 1e-3)
    # rotate the displacement by theta counter-clockwise *on screen*
    t = math.radians(theta)
    u = -dy if y_axis == "down" else dy  # screen-up component
    rx, ru = dx * math.cos(t) - u * math.sin(t), dx * math.sin(t) + u * math.cos(t)
    rdy = -ru if y_axis == "down" else ru
    a = float(motion.direction(dx, dy, reference=ref, y_axis=y_axis))
    b = float(motion.direction(rx, rdy, reference=ref, y_axis=y_axis))
    turn = 1 if ref.endswith("-ccw") else -1
    assert ang_diff(b, a + turn * theta) < 1e-6


@settings(max_examples=100, deadline=None)
@given(finite, finite, st.floats(1e-3, 1e3), st.floats(1e-3, 1e3), st.sampled_from(REFS))
def test_scaling_dt_scales_speed_and_leaves_direction(dx, dy, dt, k, ref):
    assume(math.hypot(dx, dy) > 1e-6)
    a = motion.compute(dx, dy, dt=dt, reference=ref)
    b = motion.compute(dx, dy, dt=dt * k, reference=ref)
    assert float(b.speed) == pytest.approx(float(a.speed) / k, rel=1e-9)
    assert float(b.direction) == float(a.direction)


@settings(max_examples=200, deadline=None)
@given(
    finite,
    finite,
    st.sampled_from(REFS),
    st.sampled_from(REFS),
    st.sampled_from(["signed", "unsigned"]),
)
def test_converting_between_references_is_consistent(dx, dy, r1, r2, rng):
    assume(math.hypot(dx, dy) > 1e-6)
    a = float(motion.direction(dx, dy, reference=r1))
    b = float(motion.direction(dx, dy, reference=r2, angle_range=rng))
    c = float(motion.convert(a, from_reference=r1, to_reference=r2, angle_range=rng))
    assert ang_diff(b, c) < 1e-9
    back = float(motion.convert(c, from_reference=r2, to_reference=r1))
    assert ang_diff(a, back) < 1e-9


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(finite, finite), min_size=1, max_size=40), st.sampled_from(REFS))
def test_array_results_equal_scalar_results(pairs, ref):
    dx = np.array([p[0] for p in pairs])
    dy = np.array([p[1] for p in pairs])
    arr = motion.compute(dx, dy, fps=25, reference=ref, angle_range="unsigned")
    for i, (x, y) in enumerate(pairs):
        one = motion.compute(x, y, fps=25, reference=ref, angle_range="unsigned")
        assert float(arr.speed[i]) == float(one.speed)
        d1, d2 = float(arr.direction[i]), float(one.direction)
        assert (math.isnan(d1) and math.isnan(d2)) or d1 == d2


@settings(max_examples=200, deadline=None)
@given(finite, finite, st.sampled_from(REFS))
def test_flipping_the_y_axis_mirrors_the_angle(dx, dy, ref):
    assume(math.hypot(dx, dy) > 1e-6)
    down = float(motion.direction(dx, dy, reference=ref, y_axis="down"))
    up = float(motion.direction(dx, dy, reference=ref, y_axis="up"))
    # the same numbers read in the other y convention are the mirror image across the
    # horizontal screen axis: the screen angles are negatives of each other
    phi_down = float(motion.convert(down, from_reference=ref, to_reference="right-ccw"))
    phi_up = float(motion.convert(up, from_reference=ref, to_reference="right-ccw"))
    assert ang_diff(phi_down, -phi_up) < 1e-9


@settings(max_examples=100, deadline=None)
@given(angle, st.sampled_from(REFS), st.sampled_from(["down", "up"]))
def test_unit_vector_points_along_the_angle(a, ref, y_axis):
    ux, uy = motion.unit_vector(a, reference=ref, y_axis=y_axis)
    back = float(motion.direction(ux, uy, reference=ref, y_axis=y_axis))
    assert ang_diff(back, a) < 1e-9


# --- errors --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"dt": 0}, "dt"),
        ({"dt": -1}, "dt"),
        ({"fps": 0}, "fps"),
        ({"fps": -30}, "fps"),
        ({"dt": float("nan")}, "dt"),
        ({"dt": 1, "fps": 1}, "not both"),
        ({"reference": "north"}, "reference"),
        ({"y_axis": "sideways"}, "y_axis"),
        ({"angle_range": "wide"}, "angle_range"),
        ({"units": "grad"}, "units"),
        ({"noise_floor": -1}, "noise_floor"),
        ({"sigma_px": -0.1}, "sigma_px"),
        ({"sigma_dt": 0.1}, "sigma_dt"),
    ],
)
def test_bad_arguments_name_themselves(kwargs, words):
    with pytest.raises(FlowdirError, match=words):
        motion.compute(1.0, 2.0, **kwargs)


def test_unknown_reference_lists_allowed_values():
    with pytest.raises(FlowdirError) as err:
        motion.compute(1, 1, reference="north")
    assert "right-ccw" in str(err.value) and "up-cw" in str(err.value)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_displacement(bad):
    with pytest.raises(FlowdirError, match="dy must be finite"):
        motion.compute(np.array([1.0, 2.0]), np.array([0.0, bad]))
    with pytest.raises(FlowdirError, match="finite"):
        motion.velocity(bad, 1.0)


def test_shapes_that_do_not_broadcast():
    with pytest.raises(FlowdirError, match="broadcast"):
        motion.compute(np.zeros(3), np.zeros(4))


def test_non_numeric():
    with pytest.raises(FlowdirError, match="dx and dy"):
        motion.compute("east", 1)


def test_it_is_a_value_error():
    assert issubclass(FlowdirError, ValueError)
