"""MCA parameters of a protocol: flattened for the MCA, and checked at study init (issue 22.8)."""

from __future__ import annotations

import pytest

from study.exceptions import ProtocolError
from study.protocol.mca_params import mca_params
from study.store.folder import Study
from tests.study.study_helpers import BASE_PROTOCOL, manoeuvre_exists

FILT_PARAMS = "params = { k_x = 0.2 }"


def test_tables_arrays_and_booleans_become_mca_parameter_strings():
    assert mca_params({"horizons": [150, 10, 30], "prepositioning": {"mode": "tripod"},
                       "normalise": True, "k_x": 0.25}) == {
        "horizons": "150,10,30", "prepositioning.mode": "tripod", "normalise": "true",
        "k_x": "0.25"}


@pytest.mark.parametrize(("bad", "message"), [
    ("k_xx = 0.2", r"unknown MCA filt parameter 'k_xx'"),
    ("k_x = -5", r"MCA filt parameter 'k_x': expected a number in \[0, 1\], got -5.0"),
    ("k_x = nan", r"MCA filt parameter 'k_x': expected a number in \[0, 1\], got nan"),
])
def test_study_init_refuses_parameters_the_mca_would_refuse(tmp_path, write_protocol, bad,
                                                            message):
    assert FILT_PARAMS in BASE_PROTOCOL
    source = write_protocol(BASE_PROTOCOL.replace(FILT_PARAMS, f"params = {{ {bad} }}"))
    folder = tmp_path / "study"
    with pytest.raises(ProtocolError, match=rf"conditions: FILT: params \(mca filt, simulator "
                                            rf"dim\): {message}"):
        Study.create(source, folder, manoeuvre_exists=manoeuvre_exists)
    assert not folder.exists()


def test_mpc_parameters_are_checked_too(tmp_path, write_protocol):
    text = BASE_PROTOCOL.replace('mca = "mpc"', 'mca = "mpc"\nparams = { horizons = [150, 10] }')
    assert text != BASE_PROTOCOL
    with pytest.raises(ProtocolError, match=r"MPC: params \(mca mpc.*horizons: expected three "
                                            r"integers"):
        Study.create(write_protocol(text), tmp_path / "study", manoeuvre_exists=manoeuvre_exists)
