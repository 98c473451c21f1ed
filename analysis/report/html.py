"""The study report: ``index.html`` with figures beside it, and one tidy CSV per table.

:func:`write_report` writes a :class:`~analysis.study_analysis.StudyAnalysis` into a report
folder (default ``DIR/report``)::

    index.html             the page, with a table of contents (figures: the PNG files)
    figures/*.png|svg|pdf  report_figures, each in the three formats (SVG, PDF for a paper)
    *.csv                  the tables (REPORT_FILES; columns in docs/analysis.md)

The page is laid out for 1,400 px: each table shows the columns a reader needs (the CSV has
them all), numbers stay on one line, long texts wrap in columns of readable width, a table
wider than the page scrolls sideways. Every test is stated as one APA-style sentence with
its effect size and interval (``HypothesisTestResult.sentence``); a Friedman test chosen
for failed sphericity carries the Greenhouse-Geisser-corrected rm-ANOVA in that sentence.

The folder is assembled under a temporary name and then swapped in, so a failed run leaves
the previous report intact. An existing folder is replaced only if it is a cuelab report
(it holds the marker file ``.cuelab-report``); anything else is refused, so a report never
overwrites other files (:mod:`analysis._output_folder`). Conditions appear by name (the
analysis unblinds) with their blinded codes listed.
"""

from __future__ import annotations

import html
import re
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd

from analysis._measures import mean_course
from analysis._output_folder import check_output_folder, replaced_folder
from analysis.report import figures
from analysis.stats import format_p
from analysis.study_analysis import StudyAnalysis
from mca_runtime.motion import CUE_CHANNELS
from ratings.recording.metadata import software_version

__all__ = ["MARKER", "REPORT_FILES", "check_report_folder", "reliability_summary",
           "write_report"]

MARKER = ".cuelab-report"
REPORT_FILES = {
    "reliability.csv": "reliability and inclusion per participant",
    "reliability_conditions.csv": "α and mean inter-item r per participant and condition",
    "overrides.csv": "manual inclusion decisions and their source",
    "validity.csv": "correlations of CR, SPR and PR (Table 7.2, 8.5)",
    "overall_tests.csv": "overall PR and CR between conditions, post-hoc pairs",
    "section_tests.csv": "per-section tests between conditions (Tables 6.3, 7.3, 8.4)",
    "section_means.csv": "per-section means of CR and SPR",
    "consistency_tests.csv": "repetitions of a condition compared (Tables 6.4, 7.4)",
    "descriptives.csv": "μ, σ, σ* (eq. 6.4-6.6) per condition and repetition",
    "spr_summary.csv": "SPR median and quartiles (Fig. 8.19)",
    "omi_rms.csv": "rms OMI per channel and τ_OMI (Tables 6.2, 7.1)",
    "omi_pmi_corr.csv": "OMI-PMI correlations and ε_OMI by section group (Table 7.5)",
    "rating_model.csv": "RM_M fits, cross-checks, RM_C, per participant, leave-one-out",
    "planted_vs_fitted.csv": "planted and fitted rating models (synthetic participants)",
    "planted_checks.csv": "conclusions checked against the planted truth (synthetic)",
    "participants.csv": "participants, status, demographics, planted parameters",
    "demographics.csv": "sample description (ch. 6.4)",
    "conditions.csv": "conditions with their blinded codes",
    "trials.csv": "every trial attempt with status, file and data-quality counts",
    "data_quality.csv": "missing trials, drop-outs, aborts, corrections, damaged files",
    "recording_problems.csv": "problems the recording reader found",
}
"""Every CSV of the report and what it holds."""


_INTEGERS = {"section", "n", "N", "trials", "samples", "conditions", "conditions_planned",
             "N_ci_low", "N_ci_high", "n_samples", "n_series", "participants", "repetition"}
"""Columns shown as integers (a NaN elsewhere in them makes pandas store floats)."""
_TEXTS = {"reason", "note", "detail", "message", "diagnostics", "family", "posthoc",
          "excluded", "result", "motion", "p_method", "confounded", "value", "weights"}
