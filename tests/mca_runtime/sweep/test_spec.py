import pytest

from mca_runtime.exceptions import McaConfigError
from mca_runtime.sweep.spec import load_spec


def _write(tmp_path, text):
    path = tmp_path / "spec.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_a_grid_is_every_combination_with_the_fixed_parameters(tmp_path):
    spec = load_spec(_write(tmp_path, """
mca = "mpc"
drives = ["roundabout"]
[params]
weights = "d3"
[grid]
"Q.f_x" = [0.1, 1.0]
reference_limits = [true, false]
"""))
    assert spec.swept == ("Q.f_x", "reference_limits")
    assert spec.points == (
        {"weights": "d3", "Q.f_x": "0.1", "reference_limits": "yes"},
        {"weights": "d3", "Q.f_x": "0.1", "reference_limits": "no"},
        {"weights": "d3", "Q.f_x": "1.0", "reference_limits": "yes"},
        {"weights": "d3", "Q.f_x": "1.0", "reference_limits": "no"},
    )


def test_random_draws_are_seeded_and_within_their_ranges(tmp_path):
    text = """
mca = "filt"
search = "random"
[random]
samples = 20
seed = 3
[random.ranges]
k_x = { low = 0.1, high = 0.5 }
"tilt.rate_max_deg_s" = { low = 1.0, high = 100.0, log = true }
"""
    first, again = load_spec(_write(tmp_path, text)), load_spec(_write(tmp_path, text))
    assert first.points == again.points and len(first.points) == 20
    assert first.drives == ("training", "double-lane-change", "roundabout", "training@1",
                            "roundabout@1")  # the default: the tuning set
    rates = [float(p["tilt.rate_max_deg_s"]) for p in first.points]
    assert all(0.1 <= float(p["k_x"]) <= 0.5 for p in first.points)
    assert all(1.0 <= r <= 100.0 for r in rates) and min(rates) < 10 < max(rates)


@pytest.mark.parametrize(("text", "message"), [
    ('mca = "mpc"\nsearch = "annealing"\n[grid]\nx = [1]', "search: expected one of grid"),
    ('mca = "mpc"\n[grid]\nx = []', r"grid.x: expected a non-empty list"),
    ('mca = "mpc"\ndrives = "nonsense"\n[grid]\nx = [1]', "no set 'nonsense'"),
    ('mca = "mpc"\n[params]\nx = 1\n[grid]\nx = [1]', "x both fixed"),
    ('mca = "mpc"\nsearch = "random"\n[random]\nsamples = 2\n[random.ranges]\n'
     'x = { low = 0, high = 1, log = true }', r"random.ranges.x: expected low < high"),
    ('mca = "mpc"\nwhatever = 1\n[grid]\nx = [1]', "unknown key"),
])
def test_bad_specs_are_named(tmp_path, text, message):
    with pytest.raises(McaConfigError, match=message):
        load_spec(_write(tmp_path, text))


def test_shipped_specs_parse():
    import protocols

    folder = protocols.data_path("mca", "evaluation.toml").parent / "sweeps"
    specs = sorted(folder.glob("*.toml"))
    assert specs
    for path in specs:
        assert load_spec(path).points
