"""POST /api/v1/motion and the app's pages, through FastAPI's TestClient.

Expected numbers are worked out by hand (the issue's two worked examples) or in
closed form with ``math``, never copied from what the code printed.
"""

from __future__ import annotations

import json
import math
import re
import warnings

import pytest

from flowdir.web import create_app
from flowdir.web.app import STATIC, plotly_js_path

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # starlette's note that it prefers httpx2
    from fastapi.testclient import TestClient


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    app = create_app(data_dir=tmp_path_factory.mktemp("data"))
    with TestClient(app) as c:
        yield c


def post(client, **body):
    return client.post("/api/v1/motion", json=body)


def ok(client, **body):
    r = post(client, **body)
    assert r.status_code == 200, r.text
    return r.json()


def atan2_deg(y, x):
    return math.degrees(math.atan2(y, x))


# --- the worked examples ------------------------------------------------------------


def test_car_example(client):
    r = ok(client, dx=15, dy=-8, dt=0.04)
    assert r["vx"] == pytest.approx(15 / 0.04) == pytest.approx(375)
    assert r["vy"] == pytest.approx(-200)
    assert r["speed"] == pytest.approx(425)  # 15-8-17 triangle: 17 / 0.04
    # y down: dy = -8 is up on screen; right-ccw angle is atan(8/15) above the horizontal.
    assert r["direction_deg"] == pytest.approx(atan2_deg(8, 15))
    assert round(r["direction_deg"], 2) == 28.07
    assert r["description"].startswith("up and to the right")
    assert r["compass"] == "NE" and r["compass16"] == "ENE"
    assert r["speed_unit"] == "px/s" and r["moving"] is True
    assert r["dt"] == 0.04 and r["fps"] is None


def test_car_example_with_y_up_gives_the_seed_pages_minus_28(client):
    r = ok(client, dx=15, dy=-8, dt=0.04, y_axis="up")
    assert round(r["direction_deg"], 1) == -28.1
    assert r["description"].startswith("down and to the right")


def test_drone_example(client):
    r = ok(client, dx=-10, dy=15, fps=30, reference="down-cw")
    assert r["dt"] == pytest.approx(1 / 30)
    assert r["vx"] == pytest.approx(-300)
    assert r["vy"] == pytest.approx(450)
    assert r["speed"] == pytest.approx(math.hypot(300, 450)) == pytest.approx(540.8327, abs=1e-4)
    # 0° = down, clockwise on screen (towards the left): atan(10/15) from straight down.
    assert r["direction_deg"] == pytest.approx(atan2_deg(10, 15))
    assert round(r["direction_deg"], 2) == 33.69
    assert r["description"].startswith("down and to the left")
    assert r["formula"] == {"p": "Δy", "p_px": 15.0, "q": "−Δx", "q_px": 10.0}


def test_drone_with_rounded_dt_reproduces_the_seed_pages_numbers(client):
    r = ok(client, dx=-10, dy=15, dt=0.0333, reference="down-cw")
    assert round(r["vx"], 1) == -300.3
    assert round(r["vy"], 2) == 450.45
    assert round(r["speed"], 1) == 541.4


def test_compass_bearing_unsigned(client):
    r = ok(client, dx=15, dy=-8, dt=0.04, reference="up-cw", range="unsigned")
    assert r["direction_deg"] == pytest.approx(90 - atan2_deg(8, 15))  # 61.93°
    r = ok(client, dx=-15, dy=-8, dt=0.04, reference="up-cw", range="unsigned")
    assert r["direction_deg"] == pytest.approx(270 + atan2_deg(8, 15))  # up-left: 298.07°


def test_zero_motion_has_no_direction(client):
    r = ok(client, dx=0, dy=0, dt=1)
    assert r["direction_deg"] is None and r["moving"] is False
    assert r["speed"] == 0 and "no motion" in r["description"]
    assert r["screen"]["vector"] is None and r["compass"] == ""


def test_noise_floor(client):
    r = ok(client, dx=0.3, dy=0.4, dt=1, noise_floor=0.5)  # |d| = 0.5 is not > 0.5
    assert r["direction_deg"] is None and r["speed"] == pytest.approx(0.5)