"""Columns of running text: they wrap, in a column wide enough to read."""
_P_COLUMNS = ("p", "p_holm", "normality_p", "sphericity_p", "p_gg", "p_family",
              "p_independent")


def _fmt(value: object, digits: int = 3, integer: bool = False) -> str:
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return ""
    if isinstance(value, bool | np.bool_):
        return "yes" if value else "no"
    if isinstance(value, float | np.floating):
        if integer and float(value).is_integer():
            return str(int(value))
        return f"{value:.{digits}g}" if abs(value) < 1e-3 and value != 0 else f"{value:.{digits}f}"
    return str(value)


def _table(frame: pd.DataFrame, columns: list[str] | None = None, digits: int = 3,
           p_columns: tuple[str, ...] = _P_COLUMNS) -> str:
    if frame is None or frame.empty:
        return "<p class='empty'>none</p>"
    shown = frame[[c for c in (columns or list(frame.columns)) if c in frame.columns]]
    filled = [c for c in shown.columns
              if shown[c].map(lambda v: v is not None and not (isinstance(v, float) and
                                                               np.isnan(v)) and v != "").any()]
    shown = shown[filled]  # a column without any value is left out of the page (not the CSV)
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in shown.columns)
    body = []
    for _, row in shown.iterrows():
        cells = []
        for column, value in row.items():
            text = (format_p(float(value)) if column in p_columns and value is not None
                    and not pd.isna(value) else _fmt(value, digits, column in _INTEGERS))
            wrap = " class='text'" if column in _TEXTS or len(text) > 40 else ""
            cells.append(f"<td{wrap}>{html.escape(text)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return (f"<div class='scroll'><table><thead><tr>{head}</tr></thead>"
            f"<tbody>{''.join(body)}</tbody></table></div>")


