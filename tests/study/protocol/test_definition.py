import re

import pytest

import protocols
from study.exceptions import ProtocolError
from study.protocol._toml_lines import key_line
from study.protocol.definition import Block, TrainingPhase, load_protocol, resolve_protocol
from study.protocol.plan import build_plan
from tests import REPO
from tests.study.study_helpers import BASE_PROTOCOL, manoeuvre_exists


def line_of(text: str, fragment: str, occurrence: int = 0) -> int:
    """1-based line of the occurrence-th appearance of fragment (independent of the loader)."""
    start = -1
    for _ in range(occurrence + 1):
        start = text.index(fragment, start + 1)
    return text.count("\n", 0, start) + 1


def test_base_protocol_loads(write_protocol):
    protocol = load_protocol(write_protocol(), manoeuvre_exists=manoeuvre_exists)
    assert [c.name for c in protocol.conditions] == ["FILT", "BM", "MPC"]
    assert protocol.condition("BM").motion_file == "motion/bm.mcap"
    assert dict(protocol.condition("FILT").params) == {"k_x": 0.2}
    training, main, drive = protocol.phases
    assert isinstance(training, TrainingPhase)
    assert (training.repetitions, training.max_extra) == (2, 1)
    assert isinstance(main, Block) and main.breaks.duration_s == 120 and main.breaks.every == 1
    assert drive.sections == (1, 2, 3) and drive.loop == "closed"
    assert protocol.section_groups["g1"] == (1, 3)
    assert protocol.policy.max_attempts == 3 and protocol.policy.interrupted == "repeat"


