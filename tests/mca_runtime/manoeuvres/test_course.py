import math
import textwrap

import numpy as np
import pytest

from mca_runtime.exceptions import ManoeuvreError
from mca_runtime.manoeuvres.course import (
    Course,
    Curve,
    LaneChange,
    SpeedTarget,
    Stop,
    Straight,
    VerticalCurve,
)
from mca_runtime.manoeuvres.course_file import load_course
from mca_runtime.manoeuvres.geometry import centreline, course_layout

HEADER = 'rated_sections = ["A", "B"]\n'
SPEED = '[[section]]\nkind = "speed"\nspeed_kmh = 50\n'
STRAIGHT_A = '[[section]]\nkind = "straight"\nrated = "A"\nlength_m = 100\n'
STRAIGHT_B = '[[section]]\nkind = "straight"\nrated = "B"\nlength_m = 100\n'
VALID = HEADER + SPEED + STRAIGHT_A + STRAIGHT_B


def write(tmp_path, text, name="course.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_valid_file_loads_with_si_units(tmp_path):
    text = VALID + ('[[section]]\nkind = "curve"\nradius_m = 40\nangle_deg = 90\n'
                    'direction = "right"\ntransition_m = 10\n'
                    '[[section]]\nkind = "stop"\ndwell_s = 2\n')
    course = load_course(write(tmp_path, text))
    assert course.name == "course"
    assert course.rated_sections == ("A", "B")
    speed, a, b, curve, stop = course.sections
    assert speed == SpeedTarget(speed=50 / 3.6)
    assert (a.rated, b.rated, curve.rated) == (1, 2, 0)
    assert curve.angle == pytest.approx(-math.pi / 2) and curve.transition == 10
    assert curve.length == pytest.approx(40 * math.pi / 2 + 10)
    assert stop == Stop(2.0)


BROKEN = {
    "toml syntax": ("length_m = = 3\n", r"course\.toml: invalid TOML"),
    "unknown kind": (HEADER + SPEED + '[[section]]\nkind = "spiral"\n',
                     r"course\.toml: \[\[section\]\] 2 key 'kind': expected one of"),
    "missing key": (HEADER + SPEED + '[[section]]\nkind = "curve"\nangle_deg = 20\n'
                    'direction = "left"\n',
                    r"\[\[section\]\] 2 \(curve\): missing key 'radius_m'"),
    "misspelt key": (HEADER + SPEED + '[[section]]\nkind = "straight"\nlength = 10\n',
                     r"\[\[section\]\] 2 \(straight\): missing key 'length_m'"),
    "unknown key": (HEADER + SPEED + '[[section]]\nkind = "straight"\nlength_m = 10\n'
                    'radius = 3\n', r"\(straight\): unknown key 'radius'"),
    "negative length": (HEADER + SPEED + '[[section]]\nkind = "straight"\nlength_m = -5\n',
                        r"\(straight\) key 'length_m': expected a number > 0, found -5"),
    "text for number": (HEADER + '[[section]]\nkind = "speed"\nspeed_kmh = "fast"\n',
                        r"\(speed\) key 'speed_kmh': expected a number, found 'fast'"),
    "bad direction": (HEADER + SPEED + '[[section]]\nkind = "curve"\nradius_m = 30\n'
                      'angle_deg = 20\ndirection = "up"\n',
                      r"\(curve\) key 'direction': expected one of 'left', 'right', found 'up'"),
    "unknown rated name": (HEADER + SPEED + '[[section]]\nkind = "straight"\nlength_m = 9\n'
                           'rated = "C"\n', r"\(straight\) key 'rated': expected a name from"),
    "unused rated name": (HEADER + SPEED + STRAIGHT_A,
                          r"course\.toml: rated section 'B' is listed but no section"),
    "rated not contiguous": (VALID + STRAIGHT_A, r"rated section 'A' must cover one contiguous"),
    "no speed target": (HEADER + STRAIGHT_A + STRAIGHT_B,
                        r"\[\[section\]\] 1: expected a 'speed' target before"),
    "no geometry": (SPEED, r"expected at least one geometric section"),
    "transition too long": (HEADER + SPEED + STRAIGHT_A + STRAIGHT_B + '[[section]]\n'
                            'kind = "curve"\nradius_m = 10\nangle_deg = 30\ndirection = "left"\n'
                            'transition_m = 20\n',
                            r"\[\[section\]\] 4 \(curve\) key 'transition_m': expected <= radius"),
    "roundabout exit too close": (HEADER + SPEED + STRAIGHT_A + STRAIGHT_B + '[[section]]\n'
                                  'kind = "roundabout"\nradius_m = 15\nexit_angle_deg = 60\n',
                                  r"\(roundabout\) key 'exit_angle_deg': expected > 90"),
    "crest too long": (HEADER + SPEED + STRAIGHT_A + STRAIGHT_B + '[[section]]\nkind = "crest"\n'
                       'length_m = 300\nradius_m = 100\n',
                       r"\(crest\) key 'length_m': expected < 2 × radius_m"),
    "zero lane offset": (HEADER + SPEED + STRAIGHT_A + STRAIGHT_B + '[[section]]\n'
                         'kind = "lane_change"\nlength_m = 30\noffset_m = 0\n',
                         r"\(lane_change\) key 'offset_m': expected a non-zero number"),
    "duplicate name": (HEADER + SPEED + '[[section]]\nkind = "straight"\nname = "x"\n'
                       'length_m = 5\nrated = "A"\n[[section]]\nkind = "straight"\nname = "x"\n'
                       'length_m = 5\nrated = "B"\n',
                       r"\[\[section\]\] 3 \(straight\) key 'name': expected a name unique"),
    "bad driver value": (VALID + '[driver]\naccel_mps2 = 0\n',
                         r"course\.toml: \[driver\] key 'accel_mps2': expected a number > 0"),
    "unknown top key": ('speed = 3\n' + VALID, r"course\.toml: unknown key 'speed'"),
    "table in wrong place": ('[driver]\n' + VALID, r"\[driver\]: unknown key 'rated_sections'"),
    "recorded drive": ('[recorded]\nfile = "x.csv"\n', r"is a recorded drive, not a course"),
}


@pytest.mark.parametrize("case", list(BROKEN))
def test_broken_course_files_give_one_clear_line(tmp_path, case):
    text, message = BROKEN[case]
    path = write(tmp_path, text)
    with pytest.raises(ManoeuvreError, match=message) as error:
        load_course(path)
    assert "\n" not in str(error.value)
    assert str(path) in str(error.value)


def test_missing_course_file_and_unknown_name(tmp_path):
    with pytest.raises(ManoeuvreError, match=r"nope\.toml: no such course file"):
        load_course(tmp_path / "nope.toml")
    with pytest.raises(ManoeuvreError, match=r"unknown manoeuvre 'nope' \(shipped: .*thesis-urban"):
        load_course("nope")


def test_derived_course_relabels_the_base_geometry(tmp_path):
    write(tmp_path, HEADER + SPEED + STRAIGHT_A.replace('rated', 'name = "first"\nrated')
          + STRAIGHT_B.replace('rated', 'name = "second"\nrated'), "base.toml")
    derived = write(tmp_path, 'base = "base.toml"\nrated_sections = ["only"]\n'
                    '[relabel]\n"second" = "only"\n', "derived.toml")
    course = load_course(derived)
    base = load_course(tmp_path / "base.toml")
    assert [s.rated for s in course.geometric_sections] == [0, 1]
    assert course.geometry_name == "base" and course.name == "derived"
    assert [s.length for s in course.geometric_sections] == [s.length for s in
                                                            base.geometric_sections]


def test_derived_course_errors_name_the_key(tmp_path):
    write(tmp_path, VALID, "base.toml")
    unknown = write(tmp_path, 'base = "base.toml"\nrated_sections = ["x"]\n[relabel]\n'
                    '"missing" = "x"\n', "derived.toml")
    with pytest.raises(ManoeuvreError, match=r"derived\.toml: \[relabel\] key 'missing'"):
        load_course(unknown)
    cycle = write(tmp_path, 'base = "cycle.toml"\n', "cycle.toml")
    with pytest.raises(ManoeuvreError, match=r"cycle\.toml: key 'base': derived courses form"):
        load_course(cycle)


def straight_course(*sections, rated=()):
    return Course("test", (SpeedTarget(10.0), *sections), rated_sections=rated)


def test_curve_turns_by_its_angle_with_continuous_curvature():
    curve = Curve(radius=50.0, angle=math.radians(120), transition=20.0)
    path = centreline(straight_course(Straight(30.0), curve, Straight(30.0)))
    assert path.heading[-1] == pytest.approx(math.radians(120), abs=1e-9)
    assert np.max(np.abs(np.diff(path.curvature))) < 0.1 / 50  # ramps, no step
    inside = (path.length > 30 + 20 + 1) & (path.length < 30 + curve.length - 21)
    np.testing.assert_allclose(path.curvature[inside], 1 / 50)


def test_circular_arc_positions_lie_on_the_circle():
    path = centreline(straight_course(Curve(radius=40.0, angle=math.pi, transition=0.0)))
    centre = np.array([0.0, 40.0])
    radius = np.linalg.norm(path.position[:, :2] - centre, axis=1)
    np.testing.assert_allclose(radius, 40.0, atol=1e-4)
    np.testing.assert_allclose(path.position[-1, :2], [0.0, 80.0], atol=1e-4)


def test_lane_change_moves_sideways_by_its_offset_over_its_length():
    change = LaneChange(length=30.0, offset=3.5)
    path = centreline(straight_course(Straight(10.0), change, Straight(10.0)))
    np.testing.assert_allclose(path.position[-1, :2], [50.0, 3.5], atol=1e-3)
    assert path.heading[-1] == pytest.approx(0.0, abs=1e-9)
    assert np.max(path.heading) == pytest.approx(change.peak_heading, rel=1e-4)


@pytest.mark.parametrize("crest", [True, False])
def test_vertical_curve_height_and_peak_curvature(crest):
    hill = VerticalCurve(length=100.0, radius=120.0, crest=crest)
    path = centreline(straight_course(Straight(20.0), hill, Straight(20.0)))
    sign = 1 if crest else -1
    middle = np.argmin(np.abs(path.length - 70.0))
    # height L²/(4π²R) at the middle, back to 0 at the end (small-angle: z ≈ ∫γ ds)
    assert path.position[middle, 2] == pytest.approx(sign * 100**2 / (4 * np.pi**2 * 120),
                                                     rel=2e-3)
    assert path.position[-1, 2] == pytest.approx(0.0, abs=1e-6)
    assert path.vertical_curvature[middle] == pytest.approx(-sign / 120, rel=1e-6)
    assert path.grade[-1] == pytest.approx(0.0, abs=1e-12)


def test_roundabout_heading_change_is_exit_angle_minus_180(tmp_path):
    text = (HEADER + SPEED + STRAIGHT_A + STRAIGHT_B + '[[section]]\nkind = "roundabout"\n'
            'radius_m = 15\nexit_angle_deg = 105\ndeflection_deg = 60\n')
    course = load_course(write(tmp_path, text))
    entry, circulate, leave = course.geometric_sections[2:]
    assert (entry.angle < 0, circulate.angle > 0, leave.angle < 0) == (True, True, True)
    assert math.degrees(circulate.angle) == pytest.approx(105 - 180 + 120)
    assert math.degrees(centreline(course).heading[-1]) == pytest.approx(-75.0, abs=1e-6)


def test_layout_places_targets_stops_and_sections_by_station():
    course = Course("test", (Stop(2.0), SpeedTarget(10.0), Straight(50.0, rated=1),
                             Stop(3.0), SpeedTarget(5.0), Straight(20.0, rated=2), Stop(1.0)),
                    rated_sections=("a", "b"))
    layout = course_layout(course)
    assert layout.length == 70.0
    assert layout.stops == ((0.0, 2.0), (50.0, 3.0), (70.0, 1.0))
    assert [s for s, _ in layout.targets] == [0.0, 50.0]
    np.testing.assert_array_equal(layout.section_at(np.array([0.0, 49.9, 50.0, 70.0])),
                                  [1, 1, 2, 2])


def test_shipped_courses_load():
    for name in ("thesis-urban", "thesis-urban-7", "training", "double-lane-change",
                 "roundabout"):
        course = load_course(name)
        assert course.geometric_sections
    urban, urban7 = load_course("thesis-urban"), load_course("thesis-urban-7")
    assert len(urban.rated_sections) == 10 and len(urban7.rated_sections) == 7
    assert urban7.geometry_name == "thesis-urban"
    assert [s.length for s in urban.geometric_sections] == [
        s.length for s in urban7.geometric_sections]
