import pytest

from study.protocol.exclusion import ExclusionRules, Override, decide_inclusion

CH6 = ExclusionRules("alpha", alpha_min=0.7, alpha_borderline=(0.65, 0.7),
                     interitem_r_range=(0.15, 0.5))
CH7 = ExclusionRules("interitem_r", interitem_r_critical=0.15, interitem_r_inspect=(0.15, 0.2))
CH8 = ExclusionRules("pearson_r", pearson_r_critical=0.2)


@pytest.mark.parametrize(("alpha", "r", "included"), [
    (0.77, None, True),       # above 0.7
    (0.68, 0.33, True),       # ch. 6.6.1: ID2, borderline alpha rescued by r
    (0.66, 0.19, True),       # ID4
    (0.70, 0.23, True),       # exactly 0.7 is not "bigger than 0.7": borderline
    (0.68, 0.12, False),
    (0.68, 0.55, False),
    (0.40, None, False),      # the four with alpha 0.1-0.5
    (0.65, 0.3, True),        # the closed ranges: alpha 0.65 is borderline,
    (0.6499, 0.3, False),     # just below it is not,
    (0.67, 0.15, True),       # and r at either end of [0.15, 0.5] rescues
    (0.67, 0.5, True),
])
def test_chapter6_alpha_rule(alpha, r, included):
    decision = decide_inclusion(CH6, "P", alpha=alpha, interitem_r=r)
    assert decision.included is included
    assert f"alpha {alpha:.3f}" in decision.reason


def test_chapter7_inspection_band_and_chapter8_critical_value():
    assert not decide_inclusion(CH7, "ID14", interitem_r=0.1).included
    flagged = decide_inclusion(CH7, "ID5", interitem_r=0.17)
    assert flagged.included and flagged.needs_inspection and "inspection band" in flagged.reason
    assert not decide_inclusion(CH7, "P", interitem_r=0.31).needs_inspection
    # the edges: 0.15 is not below the critical value and opens the half-open band [0.15, 0.2)
    at_critical = decide_inclusion(CH7, "P", interitem_r=0.15)
    assert at_critical.included and at_critical.needs_inspection
    at_band_end = decide_inclusion(CH7, "P", interitem_r=0.2)
    assert at_band_end.included and not at_band_end.needs_inspection
    assert not decide_inclusion(CH7, "P", interitem_r=0.1499).included
    assert not decide_inclusion(CH8, "ID6", pearson_r=0.19).included
    assert decide_inclusion(CH8, "P", pearson_r=0.2).included


def test_overrides_take_precedence_and_missing_values_are_errors():
    rules = ExclusionRules("interitem_r", interitem_r_critical=0.15,
                           overrides=(Override("ID15", False, "visual inspection: flat"),))
    decision = decide_inclusion(rules, "ID15", interitem_r=0.9)
    assert not decision.included and decision.reason == "manual: excluded: visual inspection: flat"
    with pytest.raises(ValueError, match="expected a finite interitem_r, found None"):
        decide_inclusion(CH6, "P", alpha=0.67)
    with pytest.raises(ValueError, match="expected a finite pearson_r, found nan"):
        decide_inclusion(CH8, "P", pearson_r=float("nan"))
