"""TOML pieces the test protocols share: the head of a test study and its usual exclusion rule."""

from __future__ import annotations


def study_head(study_id: str, title: str, seed: int) -> str:
    """Return the ``[study]``, ``[seed]`` (fixed) and ``[knob]`` (raw 0-1023) tables."""
    return f"""\
[study]
id = "{study_id}"
title = "{title}"

[seed]
policy = "fixed"
value = {seed}

[knob]
raw_min = 0
raw_max = 1023

"""


PEARSON_EXCLUSION = """\
[exclusion]
measure = "pearson_r"
pearson_r_critical = 0.2
"""
"""Exclusion by the Pearson correlation of CR and PR (r < 0.2)."""
