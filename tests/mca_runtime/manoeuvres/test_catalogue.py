import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from cuelab.cli import main
from mca_runtime.exceptions import ManoeuvreError
from mca_runtime.manoeuvres.catalogue import (
    list_manoeuvres,
    load_manoeuvre,
    manoeuvre_info,
    summarize,
)
from mca_runtime.manoeuvres.course_file import load_course
from mca_runtime.manoeuvres.driver_variants import average_drives, variant_motion, variant_style
from mca_runtime.manoeuvres.generator import generate_drive

SHIPPED = {"thesis-urban", "thesis-urban-7", "training", "double-lane-change", "roundabout",
           "dresden-2014"}
KMH = 1 / 3.6


@pytest.fixture(scope="module")
def course():
    return load_course("thesis-urban")


@pytest.fixture(scope="module")
def base(course):
    return generate_drive(course).motion


@pytest.fixture(scope="module")
def variants(course):
    return [variant_motion(course, k) for k in range(6)]


def by_station(motion, values, stations):
    moving = np.concatenate([[True], np.diff(motion.s) > 0])
    return np.interp(stations, motion.s[moving], values[moving])


def test_catalogue_lists_and_describes_the_shipped_manoeuvres():
    assert set(list_manoeuvres()) >= SHIPPED
    assert manoeuvre_info("dresden-2014").kind == "recorded"
    assert any("CC-BY-SA 2.0" in note for note in manoeuvre_info("dresden-2014").notes)
    assert manoeuvre_info("thesis-urban@4").kind == "course"


@pytest.mark.parametrize("name, duration", [("thesis-urban", (290, 310)),
                                            ("thesis-urban-7", (290, 310)),
                                            ("training", (110, 135)),
                                            ("double-lane-change", (25, 40)),
                                            ("roundabout", (40, 70))])
def test_shipped_courses_have_plausible_durations_and_peaks(name, duration):
    summary = summarize(load_manoeuvre(name))
    assert duration[0] <= summary.duration <= duration[1]
    assert summary.whole.peak_ax <= 4.0  # urban driving: no emergency braking
    assert 3.0 <= summary.whole.peak_ay <= 7.0
    assert summary.whole.speed_min == 0.0


def test_roundabout_peaks_match_the_measured_crossing_of_fig_2_14():
    roundabout = summarize(load_manoeuvre("roundabout")).sections[1]
    assert roundabout.peak_ay == pytest.approx(5.0, abs=0.5)  # ~5 m/s²
    assert np.degrees(roundabout.peak_wz) == pytest.approx(30.0, abs=3.0)  # ~30 °/s


def test_thesis_urban_sections_follow_table_6_1():
    summary = summarize(load_manoeuvre("thesis-urban"))
    speeds = {s.name: (s.speed_min / KMH, s.speed_max / KMH) for s in summary.sections}
    assert speeds["Acceleration procedure"] == pytest.approx((0, 80), abs=0.5)
    assert speeds["Roundabout"][0] == pytest.approx(30, abs=2)
    assert speeds["Overland course 2"][1] == pytest.approx(90, abs=0.5)
    assert speeds["Sharp S-curves"][0] == pytest.approx(50, abs=0.5)
    assert speeds["Deceleration procedure"] == pytest.approx((0, 70), abs=0.5)
    assert [s.id for s in summary.sections] == list(range(1, 11))


def test_loaded_shipped_motion_is_cached_and_read_only():
    first = load_manoeuvre("roundabout")
    assert load_manoeuvre("roundabout") is first
    with pytest.raises(ValueError, match="read-only"):
        first.f[0, 0] = 1.0


@pytest.mark.parametrize("name, message", [
    ("nope", r"unknown manoeuvre 'nope' \(shipped: .*roundabout.*thesis-urban"),
    ("dresden-2014@2", r"dresden-2014 is a recorded drive; driver variants"),
    ("thesis-urban@x", r"expected NAME@K with an integer K >= 0"),
    ("missing.csv", r"missing\.csv: no such file"),
])
def test_unknown_or_bad_names_are_clear_errors(name, message):
    with pytest.raises(ManoeuvreError, match=message):
        load_manoeuvre(name)