# (replace this, with this, key path, expected text, found text); the line is the line of the
# replacement in the mutated file (or of the line given by `at`).
CATALOGUE = [
    ('value = 11', 'value = "11"', "seed.value", "an integer", '"11"', None),
    ('raw_max = 1023', 'raw_max = -5', "knob.raw_max", "a value greater than raw_min = 0",
     "-5", None),
    ('mca = "mpc"', 'mca = "lqr"', "conditions[2].mca", 'one of "filt", "mpc", "opt"', '"lqr"',
     None),
    ('code = "Q"', 'code = "A"', "conditions[1].code", "a blinded code not used before", '"A"',
     ('code = "A"', 1)),
    ('code = "Q"', 'code = "B2"', "conditions[1].code",
     "a blinded code that does not begin with the first letter of the condition's name or MCA "
     "kind (BM, external: it would hint at the condition)", '"B2"', None),
    ('code = "C"', 'code = "M"', "conditions[2].code",
     "a blinded code that does not begin with the first letter", '"M"', None),
    ('code = "C"', 'code = "FILT"', "conditions[2].code",
     "a blinded code that is not a condition name", '"FILT"', None),
    ('motion_file = "motion/bm.mcap"\n', '', "conditions[1].motion_file", "a value",
     "nothing (key missing)", ("[[conditions]]", 1)),
    ('motion_file = "motion/bm.mcap"', 'motion_file = "../elsewhere/bm.mcap"',
     "conditions[1].motion_file", "a path relative to the study folder, inside it",
     '"../elsewhere/bm.mcap"', None),
    ('params = { k_x = 0.2 }', 'params = { k_x = 0.2 }\nmotion_file = "x.mcap"',
     "conditions[0].motion_file", "no motion_file unless mca = 'external'", '"x.mcap"',
     ('motion_file = "x.mcap"', 0)),
    ('manoeuvre = "course-a"', 'manoeuvre = "nowhere"', "phases[1].manoeuvre",
     "a shipped manoeuvre (protocols/manoeuvres/nowhere.toml or .csv)", '"nowhere"', None),
    ('manoeuvre = "course-b@3"', 'manoeuvre = "course-b@x"', "phases[2].manoeuvre",
     "a manoeuvre NAME or driver variant NAME@K", '"course-b@x"', None),
    ('ratings = ["SPR", "PR"]', 'ratings = ["CR", "SPR"]', "phases[2].ratings",
     "no CR in a closed-loop phase", '["CR", "SPR"]', None),
    ('ratings = ["SPR", "PR"]', 'ratings = ["PR"]', "phases[2].sections",
     "no sections unless ratings include 'SPR'", "[1, 2, 3]", ("sections = [1, 2, 3]", 0)),
    ('ratings = ["CR", "PR"]', 'ratings = ["CR", "PR", "SPR"]', "phases[1].sections",
     "the section ids rated by SPR", "nothing (key missing)", ("[[phases]]", 1)),
    ('ratings = ["CR", "PR"]', 'ratings = ["CR", "CR"]', "phases[1].ratings",
     "a non-empty list of distinct values from", '["CR", "CR"]', None),
    ('randomization = "pairwise"', 'randomization = "shuffle"', "phases[2].randomization",
     'one of "full", "within_repetition", "pairwise", "williams"', '"shuffle"', None),
    ('conditions = ["FILT", "MPC"]', 'conditions = ["FILT", "MPC", "BM"]', "phases[2].conditions",
     "exactly 2 conditions for randomization 'pairwise'", '["FILT", "MPC", "BM"]', None),
    ('conditions = ["FILT", "MPC"]', 'conditions = ["FILT", "BM"]', "phases[2].loop",
     "'open' for condition BM (mca = 'external' needs the whole manoeuvre in advance)",
     '"closed"', ('loop = "closed"', 0)),
    ('every = 1', 'every = 0', "phases[1].breaks.every", "an integer ≥ 1 and ≤ 1000", "0",
     None),
    ('duration_s = 120', 'duration_s = "2 min"', "phases[1].breaks.duration_s",
     "a finite number", '"2 min"', None),
    ('max_extra = 1', 'max_extra = 1\nmax_extras = 2', "phases[0].max_extras",
     "one of the keys kind, name, manoeuvre", '"max_extras"', ("max_extras = 2", 0)),
    ('condition = "FILT"', 'condition = "NOPE"', "phases[0].condition",
     'one of "FILT", "BM", "MPC"', '"NOPE"', None),
    ('condition = "FILT"', 'condition = "BM"', "phases[1].manoeuvre",
     "manoeuvre 'training-x' (external condition BM has one motion_file, computed for "
     "phases[0])", '"course-a"', ('manoeuvre = "course-a"', 0)),
    ('kind = "block"', 'kind = "blok"', "phases[1].kind", 'one of "training", "block"',
     '"blok"', None),
    ('name = "drive"', 'name = "main"', "phases[2].name", "a phase name not used before",
     '"main"', ('name = "main"', 1)),
    ('repetitions = 2\nloop = "closed"', 'repetitions = 0\nloop = "closed"',
     "phases[2].repetitions", "an integer ≥ 1 and ≤ 100", "0", None),
    ('sections = [1, 2, 3]', 'sections = [1, 1, 0]', "phases[2].sections",
     "a non-empty list of distinct integers ≥ 1", "[1, 1, 0]", None),
    ('measure = "alpha"', 'measure = "pearson_r"', "exclusion.pearson_r_critical", "a value",
     "nothing (key missing)", ("[exclusion]", 0)),
    ('measure = "alpha"', 'measure = "pearson_r"', "exclusion.alpha_min",
     'no alpha_min with measure = "pearson_r"', "0.7", ("alpha_min = 0.7", 0)),
    ('alpha_borderline = [0.65, 0.7]', 'alpha_borderline = [0.7, 0.65]',
     "exclusion.alpha_borderline", "[low, high] with two numbers, low ≤ high", "[0.7, 0.65]",
     None),
    ('alpha_borderline = [0.65, 0.7]', 'alpha_borderline = [0.65, 0.8]',
     "exclusion.alpha_borderline", "a range ending at or below alpha_min = 0.7", "[0.65, 0.8]",
     None),
    ('interitem_r_range = [0.15, 0.5]',
     'interitem_r_range = [0.15, 0.5]\noverrides = [{ participant = "P1", include = "yes", '
     'reason = "x" }]', "exclusion.overrides[0].include", "true or false", '"yes"',
     ("overrides = [", 0)),
    ('g1 = [1, 3]', 'g1 = []', "section_groups.g1", "a non-empty list of distinct integers ≥ 1",
     "[]", None),
    ('policy = "fixed"', 'policy = "sometimes"', "seed.policy", 'one of "fixed", "random"',
     '"sometimes"', None),
    ('[section_groups]', '[policy]\ninterrupted = "retry"\n\n[section_groups]',
     "policy.interrupted", 'one of "repeat", "skip"', '"retry"', ('interrupted = "retry"', 0)),
    ('[study]\nid = "unit"', '[study]\nid = "unit test"', "study.id",
     "a name of letters, digits", '"unit test"', ('id = "unit test"', 0)),
]