def test_uncertainty(client):
    r = ok(client, dx=15, dy=-8, dt=0.04, sigma_px=0.5)
    assert r["speed_sigma"] == pytest.approx(0.5 / 0.04)
    assert r["vx_sigma"] == pytest.approx(0.5 / 0.04)
    assert r["vy_sigma"] == pytest.approx(0.5 / 0.04)
    assert r["direction_sigma_deg"] == pytest.approx(math.degrees(0.5 / 17))
    assert r["direction_determined"] is True
    assert r["length_px"] == pytest.approx(17)
    # σ_dt adds v·σ_dt/dt in quadrature.
    r = ok(client, dx=15, dy=-8, dt=0.04, sigma_px=0.5, sigma_dt=0.001)
    assert r["speed_sigma"] == pytest.approx(math.hypot(12.5, 425 * 0.001 / 0.04))
    assert r["vx_sigma"] == pytest.approx(math.hypot(12.5, 375 * 0.001 / 0.04))
    # |d| = 1 px < 3σ: the direction is not determined.
    r = ok(client, dx=1, dy=0, dt=1, sigma_px=0.5)
    assert r["direction_determined"] is False


# --- what the page draws with ---------------------------------------------------------


def test_screen_vectors_for_the_dial(client):
    car = ok(client, dx=15, dy=-8, dt=0.04)["screen"]
    assert car["zero"] == [1, 0] and car["plus90"] == [0, -1] and car["turn"] == "ccw"
    assert car["vector"] == pytest.approx([15 / 17, -8 / 17])  # y down: as given
    car_up = ok(client, dx=15, dy=-8, dt=0.04, y_axis="up")["screen"]
    assert car_up["vector"] == pytest.approx([15 / 17, 8 / 17])  # dy=-8 with y up is down
    drone = ok(client, dx=-10, dy=15, fps=30, reference="down-cw")["screen"]
    assert drone["zero"] == [0, 1] and drone["plus90"] == [-1, 0] and drone["turn"] == "cw"
    n = math.hypot(10, 15)
    assert drone["vector"] == pytest.approx([-10 / n, 15 / n])
    # half the angle from 0° (down) toward the vector, clockwise on screen
    h = math.radians(atan2_deg(10, 15) / 2)
    assert drone["half"] == pytest.approx([-math.sin(h), math.cos(h)])


@pytest.mark.parametrize("y_axis", ["down", "up"])
@pytest.mark.parametrize(
    "reference",
    ["right-ccw", "right-cw", "up-ccw", "up-cw", "left-ccw", "left-cw", "down-ccw", "down-cw"],
)
def test_formula_components_give_the_direction(client, reference, y_axis):
    dx, dy = 3.0, -7.0
    r = ok(client, dx=dx, dy=dy, dt=1, reference=reference, y_axis=y_axis)
    f = r["formula"]
    sym = {"Δx": dx, "−Δx": -dx, "Δy": dy, "−Δy": -dy}
    assert f["p_px"] == sym[f["p"]] and f["q_px"] == sym[f["q"]]
    assert atan2_deg(f["q_px"], f["p_px"]) == pytest.approx(r["direction_deg"])
    # The dial's vector is the motion as seen on screen (x right, y down).
    screen_dy = dy if y_axis == "down" else -dy
    n = math.hypot(dx, dy)
    assert r["screen"]["vector"] == pytest.approx([dx / n, screen_dy / n])


def test_many_vectors(client):
    r = ok(client, dx=[3, 0, -2], dy=[4, 0, 0], fps=10, sigma_px=0.1)
    assert r["count"] == 3
    assert r["vx"] == pytest.approx([30, 0, -20])
    assert r["vy"] == pytest.approx([40, 0, 0])
    assert r["speed"] == pytest.approx([50, 0, 20])
    assert r["direction_deg"][0] == pytest.approx(atan2_deg(-4, 3))  # y down: dy>0 is down
    assert r["direction_deg"][1] is None and r["direction_deg"][2] == pytest.approx(180)
    assert r["moving"] == [True, False, True]
    assert r["compass"] == ["SE", "", "W"]
    assert r["dt"] == pytest.approx([0.1] * 3)
    assert r["speed_sigma"] == pytest.approx([1.0] * 3)
    assert r["direction_sigma_deg"][1] is None


def test_many_vectors_with_per_vector_dt(client):
    r = ok(client, dx=[1, 1], dy=[0, 0], dt=[0.5, 0.25])
    assert r["vx"] == pytest.approx([2, 4])


