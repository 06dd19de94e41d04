"""`flowdir calc`: the readable table, JSON, CSV streaming and one-line errors."""

from __future__ import annotations

import csv
import io
import json
import math
import subprocess
import sys

import pytest

from flowdir.cli import main


def run(args, capsys):
    code = main(args)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_table_for_the_car(capsys):
    code, out, _ = run(["calc", "--dx", "15", "--dy", "-8", "--dt", "0.04"], capsys)
    assert code == 0
    assert "375 px/s" in out and "-200 px/s" in out and "425 px/s" in out
    assert "28.07°" in out and "up and to the right" in out


def test_json_keys_and_values(capsys):
    code, out, _ = run(
        [
            "calc",
            "--dx",
            "-10",
            "--dy",
            "15",
            "--fps",
            "30",
            "--reference",
            "down-cw",
            "--sigma-px",
            "0.5",
            "--json",
        ],
        capsys,
    )
    assert code == 0
    r = json.loads(out)
    for key in (
        "vx",
        "vy",
        "speed",
        "direction_deg",
        "moving",
        "description",
        "compass",
        "reference",
        "y_axis",
        "direction_sigma_deg",
        "speed_sigma",
    ):
        assert key in r
    assert r["vx"] == pytest.approx(-300) and r["vy"] == pytest.approx(450)
    assert r["direction_deg"] == pytest.approx(math.degrees(math.atan2(10, 15)))
    assert r["speed_sigma"] == pytest.approx(0.5 * 30)
    assert r["reference"] == "down-cw" and r["y_axis"] == "down"


def test_json_zero_motion_is_null(capsys):
    code, out, _ = run(["calc", "--dx", "0", "--dy", "0", "--dt", "1", "--json"], capsys)
    r = json.loads(out)
    assert code == 0 and r["direction_deg"] is None and r["moving"] is False


def test_per_frame_without_time(capsys):
    code, out, _ = run(["calc", "--dx", "3", "--dy", "4", "--json"], capsys)
    assert code == 0
    r = json.loads(out)
    assert r["speed"] == 5 and r["speed_unit"] == "px/frame"


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--dx", "1", "--dy", "1", "--dt", "0"], "dt"),
        (["--dx", "1", "--dy", "1", "--dt", "-2"], "dt"),
        (["--dx", "1", "--dy", "1", "--fps", "0"], "fps"),
        (["--dx", "1", "--dy", "1", "--dt", "1", "--fps", "2"], "not both"),
        (["--dx", "1", "--dy", "1", "--reference", "north"], "reference"),
        (["--dx", "abc", "--dy", "1"], "--dx"),
        (["--dy", "1"], "--dx"),
        (["--dx", "nan", "--dy", "1"], "dx"),
    ],
)
def test_errors_are_one_line_exit_2(args, words):
    p = subprocess.run(
        [sys.executable, "-m", "flowdir", "calc", *args], capture_output=True, text=True
    )
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], p.stderr
    assert p.stdout == ""


def test_csv_streaming(tmp_path, capsys):
    path = tmp_path / "rows.csv"
    path.write_text("dx,dy,dt\n15,-8,0.04\n0,0,1\n-10,15,0.0333333333333\n")
    code, out, _ = run(["calc", "--csv", str(path), "--reference", "right-ccw"], capsys)
    assert code == 0
    rows = list(csv.DictReader(io.StringIO(out)))
    assert len(rows) == 3
    assert float(rows[0]["vx"]) == pytest.approx(375)
    assert float(rows[0]["direction_deg"]) == pytest.approx(28.0725, abs=1e-4)
    assert rows[1]["direction_deg"] == "" and rows[1]["moving"] == "false"
    assert rows[2]["speed_unit"] == "px/s"


def test_csv_with_fps_column_and_many_rows(tmp_path, capsys):
    path = tmp_path / "rows.csv"
    n = 70_000  # more than one streaming batch
    path.write_text("dx,dy,fps\n" + "3,4,10\n" * n)
    code, out, _ = run(["calc", "--csv", str(path)], capsys)
    assert code == 0
    lines = out.splitlines()
    assert len(lines) == n + 1
    assert lines[-1].split(",")[lines[0].split(",").index("speed")] == "50.0"


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("dx,dy,dt\n1,2,1\n3,x,1\n", ":3: column dy"),
        ("dx,dy,dt\n1,2,1\n1,2,1\n1,2,0\n", ":4: dt"),
        ("dy,dt\n1,2\n", "missing column(s) dx"),
        ("", "empty"),
    ],
)
def test_csv_bad_row_reports_its_line(tmp_path, text, words):
    path = tmp_path / "rows.csv"
    path.write_text(text)
    p = subprocess.run(
        [sys.executable, "-m", "flowdir", "calc", "--csv", str(path)],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 2 and words in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_csv_missing_file():
    p = subprocess.run(
        [sys.executable, "-m", "flowdir", "calc", "--csv", "/no/such.csv"],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 2 and "/no/such.csv" in p.stderr
