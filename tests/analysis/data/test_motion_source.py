"""The conditions table names what produced an external condition's motion file."""

import dataclasses

from analysis.data.load import _motion_source
from mca_runtime.simulator.definition import load_simulator
from tests.ratings.replay_trial import study_metadata, write_trial


def test_the_motion_files_recorded_mca_is_named(tmp_path):
    metadata = study_metadata(load_simulator("dim"))
    stand_in = "filt (stand-in for the manufacturer's MCA_BM, Table 8.3 scalings)"
    metadata = dataclasses.replace(metadata, extra={**metadata.extra, "mca": stand_in})
    (tmp_path / "motion").mkdir()
    write_trial(tmp_path / "motion" / "bm.mcap", 1.0, metadata=metadata)
    assert _motion_source(tmp_path, "motion/bm.mcap") == f"motion/bm.mcap: {stand_in}"


def test_conditions_without_a_motion_file_and_unreadable_files(tmp_path):
    assert _motion_source(tmp_path, None) == ""
    (tmp_path / "broken.mcap").write_bytes(b"not an mcap file")
    assert _motion_source(tmp_path, "broken.mcap") == (
        f"broken.mcap (unreadable: {tmp_path / 'broken.mcap'}: not an MCAP recording: the file "
        "does not start with the MCAP magic (b'not an m'))")
    assert _motion_source(tmp_path, "missing.mcap") == (
        f"missing.mcap (unreadable: {tmp_path / 'missing.mcap'}: recording not found)")
