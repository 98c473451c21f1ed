"""The protocol checker's value readers at the edges of their ranges."""

from pathlib import Path

import pytest

from study.exceptions import ProtocolError
from study.protocol._checks import Checker

TEXT = "[break]\nevery = 0\n"


def _checker():
    return Checker(Path("p.toml"), TEXT)


def test_integers_and_numbers_at_their_bounds_are_accepted():
    check = _checker()
    assert check.integer({"n": 1}, ("n",), minimum=1, maximum=99) == 1
    assert check.integer({"n": 99}, ("n",), minimum=1, maximum=99) == 99
    assert check.number({"x": 0.0}, ("x",), minimum=0.0) == 0.0
    assert check.number_pair({"r": [0.15, 0.15]}, ("r",), required=True) == (0.15, 0.15)
    assert check.int_list({"s": [1, 2]}, ("s",), minimum=1) == (1, 2)
    assert check.issues == []
    check.raise_if_any()


def test_one_past_a_bound_is_an_issue_naming_the_key_and_line():
    check = _checker()
    assert check.integer({"every": 0}, ("break", "every"), minimum=1) is None
    assert check.integer({"n": 100}, ("n",), minimum=1, maximum=99) is None
    assert check.number({"x": -1e-9}, ("x",), minimum=0.0) is None
    assert check.number_pair({"r": [0.2, 0.15]}, ("r",), required=True) is None
    assert check.int_list({"s": [0, 2]}, ("s",), minimum=1) is None
    assert check.issues[0] == "p.toml:2: break.every: expected an integer ≥ 1, found 0"
    assert check.issues[1].endswith("n: expected an integer ≥ 1 and ≤ 99, found 100")
    assert len(check.issues) == 5
    with pytest.raises(ProtocolError, match=r"break\.every: expected an integer"):
        check.raise_if_any()