@pytest.mark.parametrize(("old", "new", "key", "expected", "found", "at"), CATALOGUE,
                         ids=[f"{c[2]}-{i}" for i, c in enumerate(CATALOGUE)])
def test_broken_protocol_names_file_line_key_expected_found(
    write_protocol, old, new, key, expected, found, at
):
    assert old in BASE_PROTOCOL
    text = BASE_PROTOCOL.replace(old, new, 1)
    path = write_protocol(text)
    with pytest.raises(ProtocolError) as caught:
        load_protocol(path, manoeuvre_exists=manoeuvre_exists)
    line = line_of(text, new.splitlines()[0]) if at is None else line_of(text, *at)
    wanted = f"{path}:{line}: {key}: expected {expected}"
    matching = [issue for issue in caught.value.issues if issue.startswith(wanted)]
    assert matching, f"no issue starts with {wanted!r}; got {caught.value.issues}"
    assert matching[0].endswith(f"found {found}")


def test_toml_syntax_error_gives_line_and_column(write_protocol):
    text = BASE_PROTOCOL.replace('title = "unit test study"', 'title = "unit test study')
    path = write_protocol(text)
    with pytest.raises(ProtocolError, match=re.escape(f"{path}:3:") + r"\d+: not valid TOML: "):
        load_protocol(path, manoeuvre_exists=manoeuvre_exists)


def test_every_problem_is_reported_at_once(write_protocol):
    text = BASE_PROTOCOL.replace("value = 11", "value = -1").replace("every = 1", "every = 0")
    with pytest.raises(ProtocolError) as caught:
        load_protocol(write_protocol(text), manoeuvre_exists=manoeuvre_exists)
    assert len(caught.value.issues) == 2
    assert str(caught.value).count("\n") == 1


def test_missing_file_and_non_utf8(tmp_path):
    with pytest.raises(ProtocolError, match="cannot read protocol"):
        load_protocol(tmp_path / "absent.toml")
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(b'[study]\ntitle = "Stra\xdfe"\n')
    with pytest.raises(ProtocolError, match=r"expected UTF-8 text, found byte 0xdf"):
        load_protocol(bad)


def test_manoeuvre_check_is_injected_and_variants_use_the_base_name(write_protocol):
    asked = []
    load_protocol(write_protocol(), manoeuvre_exists=lambda name: asked.append(name) or True)
    assert asked == ["training-x", "course-a", "course-b@3"]
    # None skips the check entirely
    text = BASE_PROTOCOL.replace('"course-a"', '"not-shipped"')
    assert load_protocol(write_protocol(text), manoeuvre_exists=None).phases[1].manoeuvre == \
        "not-shipped"


def test_key_line_locator():
    text = BASE_PROTOCOL
    assert key_line(text, ("seed", "value")) == line_of(text, "value = 11")
    assert key_line(text, ("phases", 2, "sections")) == line_of(text, "sections = [1, 2, 3]")
    assert key_line(text, ("phases", 1, "breaks", "every")) == line_of(text, "every = 1")
    assert key_line(text, ("conditions", 0, "params", "k_x")) == line_of(text, "params = {")
    assert key_line(text, ("phases", 7, "name")) is None  # no such element


def test_resolve_protocol_names_shipped_studies(tmp_path):
    assert resolve_protocol("thesis-ch7") == protocols.data_path("studies", "thesis-ch7.toml")
    with pytest.raises(ProtocolError, match="thesis-ch6, thesis-ch7, thesis-ch8"):
        resolve_protocol("thesis-ch9")


# ---------------------------------------------------------------- the shipped thesis protocols

THESIS_MANOEUVRES = {"training", "thesis-urban", "thesis-urban-7"}


def shipped(name: str):
    asked: list[str] = []

    def exists(manoeuvre: str) -> bool:
        asked.append(manoeuvre)
        return manoeuvre.split("@")[0] in THESIS_MANOEUVRES

    protocol = load_protocol(REPO / "protocols" / "studies" / f"{name}.toml",
                             manoeuvre_exists=exists)
    return protocol, asked