def _figure(name: str, caption: str) -> str:
    return (f"<figure><img src='figures/{html.escape(name)}' alt='{html.escape(caption)}'>"
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


_TEST_VIEW = ["measure", "section_name", "condition", "kind", "conditions", "test", "result",
              "p_holm", "p_family", "normality_p", "sphericity_p", "excluded", "reason"]
_VALIDITY_VIEW = ["block", "kind", "condition", "conditions", "section_name", "r", "p", "n",
                  "ci_low", "ci_high", "note"]
_FAMILY_NOTE = ("<p>p: each section's test uncorrected, as the thesis' tables give it; "
                "p_family: Holm's family-wise correction over the block's sections.</p>")
_RELIABILITY_VIEW = ["participant", "alpha", "mean_interitem_r", "included", "category",
                     "reason", "conditions", "conditions_planned", "trials", "note"]
_STYLE = """
body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1360px;color:#222;padding:0 1em}
table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:12px}
th,td{border:1px solid #ccc;padding:2px 6px;text-align:left;vertical-align:top;
white-space:nowrap} td.text{white-space:normal;min-width:16em;max-width:34em}
th{background:#f0f0f0} .scroll{overflow-x:auto;max-width:100%} figure{margin:1em 0}
img{max-width:100%} figcaption{font-size:12px;color:#555}
.banner{background:#fff3cd;border:1px solid #e0c060;padding:.6em 1em;font-weight:bold}
.empty{color:#888} h2{border-bottom:1px solid #ddd} .summary{font-size:15px}
nav.toc{columns:3;font-size:13px;background:#f8f8f8;padding:.5em 1em;border:1px solid #ddd}
nav.toc a{text-decoration:none} nav.toc .h3{margin-left:1.2em}
"""


def _section_table(analysis: StudyAnalysis, block: str, measure: str) -> pd.DataFrame:
    """Table 6.3 / 7.3 / 8.4 layout: section, mean per condition, test, statistic, p."""
    means = analysis.tests.section_means
    tests = analysis.tests.sections
    if means.empty:
        return means
    own = means[(means["block"] == block) & (means["measure"] == measure)]
    if own.empty:
        return own
    wide = own.pivot_table(index=["section", "section_name"], columns="condition",
                           values="mean", sort=False).reset_index()
    omnibus = tests[(tests["block"] == block) & (tests["kind"] == "omnibus")
                    & tests["measure"].str.startswith(measure)]
    merged = wide.merge(omnibus[["section", "test", "result", "p", "p_family", "reason"]],
                        on="section", how="left")
    return merged


def _consistency_table(analysis: StudyAnalysis, block: str) -> pd.DataFrame:
    """Table 6.4 / 7.4 layout: measure × condition → statistic and p."""
    own = analysis.tests.consistency
    own = own[(own["block"] == block) & own["kind"].isin(["omnibus", "subset"])]
    if own.empty:
        return own
    own = own.assign(measure=[f"{m} (without r1, ch. 6.6.2)" if k == "subset" else m
                              for m, k in zip(own["measure"], own["kind"], strict=True)])
    own = own.assign(result=[f"{n or ''} = {_fmt(s, 2)}, {format_p(p) if p == p else ''}"
                             if t != "not run" else "not run"
                             for n, s, p, t in zip(own["statistic_name"], own["statistic"],
                                                   own["p"], own["test"], strict=True)])
    return own.pivot_table(index="measure", columns="condition", values="result",
                           aggfunc="first", sort=False).reset_index()


_OMI_ROWS = (("rms_rest", "{} at rest", 1.0), ("perceived_rms", "perceived {}", 1.0),
             ("perceived_rms_rest", "perceived {} at rest", 1.0),
             ("false_share", "false cues {} [%]", 100.0),
             ("missing_share", "missing cues {} [%]", 100.0))
"""Rows beside the rms (omi_rms.csv column, label, factor): the six-channel scores."""


def _omi_table(rms: pd.DataFrame, block: str) -> pd.DataFrame:
    """Table 6.2 / 7.1 layout: rows conditions and τ, columns channels, then the scores.

    Per condition: the OMI of a simulator at rest, the perceived OMI (and at rest), false
    and missing cues [%].
    """
    own = rms[rms["block"] == block]
    if own.empty:
        return own
    wide = own.pivot_table(index="condition", columns="channel", values="rms", sort=False)
    tau = own.pivot_table(index="condition", columns="channel", values="tau_percent",
                          sort=False).dropna(how="all")
    tau.index = [f"τ_OMI {c} [%] (ref. {own['reference'].iloc[0]})" for c in tau.index]
    scores = []
    for column, label, factor in _OMI_ROWS:
        part = own.pivot_table(index="condition", columns="channel", values=column,
                               sort=False) * factor
        part.index = [label.format(c) for c in part.index]
        scores.append(part)
    return pd.concat([wide, tau, *scores])[list(CUE_CHANNELS)].reset_index(names="")


def _omi_pmi_table(corr: pd.DataFrame, block: str) -> pd.DataFrame:
    """Table 7.5 layout: group and channel rows, r and ε_OMI per condition."""
    own = corr[(corr["block"] == block) & (corr["scope"] == "group")]
    if own.empty:
        return own
    wide = own.pivot_table(index=["group", "channel", "unit"], columns="condition",
                           values=["r", "p", "max_abs_omi"], sort=False)
    wide.columns = [f"{'ε_OMI' if v == 'max_abs_omi' else v} {c}" for v, c in wide.columns]
    return wide.reset_index()


def _cross_table(fits, block: str) -> pd.DataFrame:
    """Table 6.6 layout: rms of each model on each condition's mean CR (* = fit)."""
    own = fits.table
    own = own[(own["block"] == block) & own["kind"].isin(["fit", "cross-check", "pooled",
                                                          "baseline"])]
    if own.empty:
        return own
    own = own.assign(value=[f"{r:.4f}{'*' if k == 'fit' else ''}"
                            + (f" ({rr:+.1f} %)" if rr == rr else "")
                            for r, k, rr in zip(own["rms"], own["kind"], own["r_rm_percent"],
                                                strict=True)])
    return own.pivot_table(index="model", columns="data", values="value", aggfunc="first",
                           sort=False).reset_index()


def _block_html(analysis: StudyAnalysis, block, folder: Path) -> str:
    data = analysis.data
    codes = data.codes()
    conditions = data.block_conditions(block.name)
    parts = [f"<h2>Block {html.escape(block.name)}: {block.loop} loop, "
             f"{html.escape(block.manoeuvre)}, rated by {'+'.join(block.ratings)}</h2>"]
    overall = analysis.tests.overall
    parts.append("<h3>Overall comparison of the conditions</h3>")
    parts.append("<p>Two conditions: paired t-test if Lilliefors p > α on the differences, "
                 "else Wilcoxon signed-rank; three or more: rm-ANOVA if Mauchly p > α, else "
                 "Friedman; Holm-corrected pairs after a significant omnibus test. The "
                 "<i>reason</i> column gives the check that selected each test.</p>")
    parts.append(_table(overall[overall["block"] == block.name], _TEST_VIEW))
    described = analysis.tests.descriptives
    parts.append("<h3>Descriptives (μ, σ, σ* of eq. 6.4-6.6, over participants)</h3>")
    parts.append(_table(described[described["block"] == block.name]))
    if "CR" in block.ratings:
        cr = data.cr[data.cr["block"] == block.name]
        courses = {c: mean_course(cr, c, analysis.included) for c in conditions}
        courses = {c: v for c, v in courses.items() if not v.empty}
        pr = data.pr[(data.pr["block"] == block.name)
                     & data.pr["participant"].isin(analysis.included)]
        pr_means = (pr.groupby(["participant", "condition"])["pr"].mean()
                    .groupby("condition").mean().to_dict())
        if courses:
            name = figures.mean_cr_figure(block.name, courses, pr_means, codes, folder)
            parts.append(_figure(name, "Mean CR with standard error (band) and mean PR "
                                       "(dashed) per condition; dashed vertical lines "
                                       "separate the sections (Fig. 6.7 / 7.5)."))
        parts.append("<h3>Sections: mean CR and test between conditions (Table 6.3 / 7.3 / "
                     "8.4)</h3>")
        parts.append(_FAMILY_NOTE)
        parts.append(_table(_section_table(analysis, block.name, "CR")))
    if "PR" in block.ratings:
        name = figures.pr_figure(block.name, described, conditions, codes, folder)
        parts.append(_figure(name, "Mean PR with standard error, overall and per trial "
                                   "(Fig. 6.8 / 7.6)."))
    parts.append("<h3>Consistency across repetitions (Table 6.4 / 7.4)</h3>")
    parts.append("<p>No significant difference between the repetitions of a condition "
                 "means a consistent rating.</p>")
    parts.append(_table(_consistency_table(analysis, block.name)))
    if "SPR" in block.ratings:
        spr = data.spr[(data.spr["block"] == block.name)
                       & data.spr["participant"].isin(analysis.included)]
        per_person = (spr.groupby(["participant", "condition", "section"])["spr"].mean()
                      .rename("value").reset_index())
        name = figures.spr_figure(block.name, per_person, list(block.sections),
                                  dict(data.section_names.get(block.name, {})), conditions,
                                  folder)
        parts.append(_figure(name, "SPR per section: median, 25th-75th percentile (box), "
                                   "minimum-maximum (whiskers) (Fig. 8.19)."))
        summary = analysis.tests.spr_summary
        parts.append(_table(summary[summary["block"] == block.name]))
        parts.append("<h3>Sections: SPR between conditions</h3>")
        parts.append(_FAMILY_NOTE)
        parts.append(_table(_section_table(analysis, block.name, "SPR")))
    if (analysis.omi_rms["block"] == block.name).any():
        parts.append("<h3>Objective motion incongruence (Table 6.2 / 7.1)</h3>")
        parts.append(_table(_omi_table(analysis.omi_rms, block.name), digits=4))
        parts.append(_figure(figures.omi_figure(block.name, analysis.omi_rms, folder),
                             "rms of the OMI y_V - y_S per channel and condition."))
    if (analysis.omi_pmi["block"] == block.name).any():
        parts.append("<h3>OMI-PMI correlation by section group (Table 7.5)</h3>")
        parts.append(_table(_omi_pmi_table(analysis.omi_pmi, block.name)))
    if not analysis.fits.table.empty and (analysis.fits.table["block"] == block.name).any():
        parts.append(_model_html(analysis, block.name, folder))
    return "\n".join(parts)


def _with_interval(value: float, low: object, high: object, digits: int = 3) -> str:
    if low is None or pd.isna(low):
        return _fmt(value, digits, isinstance(value, int | np.integer))
    if float(value).is_integer() and float(low).is_integer():
        return f"{int(value)} [{int(low)}, {int(high)}]"
    return f"{value:.{digits}f} [{float(low):.{digits}f}, {float(high):.{digits}f}]"


def _weights_view(rows: pd.DataFrame) -> pd.DataFrame:
    """Model rows with each weight and N as ``estimate [95 % interval]`` and the diagnostics."""
    view = pd.DataFrame({"model": rows["model"].str.replace(" (Table 6.5, x10 for the 0-10 "
                                                            "scale)", " ×10", regex=False),
                         "kind": rows["kind"]})
    view["N"] = [_with_interval(n, rows.get("N_ci_low", pd.Series(index=rows.index)).get(i),
                                rows.get("N_ci_high", pd.Series(index=rows.index)).get(i))
                 for i, n in rows["N"].items()]
    view["C"] = rows["C"]
    for channel in CUE_CHANNELS:
        low = rows.get(f"w_{channel}_ci_low", pd.Series(index=rows.index))
        high = rows.get(f"w_{channel}_ci_high", pd.Series(index=rows.index))
        view[f"w_{channel}"] = [_with_interval(w, low.get(i), high.get(i))
                                for i, w in rows[f"w_{channel}"].items()]
    for column in ("rms", "diagnostics"):
        if column in rows:
            view[column] = rows[column]
    return view


def _warnings(flagged: pd.DataFrame) -> str:
    found = "; ".join(f"{model}: {text}" for model, text in
                      zip(flagged["model"], flagged["diagnostics"], strict=True))
    return found or "no warning (no collinear channels, N inside the grid and identifiable)"


def _model_html(analysis: StudyAnalysis, block: str, folder: Path) -> str:
    fits = analysis.fits
    own = fits.table[fits.table["block"] == block]
    unique = own.drop_duplicates("model")
    folds = own[own["kind"] == "leave-one-out"]
    flagged = unique[unique.get("diagnostics", pd.Series(dtype=str)).fillna("") != ""]
    parts = ["<h3>Rating model RM_M (ch. 6.4.4, Tables 6.5-6.6)</h3>",
             f"<p>Ratings in points (0-10); offset C: {analysis.options.offset}; N by grid "
             f"search 1…{analysis.options.n_max} samples of 0.2 s. Fitted on the mean CR "
             "of the included participants per condition and pooled; RM_C with the "
             "published weights ×10. Weights and N: estimate [95 % participant-bootstrap "
             "interval]; condition number: Belsley's, of the scaled regressors (> 30: "
             "collinear).</p>",
             _table(_weights_view(unique[unique["kind"].isin(["fit", "pooled", "baseline",
                                                              "trials"])]), digits=4),
             f"<p>Diagnostics: {html.escape(_warnings(flagged))}.</p>",
             "<p>rms of each model on each condition's mean CR (* model fit; in brackets "
             "r_RM relative to the condition's own fit):</p>",
             _table(_cross_table(fits, block)),
             _figure(figures.rating_model_figure(block, fits.courses, folder),
                     "Measured mean CR with the model fitted on it (left) and the models of "
                     "the other conditions, the pooled model and RM_C (right) (Fig. 6.9).")]
    if len(folds):
        parts.append(f"<p>Leave-one-participant-out: rms on the left-out participant mean "
                     f"{folds['rms_left_out'].mean():.3f}, max {folds['rms_left_out'].max():.3f}"
                     f" points over {len(folds)} folds (training rms "
                     f"{folds['rms'].mean():.3f}).</p>")
    parts.append("<h4>Per participant</h4>")
    parts.append(_table(_weights_view(own[own["kind"] == "participant"]), digits=4))
    return "\n".join(parts)


def _quality_html(analysis: StudyAnalysis) -> str:
    data = analysis.data
    quality = data.quality
    rel = analysis.reliability.table
    excluded = rel[~rel["included"]]
    counts = quality["category"].value_counts().to_dict() if len(quality) else {}
    summary = ", ".join(f"{v} {k}" for k, v in counts.items()) or "nothing to report"
    parts = ["<h2>Data quality</h2>", f"<p>{html.escape(summary)}; {len(data.problems)} "
             "recording problems; "
             f"{len(excluded)} participants excluded by the reliability rule.</p>",
             "<h3>Excluded by reliability</h3>",
             _table(excluded, ["participant", "alpha", "mean_interitem_r", "reason"]),
             "<h3>Missing trials, drop-outs, aborts, corrections</h3>", _table(quality),
             "<h3>Recording problems (reader)</h3>", _table(data.problems.head(200))]
    if len(data.problems) > 200:
        parts.append(f"<p>… {len(data.problems) - 200} more in recording_problems.csv</p>")
    return "\n".join(parts)


def _html(analysis: StudyAnalysis, folder: Path) -> str:

    data = analysis.data
    people = data.participants
    analysed = people[people["analysed"]]
    synthetic = int(analysed["synthetic"].sum())
    real = len(analysed) - synthetic
    rel = analysis.reliability
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>cuelab report: "
             f"{html.escape(data.study_id)}</title><style>{_STYLE}</style></head><body>",
             f"<h1>{html.escape(data.title)}</h1>"]
    if synthetic:
        parts.append(f"<p class='banner'>{synthetic} of {len(analysed)} analysed participants "
                     "are SYNTHETIC (simulated raters for demos and tests), not real data"
                     + (" — pooled with real participants on request (--participants all)"
                        if real else "") + ".</p>")
    meta = pd.DataFrame([
        ("study", data.study_id), ("folder", str(data.directory)),
        ("protocol sha256", data.protocol.sha256),
        ("generated", datetime.now(UTC).isoformat(timespec="seconds")),
        ("software", software_version()),
        ("participants analysed", f"{len(analysed)} ({real} real, {synthetic} synthetic; "
                                  f"selection: {data.selection})"),
        ("participants included after reliability", f"{len(analysis.included)}: "
                                                    + " ".join(analysis.included)),
        ("trials analysed", str(int(data.trials["analysed"].sum())))],
        columns=["", "value"])
    parts += [_table(meta), "<h2>Conditions (unblinded)</h2>", _table(data.conditions),
              "<h2>Participants</h2>", _table(analysis.demographics),
              _quality_html(analysis), "<h2>Reliability (ch. 6.6.1, 7.5.1, 8.7.1)</h2>",
              f"<p class='summary'>{html.escape(reliability_summary(rel))}</p>"]
    if rel.note:
        parts.append(f"<p class='banner'>{html.escape(rel.note)}</p>")
    if len(rel.table):
        parts.append(_figure(figures.reliability_figure(rel.table, rel.rules, folder),
                             "Reliability per participant: green included, orange borderline"
                             " (included after the borderline rule, inspection or a manual "
                             "decision), red excluded (Fig. 6.6 / 7.4)."))
    parts += [_table(rel.table, _RELIABILITY_VIEW), "<h3>Manual decisions</h3>",
              _table(rel.overrides),
              "<h2>Validity (ch. 6.6.1, Table 7.2, ch. 8.7, Table 8.5)</h2>",
              _table(analysis.validity, _VALIDITY_VIEW)]
    for block in data.protocol.blocks:
        parts.append(_block_html(analysis, block, folder))
    if not analysis.fits.planted.empty:
        parts += ["<h2>Planted truth of the synthetic participants</h2>",
                  _table(analysis.checks),
                  _figure(figures.planted_figure(analysis.fits.planted, folder),
                          "Fitted against planted weights; the dashed line is equality."),
                  _table(analysis.fits.planted[analysis.fits.planted["participant"]
                                               == "pooled"], digits=4)]
    parts.append("<h2>Tables (CSV)</h2><ul>")
    parts += [f"<li><a href='{n}'>{n}</a>: {html.escape(d)}</li>"
              for n, d in REPORT_FILES.items() if (folder.parent / n).exists()]
    parts.append("</ul></body></html>")
    return _with_contents("\n".join(parts))