def test_long_list_is_computed(client):
    n = 5000
    r = ok(client, dx=[1.0] * n, dy=[-1.0] * n, dt=1)
    assert r["count"] == n and r["direction_deg"][-1] == pytest.approx(45)


# --- bad input: 422 naming the field ------------------------------------------------------

BAD = [
    ({"dy": 1, "dt": 1}, "dx", "required"),
    ({"dx": 1, "dt": 1}, "dy", "required"),
    ({"dx": "abc", "dy": 1, "dt": 1}, "dx", "number"),
    ({"dx": "15", "dy": 1, "dt": 1}, "dx", "number"),
    ({"dx": True, "dy": 1, "dt": 1}, "dx", "number"),
    ({"dx": [1, "a"], "dy": [1, 2], "dt": 1}, "dx", "item 1"),
    ({"dx": [], "dy": 1, "dt": 1}, "dx", "empty"),
    ({"dx": 1, "dy": None, "dt": 1}, "dy", "number"),
    ({"dx": 1, "dy": 1, "dt": 0}, "dt", "> 0"),
    ({"dx": 1, "dy": 1, "dt": -0.04}, "dt", "> 0"),
    ({"dx": 1, "dy": 1, "dt": "soon"}, "dt", "number"),
    ({"dx": 1, "dy": 1, "fps": 0}, "fps", "> 0"),
    ({"dx": 1, "dy": 1, "fps": -30}, "fps", "> 0"),
    ({"dx": 1, "dy": 1, "dt": 0.04, "fps": 25}, "dt", "not both"),
    ({"dx": 1, "dy": 1, "dt": 1, "reference": "north"}, "reference", "right-ccw"),
    ({"dx": 1, "dy": 1, "dt": 1, "y_axis": "sideways"}, "y_axis", "down"),
    ({"dx": 1, "dy": 1, "dt": 1, "range": "full"}, "range", "signed"),
    ({"dx": [1, 2, 3], "dy": [1, 2], "dt": 1}, "dy", "same length"),
    ({"dx": [1, 2], "dy": [1, 2], "dt": [1, 2, 3]}, "dt", "same length"),
    ({"dx": [1, 2], "dy": 1, "sigma_px": [0.1, 0.2, 0.3]}, "sigma_px", "same length"),
    ({"dx": 1, "dy": 1, "dt": 1, "sigma_px": -1}, "sigma_px", "≥ 0"),
    ({"dx": 1, "dy": 1, "sigma_dt": 0.01}, "sigma_dt", "needs dt"),
    ({"dx": 1, "dy": 1, "dt": 1, "noise_floor": -1}, "noise_floor", "≥ 0"),
    ({"dx": 1, "dy": 1, "fsp": 30}, "fsp", "not a field"),
]


@pytest.mark.parametrize(
    ("body", "field", "words"), BAD, ids=[f"{b[1]}-{i}" for i, b in enumerate(BAD)]
)
def test_bad_input_names_the_field(client, body, field, words):
    r = client.post("/api/v1/motion", json=body)
    assert r.status_code == 422, r.text
    e = r.json()
    assert e["error"] == "invalid_input"
    assert e["field"] == field
    assert words in e["message"]
    assert e["errors"][0]["field"] == field