def test_thesis_ch6_design():
    protocol, asked = shipped("thesis-ch6")
    assert set(asked) == {"training", "thesis-urban"}
    assert {c.name: c.mca for c in protocol.conditions} == {"MCA_OPT": "opt", "MCA_BM": "external"}
    (training,) = [p for p in protocol.phases if p.kind == "training"]
    assert (training.repetitions, training.max_extra, training.manoeuvre) == (2, 1, "training")
    (block,) = protocol.blocks
    assert (block.repetitions, block.randomization, block.ratings) == (4, "full", ("CR", "PR"))
    assert block.breaks.duration_s == 120 and block.breaks.every == 1
    assert protocol.exclusion.measure == "alpha" and protocol.exclusion.alpha_min == 0.7
    plan = build_plan(protocol, study_seed=6, participant="P01", participant_index=0)
    trials = [t for t in plan.trials if t.kind == "trial"]
    assert len(trials) == 8
    assert sorted(t.condition for t in trials) == ["MCA_BM"] * 4 + ["MCA_OPT"] * 4
    assert [t.reserve for t in plan.trials if t.kind == "training"] == [False, False, True]


def test_thesis_ch7_design():
    protocol, _ = shipped("thesis-ch7")
    assert {c.name: c.mca for c in protocol.conditions} == {
        "MCA_BM": "external", "MCA_MPC": "mpc", "MCA_OFF": "off"}
    assert protocol.condition("MCA_MPC").params["horizons"] == (150, 10, 30)
    (block,) = protocol.blocks
    assert (block.repetitions, block.randomization, block.ratings) == (3, "full", ("CR", "PR"))
    assert protocol.section_groups == {"long_acc": (1, 5, 10), "lat_yaw": (3, 6, 7, 8)}
    rules = protocol.exclusion
    assert (rules.measure, rules.interitem_r_critical, rules.interitem_r_inspect) == (
        "interitem_r", 0.15, (0.15, 0.2))
    plan = build_plan(protocol, study_seed=7, participant="P01", participant_index=0)
    trials = [t for t in plan.trials if t.kind == "trial"]
    assert len(trials) == 9
    for name in ("MCA_BM", "MCA_MPC", "MCA_OFF"):
        assert sorted(t.repetition for t in trials if t.condition == name) == [1, 2, 3]
    assert all(t.break_after_s == 120 for t in trials[:-1]) and trials[-1].break_after_s == 0


def test_thesis_ch8_design():
    protocol, asked = shipped("thesis-ch8")
    assert set(asked) == {"training", "thesis-urban-7@5", "thesis-urban-7"}
    scalings = {c.name: (c.params["k_x"], c.params["k_y"], c.params["k_psi"])
                for c in protocol.conditions}
    assert scalings == {"MCA_FILT-open": (0.2, 0.3, 0.3), "MCA_HYB-open": (0.2, 0.6, 0.6),
                        "MCA_FILT-closed": (0.2, 0.2, 0.2), "MCA_HYB-closed": (0.2, 0.4, 0.4)}
    assert 5 not in protocol.condition("MCA_HYB-open").params["reference_drivers"]
    open_loop, closed_loop = protocol.blocks
    assert (open_loop.loop, open_loop.manoeuvre, open_loop.ratings) == (
        "open", "thesis-urban-7@5", ("CR", "PR"))
    assert (closed_loop.loop, closed_loop.ratings, closed_loop.sections) == (
        "closed", ("SPR", "PR"), (1, 2, 3, 4, 5, 6, 7))
    assert open_loop.randomization == closed_loop.randomization == "pairwise"
    assert protocol.exclusion.pearson_r_critical == 0.2
    plan = build_plan(protocol, study_seed=8, participant="P01", participant_index=0)
    opened = [t for t in plan.trials if t.phase == "open-loop"]
    closed = [t for t in plan.trials if t.phase == "closed-loop"]
    assert len(opened) == len(closed) == 4
    for block in (opened, closed):
        for pair in (block[:2], block[2:]):
            assert {t.condition.split("-")[0] for t in pair} == {"MCA_FILT", "MCA_HYB"}
    # a break after the four open-loop ratings, after each closed-loop drive but the last
    assert [t.break_after_s for t in opened] == [0, 0, 0, 120]
    assert [t.break_after_s for t in closed] == [120, 120, 120, 0]


def test_documented_example_is_a_valid_protocol(tmp_path):
    doc = (REPO / "docs" / "protocol-format.md").read_text(encoding="utf-8")
    example = re.search(r"## Annotated example\s+```toml\n(.*?)```", doc, re.S).group(1)
    path = tmp_path / "example.toml"
    path.write_text(example, encoding="utf-8")
    protocol = load_protocol(path, manoeuvre_exists=lambda name: True)
    assert [p.name for p in protocol.phases] == ["training", "main", "drive"]
    assert protocol.exclusion.overrides[0].participant == "P04"