def test_variants_are_deterministic_pure_functions_of_course_and_k(course):
    again = variant_motion(course, 3)
    np.testing.assert_array_equal(again.f, variant_motion(course, 3).f)
    # a fresh interpreter with another hash seed gives the same drive
    code = ("from mca_runtime.manoeuvres.course_file import load_course; "
            "from mca_runtime.manoeuvres.driver_variants import variant_motion; "
            "m = variant_motion(load_course('thesis-urban'), 3); "
            "print(repr(float(m.f.sum())), repr(float(m.p.sum())))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env={"PYTHONHASHSEED": "123", "PATH": ""}).stdout.split()
    assert [float(x) for x in out] == [float(again.f.sum()), float(again.p.sum())]


def test_variants_are_distinct(variants):
    for i, a in enumerate(variants):
        for b in variants[i + 1:]:
            assert a.n != b.n or np.abs(a.speed - b.speed).max() > 0.5
    assert len({round(v.duration, 2) for v in variants}) == len(variants)
    styles = [variant_style(load_course("thesis-urban"), k) for k in range(3)]
    assert len({s.accel_scale for s in styles}) == 3


def test_variants_stay_within_10_kmh_of_the_base_at_every_station(base, variants):
    stations = np.linspace(1.0, base.s[-1] - 1.0, 5000)
    reference = by_station(base, base.speed, stations)
    spread = []
    for variant in variants:
        difference = by_station(variant, variant.speed, stations) - reference
        assert np.abs(difference).max() <= 10.5 * KMH
        spread.append(np.abs(difference).max())
    assert max(spread) > 6 * KMH  # they do use the band


def test_variants_share_the_inertial_frame_and_the_road_station(base, variants):
    stations = np.linspace(0.0, base.s[-1], 3000)
    base_position = np.column_stack([by_station(base, base.p[:, i], stations) for i in range(3)])
    offsets = []
    for variant in variants:
        assert variant.s[0] == 0.0 and variant.s[-1] == pytest.approx(base.s[-1], abs=1e-6)
        position = np.column_stack([by_station(variant, variant.p[:, i], stations)
                                    for i in range(3)])
        offset = np.linalg.norm(position - base_position, axis=1)
        assert offset.max() <= 0.85  # the lane offset, limited to 0.8 m (plus drift)
        offsets.append(offset.mean())
        np.testing.assert_array_equal(np.unique(variant.section), np.unique(base.section))
    assert min(offsets) > 0.02  # steering corrections and lane offsets are there


def test_variants_vary_longitudinally_much_more_than_laterally(variants):
    # Table 8.2: mean variance over the drives by road position, a_x ≫ a_y ≫ yaw rate
    stations = np.linspace(10.0, variants[0].s[-1] - 10.0, 8000)
    a_x, a_y, yaw = [], [], []
    for v in variants:
        a_x.append(by_station(v, np.gradient(v.speed, v.dt), stations))
        a_y.append(by_station(v, v.speed * v.omega[:, 2], stations))
        yaw.append(by_station(v, v.omega[:, 2], stations))
    var_x, var_y, var_yaw = (np.var(np.array(a), axis=0).mean() for a in (a_x, a_y, yaw))
    assert var_x > 2 * var_y
    assert var_yaw < 1e-3 < var_y


def test_relabelled_course_has_the_same_drives():
    a = load_manoeuvre("thesis-urban@1")
    b = load_manoeuvre("thesis-urban-7@1")
    np.testing.assert_array_equal(a.f, b.f)
    assert a.section_names != b.section_names and b.name == "thesis-urban-7@1"


def test_averaging_identical_drives_returns_the_drive(base):
    mean = average_drives([base, base, base])
    assert mean.n == base.n
    for key in ("t", "f", "omega", "p", "heading", "speed", "s"):
        np.testing.assert_allclose(getattr(mean, key), getattr(base, key), atol=1e-9)
    np.testing.assert_array_equal(mean.section, base.section)


def test_average_driver_is_the_mean_by_road_position(variants):
    pair = variants[:2]
    mean = average_drives(pair)
    assert mean.name == "thesis-urban@mean" and mean.dt == pytest.approx(0.01)
    stations = np.linspace(5.0, mean.s[-1] - 5.0, 4000)
    expected_speed = np.mean([by_station(v, v.speed, stations) for v in pair], axis=0)
    np.testing.assert_allclose(by_station(mean, mean.speed, stations), expected_speed, atol=0.02)
    expected_y = np.mean([by_station(v, v.p[:, 1], stations) for v in pair], axis=0)
    np.testing.assert_allclose(by_station(mean, mean.p[:, 1], stations), expected_y, atol=0.02)
    assert pair[0].duration < mean.duration < pair[1].duration or \
        pair[1].duration < mean.duration < pair[0].duration


def test_averaging_drives_of_different_courses_fails(base):
    other = load_manoeuvre("roundabout")
    with pytest.raises(ManoeuvreError, match=r"drive 1 \(roundabout\) covers .*expected drives"):
        average_drives([base, other])
    with pytest.raises(ManoeuvreError, match="at least one drive"):
        average_drives([])


def test_cli_list_show_export_check(tmp_path, capsys):
    assert main(["manoeuvre", "list"]) == 0
    listing = capsys.readouterr().out
    assert all(name in listing for name in SHIPPED)
    assert main(["manoeuvre", "show", "thesis-urban-7"]) == 0
    shown = capsys.readouterr().out
    assert "duration 299" in shown and "Sharp turn 2" in shown and "|ω_z|" in shown
    out = tmp_path / "rb.csv"
    assert main(["manoeuvre", "export", "roundabout", "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    np.testing.assert_array_equal(load_manoeuvre(str(out)).f, load_manoeuvre("roundabout").f)
    assert main(["manoeuvre", "check", str(out)]) == 0
    assert "10 of 10 checks passed" in capsys.readouterr().out
    assert main(["manoeuvre", "show", "nope"]) == 2
    assert "cuelab: error: unknown manoeuvre 'nope' (shipped:" in capsys.readouterr().err


def test_cli_export_of_recorded_drive_keeps_the_attribution(tmp_path):
    out = tmp_path / "dresden.csv"
    assert main(["manoeuvre", "export", "dresden-2014", "--out", str(out)]) == 0
    header = [line for line in out.read_text().splitlines()[:8] if line.startswith("#")]
    assert any("CC-BY-SA 2.0" in line for line in header)
    assert any("balzer82/Kalman" in line for line in header)


def test_cli_show_json_and_plot(tmp_path, capsys):
    import json

    assert main(["manoeuvre", "show", "double-lane-change", "--json",
                 "--plot", str(tmp_path / "p.png")]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [s["name"] for s in data["sections"]][:2] == ["Entry lane", "Lane change"]
    assert (tmp_path / "p.png").stat().st_size > 10_000


def test_check_reports_a_failing_motion(tmp_path, capsys):
    motion = load_manoeuvre("roundabout")
    broken = replace(motion, speed=motion.speed * 1.1)
    from mca_runtime.manoeuvres.drive_csv import export_csv

    export_csv(broken, tmp_path / "broken.csv")
    assert main(["manoeuvre", "check", str(tmp_path / "broken.csv")]) == 1
    assert "FAIL path speed" in capsys.readouterr().out