def reliability_summary(reliability) -> str:
    """Return the thesis' summary line (ch. 6.6.1): mean α and σ (eq. 6.5) of the included."""
    table = reliability.table
    included = table[table["included"]]
    alpha = included["alpha"].dropna().to_numpy(dtype=float)
    if not alpha.size:
        return f"Cronbach's α: no included participant with a defined α ({len(table)} rated)."
    excluded = int((~table["included"]).sum())
    return (f"A mean Cronbach's α of {alpha.mean():.2f} (σ: {alpha.std():.2f}) for the "
            f"{alpha.size} included participants is reached; {excluded} of {len(table)} "
            f"excluded by the rule '{reliability.rules.measure}' (thesis ch. 6.6.1: 0.77, "
            f"σ 0.06 for 29 of 33).")


def _with_contents(page: str) -> str:
    """Give every h2/h3 an id and put a table of contents after the title."""
    entries = []

    def anchor(match: re.Match) -> str:
        level, title = match.group(1), match.group(2)
        key = f"s{len(entries) + 1}"
        entries.append(f"<div class='{level}'><a href='#{key}'>{title}</a></div>")
        return f"<{level} id='{key}'>{title}</{level}>"

    page = re.sub(r"<(h2|h3)>(.*?)</\1>", anchor, page)
    contents = "<nav class='toc'><b>Contents</b>" + "".join(entries) + "</nav>"
    return page.replace("</h1>", "</h1>\n" + contents, 1)


