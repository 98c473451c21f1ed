"""Open-loop motions: parameters, computed once per study, external files, workspace check."""

from __future__ import annotations

import threading

import numpy as np
import pytest

import study.session.motions as motion_prep
from mca_runtime.filter.config import load_filter_config
from mca_runtime.hybrid.mca import parse_hybrid_params
from mca_runtime.mca import MCA_FACTORIES, make_mca, run_streaming
from mca_runtime.mpc.config import mpc_config
from mca_runtime.offline.mca import parse_offline_params
from mca_runtime.simulator.actuators import actuator_states
from mca_runtime.simulator.definition import load_simulator
from mca_runtime.simulator.kinematics import cues
from mca_runtime.simulator.workspace import check_workspace
from ratings.recording.metadata import TrialMetadata
from ratings.recording.reader import read_recording
from ratings.recording.run_recording import record_run
from study.exceptions import MotionPreparationError
from study.protocol.definition import Condition, load_protocol, resolve_protocol
from study.session.motions import cache_path, mca_params, prepare_motion
from tests.study.session_helpers import short_manoeuvre

SIM = load_simulator("dim")
FILT = Condition("FILT", "F", "filt", {"k_x": 0.2, "k_y": 0.3})
CONFIG = {"filt": load_filter_config, "mpc": lambda p: mpc_config("mpc", p),
          "opt": lambda p: mpc_config("opt", p), "off": parse_offline_params,
          "hyb": parse_hybrid_params}


def test_protocol_params_become_mca_parameter_strings():
    params = {"k_x": 0.2, "horizons": (150, 10, 30), "reference_limits": True,
              "prepositioning": {"mode": "speed", "rear_m": 0.1}}
    assert mca_params(params) == {"k_x": "0.2", "horizons": "150,10,30",
                                  "reference_limits": "true", "prepositioning.mode": "speed",
                                  "prepositioning.rear_m": "0.1"}


@pytest.mark.parametrize("name", ["thesis-ch6", "thesis-ch7", "thesis-ch8"])
def test_the_shipped_protocols_give_their_mcas_valid_parameters(name):
    protocol = load_protocol(resolve_protocol(name))
    checked = 0
    for condition in protocol.conditions:
        if condition.mca in CONFIG:
            CONFIG[condition.mca](mca_params(condition.params))   # raises McaConfigError
            checked += 1
        else:
            assert condition.mca == "external" or condition.mca not in MCA_FACTORIES
    assert checked >= 1


def test_a_computed_motion_is_cached_once_and_replayed_identically(tmp_path, monkeypatch):
    calls = []
    original = motion_prep.make_mca
    monkeypatch.setattr(motion_prep, "make_mca",
                        lambda *a, **k: calls.append(a[0]) or original(*a, **k))
    vehicle = short_manoeuvre("training")
    results = []

    def prepare():
        results.append(prepare_motion(tmp_path, "s", FILT, "training", vehicle, SIM))

    threads = [threading.Thread(target=prepare) for _ in range(3)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert calls == ["filt"]                                   # computed once, under the lock
    first = results[0]
    assert first.source == cache_path(tmp_path, FILT, "training")
    for other in results[1:]:
        assert np.array_equal(other.sim.pos, first.sim.pos) and other.sha256 == first.sha256
    reference = run_streaming(original("filt", SIM, mca_params(FILT.params), vehicle), vehicle)
    assert np.array_equal(first.sim.pos, reference.motion.pos)   # exact JSON round trip
    assert np.allclose(first.cue_f, cues(SIM, reference.motion).f)
    assert read_recording(first.source).clean
    assert not list(first.source.parent.glob(".*.tmp-*"))

    changed = Condition("FILT", "F", "filt", {"k_x": 0.3})
    with pytest.raises(MotionPreparationError, match=r"mca_params: expected .* delete the file"):
        prepare_motion(tmp_path, "s", changed, "training", vehicle, SIM)


def _external(tmp_path, vehicle, *, scale=1.0, samples=None):
    run = run_streaming(make_mca("filt", SIM, {"k_x": "0.2"}), vehicle)
    motion = run.motion
    if scale != 1.0:
        motion = type(motion)(motion.t, motion.pos * scale, motion.vel * scale,
                              motion.acc * scale)
    path = tmp_path / "motion" / "BM.mcap"
    path.parent.mkdir(exist_ok=True)
    if path.exists():
        path.unlink()
    n = samples or vehicle.n
    part = type(vehicle)(vehicle.t[:n], vehicle.f[:n], vehicle.omega[:n], vehicle.p[:n],
                         vehicle.heading[:n], vehicle.speed[:n], vehicle.s[:n],
                         vehicle.section[:n], vehicle.name, vehicle.section_names)
    cut = type(motion)(motion.t[:n], motion.pos[:n], motion.vel[:n], motion.acc[:n])
    states = actuator_states(SIM, cut.pos, cut.vel, cut.acc)
    check = check_workspace(SIM, cut.pos, cut.vel, cut.acc, states=states)
    record_run(path, TrialMetadata(), part, cut, cues(SIM, cut), states, check.in_limits)
    return Condition("BM", "B", "external", motion_file="motion/BM.mcap"), motion


def test_an_external_motion_file_is_replayed_and_checked_against_the_manoeuvre(tmp_path):
    vehicle = short_manoeuvre("training")
    missing = Condition("BM", "B", "external", motion_file="motion/BM.mcap")
    with pytest.raises(MotionPreparationError, match="expected a recording with /sim/command"):
        prepare_motion(tmp_path, "s", missing, "training", vehicle, SIM)
    condition, motion = _external(tmp_path, vehicle)
    prepared = prepare_motion(tmp_path, "s", condition, "training", vehicle, SIM)
    assert np.array_equal(prepared.sim.acc, motion.acc) and prepared.in_limits.all()
    assert not cache_path(tmp_path, condition, "training").exists()   # external: never cached
    _external(tmp_path, vehicle, samples=vehicle.n - 10)
    with pytest.raises(MotionPreparationError, match=f"expected {vehicle.n} commands"):
        prepare_motion(tmp_path, "s", condition, "training", vehicle, SIM)
    _external(tmp_path, vehicle, scale=8.0)
    with pytest.raises(MotionPreparationError, match=r"leaves the workspace.*\(HOLD\)"):
        prepare_motion(tmp_path, "s", condition, "training", vehicle, SIM)
