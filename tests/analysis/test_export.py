"""``cuelab export``: the tidy tables, their dictionary, and the round trip through them."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analysis.data.exported import TABLES, load_exported, read_table
from analysis.exceptions import StudyDataError
from analysis.export import export_study
from analysis.study_analysis import analyze_study
from cuelab.cli import main
from mca_runtime.motion import CUE_CHANNELS


def _results(analysis) -> dict[str, pd.DataFrame]:
    return {"reliability": analysis.reliability.table, "validity": analysis.validity,
            "overall": analysis.tests.overall, "sections": analysis.tests.sections,
            "consistency": analysis.tests.consistency,
            "descriptives": analysis.tests.descriptives, "omi_rms": analysis.omi_rms,
            "omi_pmi": analysis.omi_pmi, "rating_model": analysis.fits.table,
            "planted": analysis.fits.planted, "checks": analysis.checks}


@pytest.mark.slow
@pytest.mark.parametrize("form", ["csv", "parquet"])
def test_the_analysis_of_the_exported_tables_equals_the_analysis_of_the_study(
        planted_data, planted_analysis, tmp_path, form):
    files = export_study(planted_data, tmp_path / "export", form, raw=False)
    assert {f.name for f in files} >= {f"cr.{form}", f"omi.{form}", "data_dictionary.csv",
                                        "protocol.toml", f"reliability.{form}"}
    again = analyze_study(load_exported(tmp_path / "export"))
    for name, expected in _results(planted_analysis).items():
        found = _results(again)[name]
        pd.testing.assert_frame_equal(found.reset_index(drop=True),
                                      expected.reset_index(drop=True), check_dtype=False,
                                      rtol=1e-12, obj=name)


@pytest.mark.slow
def test_every_exported_column_is_in_the_dictionary_with_unit_and_meaning(planted_data,
                                                                          tmp_path):
    export_study(planted_data, tmp_path / "e", "csv")
    dictionary = pd.read_csv(tmp_path / "e" / "data_dictionary.csv")
    assert list(dictionary.columns) == ["table", "column", "unit", "meaning", "type"]
    assert dictionary[["unit", "meaning"]].notna().all().all()
    for table, columns in TABLES.items():
        frame = pd.read_csv(tmp_path / "e" / f"{table}.csv", nrows=5)
        assert list(frame.columns) == [c.name for c in columns], table
    # the 100 Hz OMI: 20 samples per 5 Hz block, whose mean the 5 Hz table holds
    raw = read_table(tmp_path / "e", "omi_raw", "csv")
    five = planted_data.omi
    trial = five.iloc[0]
    own = raw[(raw["participant"] == trial["participant"]) & (raw["trial"] == trial["trial"])]
    ticks = np.rint(own["t"].to_numpy() / 0.01).astype(int)
    block = own[ticks // 20 == 3]
    expected = five[(five["participant"] == trial["participant"])
                    & (five["trial"] == trial["trial"]) & (five["sample"] == 3)]
    assert len(block) == 20
    np.testing.assert_allclose(block[list(CUE_CHANNELS)].mean().to_numpy(),
                               expected[list(CUE_CHANNELS)].to_numpy()[0], rtol=1e-12)
    knob = read_table(tmp_path / "e", "cr_raw", "csv")
    assert set(knob["flag"]) <= {"ok", "invalid", "stale", "missing"} and len(knob) > 0


def test_cuelab_export_refuses_a_foreign_folder_and_replaces_its_own(planted, tmp_path,
                                                                     capsys):
    out = tmp_path / "export"
    assert main(["export", str(planted.directory), "--to", "csv", "--out", str(out),
                 "--no-raw", "--quiet"]) == 0
    assert "data_dictionary.csv" in capsys.readouterr().out
    assert (out / ".cuelab-export").is_file() and not (out / "cr_raw.csv").exists()
    assert main(["export", str(planted.directory), "--to", "csv", "--out", str(out),
                 "--no-raw", "--quiet"]) == 0
    foreign = tmp_path / "papers"
    foreign.mkdir()
    (foreign / "draft.tex").write_text("x")
    assert main(["export", str(planted.directory), "--to", "csv", "--out", str(foreign),
                 "--quiet"]) == 2
    assert "export folder: expected a new folder or a previous cuelab export" in \
        capsys.readouterr().err
    assert (foreign / "draft.tex").read_text() == "x"
    with pytest.raises(StudyDataError, match="not a cuelab export"):
        load_exported(foreign)