def _csv_tables(analysis: StudyAnalysis) -> dict[str, pd.DataFrame]:
    data, tests = analysis.data, analysis.tests
    tables = {
        "reliability.csv": analysis.reliability.table,
        "reliability_conditions.csv": analysis.reliability.by_condition,
        "overrides.csv": analysis.reliability.overrides,
        "validity.csv": analysis.validity, "overall_tests.csv": tests.overall,
        "section_tests.csv": tests.sections, "section_means.csv": tests.section_means,
        "consistency_tests.csv": tests.consistency, "descriptives.csv": tests.descriptives,
        "spr_summary.csv": tests.spr_summary, "omi_rms.csv": analysis.omi_rms,
        "omi_pmi_corr.csv": analysis.omi_pmi, "rating_model.csv": analysis.fits.table,
        "participants.csv": data.participants, "demographics.csv": analysis.demographics,
        "conditions.csv": data.conditions, "trials.csv": data.trials,
        "data_quality.csv": data.quality, "recording_problems.csv": data.problems}
    if not analysis.fits.planted.empty:
        tables["planted_vs_fitted.csv"] = analysis.fits.planted
        tables["planted_checks.csv"] = analysis.checks
    return tables


def check_report_folder(out: str | Path) -> Path:
    """Return ``out`` if a report may be written there (new, empty or a previous report).

    Raises
    ------
    StudyDataError
        If ``out`` is a file or a folder with other content.
    """
    return check_output_folder(out, MARKER, "report")


def write_report(analysis: StudyAnalysis, out: str | Path, *, progress: bool = False) -> Path:
    """Write the CSV tables, figures and ``index.html`` into ``out``; return index.html.

    Raises
    ------
    StudyDataError
        If ``out`` exists and is not a cuelab report folder.
    """
    from tqdm import tqdm

    out = Path(out)
    with replaced_folder(out, MARKER, "report") as staging:
        (staging / "figures").mkdir()
        tables = _csv_tables(analysis)
        for name, frame in tqdm(tables.items(), desc="writing tables", unit="table",
                                disable=not progress, leave=False):
            frame.to_csv(staging / name, index=False)
        page = _html(analysis, staging / "figures")
        (staging / "index.html").write_text(page, encoding="utf-8")
    return out / "index.html"
