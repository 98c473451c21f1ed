import itertools

import pytest

from study.exceptions import IllegalTransitionError
from study.store.states import (
    FINISHED,
    PARTICIPANT_TRANSITIONS,
    TRIAL_TRANSITIONS,
    UNFINISHED,
    TrialStatus,
    next_participant_status,
    next_trial_status,
)

ACTIONS = sorted({action for _, action in TRIAL_TRANSITIONS})

EXPECTED = {
    ("reserve", "activate"): "planned",
    ("reserve", "skip"): "skipped",
    ("planned", "start"): "running",
    ("planned", "cancel"): "cancelled",
    ("running", "complete"): "completed",
    ("running", "abort"): "aborted",
    ("running", "interrupt"): "repeated",
}


@pytest.mark.parametrize(("status", "action"), list(itertools.product(TrialStatus, ACTIONS)))
def test_every_trial_transition_legal_or_refused(status, action):
    if (status, action) in EXPECTED:
        assert next_trial_status(status, action, "t") == EXPECTED[(status, action)]
    else:
        with pytest.raises(IllegalTransitionError, match=f"t: cannot {action} from status "
                           f"'{status}'; allowed actions from '{status}': "):
            next_trial_status(status, action, "t")


def test_final_statuses_have_no_way_out_and_partition_the_states():
    assert not FINISHED & UNFINISHED
    assert FINISHED | UNFINISHED | {"reserve"} == set(TrialStatus)
    for status in FINISHED:
        assert not [a for (s, a) in TRIAL_TRANSITIONS if s == status]
        with pytest.raises(IllegalTransitionError, match=r"none \(final status\)"):
            next_trial_status(status, "start", "t")


def test_participant_transitions():
    assert next_participant_status("enrolled", "start", "p") == "active"
    assert next_participant_status("active", "finish", "p") == "completed"
    assert next_participant_status("active", "drop", "p") == "dropped_out"
    for status in ("completed", "dropped_out"):
        for action in {a for _, a in PARTICIPANT_TRANSITIONS}:
            with pytest.raises(IllegalTransitionError):
                next_participant_status(status, action, "p")
    with pytest.raises(IllegalTransitionError, match="cannot finish from status 'enrolled'"):
        next_participant_status("enrolled", "finish", "p")
