"""`companion scan FILE [--params P] [--json] [--plot OUT.png]` as a user runs it."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from companion.cli import main

ROOT = Path(__file__).resolve().parents[2]
RECORDED_LIDAR = ROOT / "tests" / "data" / "lidar"  # real scans, see its README


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "companion.cli", *args], capture_output=True, text=True, timeout=60)


def made_up_scan(tmp_path: Path) -> Path:
    """360 beams, -180..179: a buoy dead ahead at 2 m (-5..5), a wall to starboard (-100..-60) at 1.5 m."""
    lines = ["angle_deg,range_m"]
    for a in range(-180, 180):
        if -5 <= a <= 5:
            r = "2.0"
        elif -100 <= a <= -60:
            r = "1.5"
        elif a == 90:
            r = "0"  # no return
        elif a == 91:
            r = "inf"
        else:
            r = ""
        lines.append(f"{a},{r}")
    p = tmp_path / "scan.csv"
    p.write_text("\n".join(lines) + "\n")
    return p


def test_json_for_a_made_up_scan(tmp_path, capsys):
    assert main(["scan", str(made_up_scan(tmp_path)), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["obstacles"] == [
        {"start_deg": -100.0, "end_deg": -60.0, "range_m": 1.5, "min_range_m": 1.5, "n_beams": 41, "in_detection_range": True},
        {"start_deg": -5.0, "end_deg": 5.0, "range_m": 2.0, "min_range_m": 2.0, "n_beams": 11, "in_detection_range": True},
    ]
    # Zones: -60..-5 (55°) and 5..260 (= -100 through 180: 255°, the widest).
    assert [(z["start_deg"], z["end_deg"], z["start_range_m"], z["end_range_m"]) for z in d["zones"]] == [
        (-60.0, -5.0, 1.5, 2.0),
        (5.0, -100.0, 2.0, 1.5),
    ]
    assert d["chosen_zone"] == 1
    # eq. 11 (text): (5·2 + 260·1.5)/3.5 = 114.2857° CCW = 114.29° to port.
    assert d["desired_bearing_deg"] == pytest.approx(-(5 * 2.0 + 260 * 1.5) / 3.5)
    assert d["mode"] == "avoid" and d["nearest_obstacle_m"] == 1.5 and d["full_circle"]


def test_printed_variant_and_params_file(tmp_path, capsys):
    scan = made_up_scan(tmp_path)
    params = tmp_path / "p.toml"
    params.write_text('[safety_zone]\nheading_weighting = "printed"\n')
    assert main(["scan", str(scan), "--json", "--params", str(params)]) == 0
    d = json.loads(capsys.readouterr().out)
    # printed eq. 11: (5·1.5 + 260·2)/3.5 = 150.71° CCW
    assert d["desired_bearing_deg"] == pytest.approx(-(5 * 1.5 + 260 * 2.0) / 3.5)
    assert d["heading_weighting"] == "printed"


def test_no_zone_gives_null(tmp_path, capsys):
    p = tmp_path / "box.csv"
    p.write_text("angle_deg,range_m\n" + "\n".join(f"{a},{1.0 + (a // 120) * 0.5}" for a in range(360)))
    assert main(["scan", str(p), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["zones"] == [] and d["chosen_zone"] is None and d["desired_bearing_deg"] is None
    assert d["mode"] == "blocked"


def test_text_summary_and_plot(tmp_path):
    out = tmp_path / "fig9.png"
    res = run("scan", str(made_up_scan(tmp_path)), "--plot", str(out))
    assert res.returncode == 0, res.stderr
    assert "desired bearing: -114.3 deg" in res.stdout and "to port" in res.stdout
    assert out.stat().st_size > 10_000 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "content, match",
    [
        ("", ":1: empty file"),
        ("angle,range\n0,1\n", ":1: expected the header"),
        ("angle_deg,range_m\n0,1\n1,abc\n", ":3: range 'abc' is not a number"),
        ("angle_deg,range_m\n0,1\n1\n", ":3: expected 2 comma-separated fields"),
        ("angle_deg,range_m\n0,1\n1,-2\n", ":3: range must be >= 0"),
        ("angle_deg,range_m\n0,1\nnan,1\n", ":3: angle must be finite"),
        ("angle_deg,range_m\n0,1\n90,1\n360,1\n", ":4: a scan spans less than 360"),
        ("angle_deg,range_m\n0,1\n1,1\n", "at least 3 beams"),
        ("scan,angle_deg,range_m\nx,0,1\n", ":2: scan number 'x' is not an integer"),
    ],
)
def test_bad_files_one_line_and_status_2(tmp_path, content, match):
    p = tmp_path / "bad.csv"
    p.write_text(content)
    res = run("scan", str(p), "--json")
    assert res.returncode == 2
    assert res.stdout == ""
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0], res.stderr


def test_missing_file_and_bad_params_exit_2(tmp_path):
    res = run("scan", str(tmp_path / "none.csv"))
    assert res.returncode == 2 and "no such file" in res.stderr
    bad = tmp_path / "p.toml"
    bad.write_text("[gps_filter]\nalpha = 3\n")
    res = run("scan", str(made_up_scan(tmp_path)), "--params", str(bad))
    assert res.returncode == 2 and f"{bad}:2:" in res.stderr
    res = run("scan")
    assert res.returncode == 2


@pytest.mark.parametrize("name, scan", [("hokuyo-urg04lx-indoor-240deg.csv.gz", 7), ("sick-lms-indoor-180deg.csv.gz", 3),
                                        ("scanner-360deg-1024beams.csv.gz", 1), ("room-360deg-154beams.csv.gz", 0)])
def test_recorded_scans(name, scan, capsys):
    assert main(["scan", str(RECORDED_LIDAR / name), "--scan", str(scan), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["scan"] == scan
    if not d["full_circle"]:
        lo, hi = d["unseen_sector"]["end_deg"], d["unseen_sector"]["start_deg"]
        for z in d["zones"]:
            assert lo <= z["start_deg"] <= hi and lo <= z["end_deg"] <= hi
            assert z["start_deg"] <= z["end_deg"]  # a zone never wraps through the unseen rear
    b = d["desired_bearing_deg"]
    assert b is None or -180.0 < b <= 180.0


def test_scan_index_out_of_range(tmp_path):
    p = tmp_path / "multi.csv"
    p.write_text("scan,angle_deg,range_m\n" + "\n".join(f"{s},{a},1.0" for s in (0, 1) for a in range(0, 360, 10)))
    res = run("scan", str(p), "--scan", "4")
    assert res.returncode == 2 and "no scan 4" in res.stderr
    res = run("scan", str(p), "--scan", "1", "--json")
    assert res.returncode == 0 and json.loads(res.stdout)["scan"] == 1
