import html
import re

import pandas as pd
import pytest

from analysis.report.html import MARKER, REPORT_FILES, write_report
from cuelab.cli import main
from study.store.folder import Study

DOCUMENTED = {
    # DESIGN.md "Tables of the report" and docs/analysis.md
    "reliability.csv": {"participant", "alpha", "mean_interitem_r", "included", "reason",
                        "conditions", "conditions_planned", "note"},
    "validity.csv": {"block", "kind", "measure", "condition", "conditions", "section", "r", "p",
                     "n"},
    "overall_tests.csv": {"measure", "conditions", "test", "statistic", "df", "p",
                          "effect_size_name", "effect_size", "normality_p", "sphericity_p",
                          "reason", "p_holm"},
    "section_tests.csv": {"measure", "section", "section_name", "conditions", "test",
                          "statistic", "df", "p", "effect_size", "normality_p", "sphericity_p",
                          "reason", "p_family", "family", "result", "effect_size_ci_low",
                          "effect_size_ci_high", "anova_F"},
    "consistency_tests.csv": {"measure", "condition", "conditions", "test", "statistic", "df",
                              "p", "effect_size", "normality_p", "sphericity_p", "reason"},
    "omi_rms.csv": {"block", "condition", "code", "channel", "unit", "rms", "reference",
                    "tau_percent"},
    "omi_pmi_corr.csv": {"block", "condition", "scope", "group", "channel", "r", "p",
                         "max_abs_omi", "n_effective", "p_independent", "p_method"},
    "rating_model.csv": {"block", "model", "kind", "data", "N", "C", "w_f_x", "w_f_y", "w_f_z",
                         "w_omega_x", "w_omega_y", "w_omega_z", "rms", "r_rm_percent",
                         "rms_left_out", "condition_number", "confounded", "n_at_edge",
                         "n_identifiable", "diagnostics", "w_f_x_ci_low", "w_omega_z_ci_high",
                         "N_ci_low", "N_ci_high"},
    "planted_vs_fitted.csv": {"participant", "quantity", "planted", "fitted", "error"},
    "spr_summary.csv": {"section", "condition", "median", "q25", "q75", "min", "max"},
    "data_quality.csv": {"category", "participant", "trial", "message"},
}


@pytest.fixture(scope="module")
def report(planted_analysis, tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "report"
    return write_report(planted_analysis, out)


@pytest.mark.slow
def test_every_csv_has_the_documented_columns(report):
    folder = report.parent
    assert {p.name for p in folder.glob("*.csv")} == set(REPORT_FILES)
    for name, columns in DOCUMENTED.items():
        frame = pd.read_csv(folder / name)
        assert columns <= set(frame.columns), (name, columns - set(frame.columns))
        assert len(frame), name
    reliability = pd.read_csv(folder / "reliability.csv")
    assert reliability["included"].dtype == bool


def test_html_references_every_figure_and_holds_the_tables(report):
    page = report.read_text(encoding="utf-8")
    referenced = set(re.findall(r"src='figures/([^']+)'", page))
    written = {p.name for p in (report.parent / "figures").glob("*.png")}
    assert referenced == written
    assert {"reliability.png", "mean_cr_main.png", "pr_main.png", "pr_drive.png",
            "spr_drive.png", "omi_main.png", "rating_model_main.png",
            "planted_vs_fitted.png"} <= written
    for path in written:
        assert (report.parent / "figures" / path).stat().st_size > 5000
    assert page.count("<table>") > 20
    for text in ("SYNTHETIC", "Data quality", "treated as missing", "dropped out (sickness)",
                 "Mauchly W", "Lilliefors p", "Roundabout", "RM_C", "Leave-one-participant-out",
                 "Conditions (unblinded)", "MCA_OFF", ">T<", ">K<", "planted"):
        assert text in page, text
    for name in REPORT_FILES:
        assert f"href='{name}'" in page


@pytest.mark.slow
def test_cuelab_analyze_writes_the_report_and_replaces_its_own(planted, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["analyze", str(planted.directory), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert f"report: {out / 'index.html'}" in printed
    assert "6 participants analysed (6 synthetic), 5 included" in printed
    assert (out / MARKER).is_file()
    (out / "figures" / "stale.png").write_bytes(b"old")
    assert main(["analyze", str(planted.directory), "--out", str(out), "--quiet",
                 "--override", "P04:exclude:visual inspection", "--reference", "MCA_BM"]) == 0
    assert not (out / "figures" / "stale.png").exists()
    reliability = pd.read_csv(out / "reliability.csv").set_index("participant")
    assert reliability.loc["P04", "reason"] == "manual: excluded: visual inspection"
    rms = pd.read_csv(out / "omi_rms.csv")
    assert set(rms.loc[rms["block"] == "main", "reference"]) == {"MCA_BM"}


def test_a_folder_that_is_not_a_report_is_never_overwritten(planted, tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my notes")
    assert main(["analyze", str(planted.directory), "--out", str(out), "--quiet"]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "report folder" in error[0] and "other content" in error[0]
    assert (out / "notes.txt").read_text() == "my notes"


def test_user_errors_are_one_line(study_copy, tmp_path, capsys):
    assert main(["analyze", str(tmp_path), "--quiet"]) == 2
    assert "expected protocol.toml" in capsys.readouterr().err
    folder = study_copy()
    with Study.open(folder) as study:
        study.enrol_participant("R01")
    assert main(["analyze", str(folder), "--quiet"]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "--participants" in error[0]
    assert main(["analyze", str(folder), "--participants", "synthetic", "--quiet",
                 "--reference", "MCA_NONE"]) == 2
    assert "--reference: expected a condition" in capsys.readouterr().err
    assert main(["analyze", str(folder), "--participants", "synthetic", "--quiet",
                 "--override", "P04-include"]) == 2
    assert "expected PARTICIPANT:include|exclude:REASON" in capsys.readouterr().err


def test_the_report_is_ready_for_a_paper(report):
    page = report.read_text(encoding="utf-8")
    figures = report.parent / "figures"
    for png in figures.glob("*.png"):
        assert (figures / f"{png.stem}.svg").read_text(encoding="utf-8").lstrip().startswith(
            "<?xml")
        assert (figures / f"{png.stem}.pdf").read_bytes().startswith(b"%PDF")
    contents = page[page.index("<nav class='toc'>"):page.index("</nav>")]
    for key in re.findall(r"<h[23] id='(s\d+)'>", page):
        assert f"href='#{key}'" in contents
    text = html.unescape(page)
    assert "A mean Cronbach's α of" in text and "included participants is reached" in text
    assert "95 % CI [" in text and "p_family" in text
    assert "Greenhouse-Geisser rm-ANOVA F(" in text     # beside Friedman (failed sphericity)
    assert "participant-bootstrap" in text and "without r1, ch. 6.6.2" in text
    sections = text.split("Sections: mean CR")[-1].split("</table>")[0]
    assert "<td>3</td>" in sections and "<td>3.0</td>" not in sections   # integer ids
