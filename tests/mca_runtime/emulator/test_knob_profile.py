import pytest

from mca_runtime.emulator.config import EmulatorConfig
from mca_runtime.emulator.knob_profile import load_knob_profile
from mca_runtime.emulator.server import Emulator
from mca_runtime.exceptions import McaConfigError
from mca_runtime.link.bridge import Bridge
from mca_runtime.link.config import BridgeConfig
from tests.mca_runtime.bridge_helpers import DIM, quiet_command, short_drive


def test_a_profile_is_interpolated_linearly_and_held_at_its_ends(tmp_path):
    path = tmp_path / "profile.csv"
    path.write_text("# a comment\nt,raw\n1,100\n3,300\n3,50\n5,50\n", encoding="utf-8")
    knob = load_knob_profile(path)
    drive = short_drive(600)
    values = [knob(drive.sample(k)) for k in (0, 100, 200, 299, 301, 500, 599)]
    assert values[:3] == [100.0, 100.0, 200.0]  # held before the first point, then linear
    assert values[3] == pytest.approx(299.0) and values[4:] == [50.0, 50.0, 50.0]  # a step


@pytest.mark.parametrize(("text", "match"), [
    ("time,raw\n0,1\n", "expected the header t,raw"),
    ("t,raw\n0,x\n", r"data row 1: expected t,raw \(two numbers\)"),
    ("t,raw\n2,1\n1,1\n", "data row 2: expected finite values and t ≥ 2 s"),
    ("t,raw\n", "expected at least one t,raw row"),
])
def test_a_bad_profile_names_the_file_and_the_row(tmp_path, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(McaConfigError, match=match):
        load_knob_profile(path)
    with pytest.raises(McaConfigError, match="expected a CSV file or a shipped profile"):
        load_knob_profile("no-such-profile")


def test_the_emulator_forwards_the_shipped_dry_run_profile_with_every_vehicle_state():
    knob = load_knob_profile("dry-run")
    drive = short_drive(300)
    emulator = Emulator(EmulatorConfig(lockstep=True), DIM, drive, knob=knob).start_background()
    try:
        with Bridge(BridgeConfig(simulator_port=emulator.port, lockstep=True)) as bridge:
            bridge.start()
            forwarded = []
            for received in bridge.vehicle_samples():
                forwarded.append(received.knob_raw)
                bridge.send_command(quiet_command(received.sample.t, received.seq))
            bridge.stop()
    finally:
        emulator.stop()
    assert forwarded == [knob(drive.sample(k)) for k in range(drive.n)]
    assert 100 <= min(forwarded) < max(forwarded) <= 1023  # within the 10-bit knob
