"""Interruptions between drives: an owed training judgement and an owed break come first."""

from __future__ import annotations

import pytest

from study.console.terminal import Console
from study.session.runner import Session, SessionOptions
from study.synthetic.leader import SyntheticInput
from study.synthetic.participant import PlantedParameters
from tests.study.session_helpers import (
    BREAKS,
    create_study,
    enrol_synthetic,
    quiet,
    short_manoeuvre,
)

FAST = SessionOptions(synthetic=True, fast=True, progress=False, load_manoeuvre=short_manoeuvre)


class Interrupted(Console):
    """Ctrl-C at the first training question or the first break."""

    def __init__(self, planted, at: str) -> None:
        super().__init__(SyntheticInput(planted), quiet(), live_interval_s=0)
        self.at = at

    def ask_training_consistent(self, phase, evidence, r):
        if self.at == "training":
            raise KeyboardInterrupt
        return super().ask_training_consistent(phase, evidence, r)

    def break_countdown(self, seconds, **kwargs):
        if self.at == "break":
            raise KeyboardInterrupt
        return super().break_countdown(seconds, **kwargs)


@pytest.mark.parametrize("at", ["training", "break"])
def test_an_interruption_between_drives_is_made_good_on_resume(tmp_path, at):
    study = create_study(tmp_path, BREAKS)
    enrol_synthetic(study, "P01")
    planted = PlantedParameters.from_json(study.participant("P01").planted)
    with pytest.raises(KeyboardInterrupt), Session(study, "P01", FAST,
                                                   Interrupted(planted, at)) as session:
        session.run()
    done = [t for t in study.trials("P01") if t.status == "completed"]
    assert not any(t.status == "running" for t in study.trials("P01"))
    owed = {e["kind"] for e in study.events("P01")} & {"training_judged", "break"}
    assert owed == ({"training_judged"} if at == "break" else set())
    output = quiet()
    with Session(study, "P01", FAST, output=output) as session:
        result = session.run(resume=True)
    assert result.stopped == "completed"
    events = study.events("P01")
    first = next(e for e in events if e["kind"] == "start" and e["trial"] not in
                 {t.id for t in done})
    if at == "training":
        judged = next(e for e in events if e["kind"] == "training_judged")
        assert judged["trial"] == done[-1].id and judged["id"] < first["id"]
        assert "Were the ratings consistent" in output.getvalue().split("--- trial")[0]
    else:
        held = next(e for e in events if e["kind"] == "break")
        assert held["trial"] == done[-1].id and held["id"] < first["id"]
        assert output.getvalue().startswith("break of 90 s")
    assert len([t for t in study.trials("P01") if t.status == "completed"]) == 4
    study.close()