@pytest.mark.parametrize(
    ("raw", "field"),
    [(b'{"dx": NaN, "dy": 1, "dt": 1}', "dx"), (b'{"dx": 1, "dy": 1e999, "dt": 1}', "dy")],
)
def test_non_finite_numbers(client, raw, field):
    r = client.post("/api/v1/motion", content=raw, headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["field"] == field
    assert "finite" in r.json()["message"]


def test_too_many_vectors(client):
    r = post(client, dx=[0.0] * 100_001, dy=0, dt=1)
    assert r.status_code == 422 and r.json()["field"] == "dx"
    assert "at most 100000" in r.json()["message"]


@pytest.mark.parametrize(
    ("raw", "words"), [(b"{dx: 1", "not valid JSON"), (b"[1, 2]", "JSON object")]
)
def test_body_that_is_not_an_object(client, raw, words):
    r = client.post("/api/v1/motion", content=raw, headers={"content-type": "application/json"})
    assert r.status_code == 422 and words in r.json()["message"]


def test_unknown_endpoint_is_json_404(client):
    r = client.get("/api/v1/nothing")
    assert r.status_code == 404 and r.json()["error"] == "not_found"


# --- pages, static files, docs --------------------------------------------------------------


def test_info_lists_the_references_and_methods(client):
    from flowdir.estimators import method_names

    info = client.get("/api/v1/info").json()
    assert [m["name"] for m in info["methods"]] == method_names()
    assert set(info["references"]) == {
        f"{z}-{t}" for z in ("right", "up", "left", "down") for t in ("ccw", "cw")
    }
    assert info["references"]["up-cw"]["zero"] == [0, -1]  # up on screen, y down
    assert info["references"]["up-cw"]["plus90"] == [1, 0]  # clockwise: right


def test_openapi_documents_the_api(client):
    spec = client.get("/openapi.json").json()
    assert "/api/v1/motion" in spec["paths"] and "/api/v1/jobs" in spec["paths"]
    assert "/api/v1/jobs/{job_id}/results" in spec["paths"]
    assert client.get("/docs").status_code == 200


def test_page_has_the_test_contract_ids(client):
    r = client.get("/")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    for id_ in ["dx", "dy", "dt", "fps", "reference", "y-axis", "sigma", "calculate", "reset",
                "copy", "direction", "vx", "vy", "speed", "chart"]:  # fmt: skip
        assert f'id="{id_}"' in r.text, id_
    options = re.findall(r'<option value="([a-z-]+)"[^>]*>([^<]+)<', r.text)
    labels = dict(options)
    assert labels["right-ccw"] == "Horizontal (Right is 0°)"
    assert labels["down-cw"] == "Vertical (Down is 0°)"
    assert labels["up-cw"] == "Compass (Up is 0°, clockwise)"


@pytest.mark.parametrize("page", ["/", "/analyze"])
def test_pages_load_nothing_from_elsewhere(client, page):
    r = client.get(page)
    csp = r.headers["content-security-policy"]
    assert "default-src 'self'" in csp and "script-src 'self'" in csp
    refs = re.findall(r'(?:src|href)="([^"]+)"', r.text)
    assert refs and all(u.startswith(("/", "#")) for u in refs), refs
    for u in refs:
        if not u.startswith("#"):
            assert client.get(u).status_code == 200, u
    for name in ("app.js", "analyze.js", "style.css"):
        text = (STATIC / name).read_text()
        assert not re.search(r"https?://(?!www\.w3\.org/2000/svg)", text), name


def test_the_pages_link_each_other(client):
    for page, other in (("/", "/analyze"), ("/analyze", "/")):
        nav = re.search(r"<nav.*?</nav>", client.get(page).text, re.S).group(0)
        assert f'href="{other}"' in nav and 'aria-current="page"' in nav


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_api_docs_load_only_local_files(client, page):
    """Swagger UI and ReDoc come from the installed fastapi-offline package, not a CDN."""
    html = client.get(page).text
    urls = re.findall(r'(?:src|href|spec-url)="([^"]+)"', html)
    urls += re.findall(r"url: '([^']+)'", html)  # Swagger UI's openapi.json
    assert len(urls) >= 3, urls
    assert not re.search(r"https?://", html), "an absolute URL in the docs page"
    for u in urls:
        assert u.startswith("/") and not u.startswith("//"), u
        r = client.get(u)
        assert r.status_code == 200 and len(r.content) > 100, u


def test_plotly_is_served_from_the_installed_package(client):
    r = client.get("/static/vendor/plotly.min.js")
    assert r.status_code == 200 and "javascript" in r.headers["content-type"]
    assert r.content == plotly_js_path().read_bytes()
    assert len(r.content) > 1_000_000


def test_serve_command_is_registered():
    from click.testing import CliRunner

    from flowdir.cli import cli

    out = CliRunner().invoke(cli, ["serve", "--help"])
    assert out.exit_code == 0
    for opt in ("--host", "--port", "--data-dir", "--max-upload-mb", "--jobs", "--keep-days",
                "--loop", "--http"):  # fmt: skip
        assert opt in out.output
    assert "127.0.0.1" in out.output and "8000" in out.output


def test_json_is_strict(client):
    """Answers are plain JSON (no NaN/Infinity tokens) even where values are undefined."""
    r = post(client, dx=[0, 1], dy=[0, 0], dt=1, sigma_px=0.1)
    json.loads(r.text, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
