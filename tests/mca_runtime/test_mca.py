import numpy as np
import pytest

from mca_runtime.exceptions import McaRuntimeError
from mca_runtime.mca import MCA_FACTORIES, McaEvent, McaStep, make_mca, run_streaming
from mca_runtime.motion import SimCommand, VehicleMotion


class _EchoMca:
    """Commands tripod x = vehicle speed; raises an event when the section changes."""

    kind = "echo"

    def reset(self):
        self.last_section = None

    def step(self, sample):
        pos = np.zeros(9)
        pos[0] = sample.speed
        events = ()
        if sample.section != self.last_section:
            events = (McaEvent(sample.t, "section_enter", {"section": sample.section}),)
        self.last_section = sample.section
        return McaStep(SimCommand(sample.t, pos, np.zeros(9), np.zeros(9)), {"n": 1}, events)


def test_run_streaming_collects_commands_diagnostics_and_events():
    n = 6
    vehicle = VehicleMotion(
        t=np.arange(n) * 0.01, f=np.tile([0, 0, 9.81], (n, 1)), omega=np.zeros((n, 3)),
        p=np.zeros((n, 3)), heading=np.zeros(n), speed=np.arange(n, dtype=float),
        s=np.arange(n, dtype=float), section=[1, 1, 1, 2, 2, 2], section_names=("a", "b"),
    )
    run = run_streaming(_EchoMca(), vehicle)
    np.testing.assert_array_equal(run.motion.pos[:, 0], vehicle.speed)
    assert [e.detail["section"] for e in run.events] == [1, 2]
    assert len(run.diagnostics) == n


def test_unknown_kind_lists_known():
    with pytest.raises(McaRuntimeError, match="unknown MCA kind 'nope'; known kinds: ") as error:
        make_mca("nope", definition=None)
    listed = str(error.value).split("known kinds: ")[1].split(", ")
    assert set(listed) == set(MCA_FACTORIES) and {"filt", "mpc", "off", "hyb"} <= set(listed)
