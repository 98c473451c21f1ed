import json
import math

import fastjsonschema
import msgspec
import pytest

from ratings.exceptions import MessageError
from ratings.recording._decode import check_message, decode_topic
from ratings.recording.topics import (
    NONFINITE_SPELLINGS,
    TOPICS,
    encode_message,
    json_schema,
    nonfinite_to_json,
    t_to_ns,
)
from tests.ratings.trial_data import by_topic, trial_messages

DESIGN_FIELDS = {
    "/vehicle/motion": ["t", "f", "omega", "p", "heading", "speed", "s", "section"],
    "/sim/command": ["t", "tripod", "hexapod"],
    "/sim/cues": ["t", "f", "omega"],
    "/sim/actuators": ["t", "tripod", "hexapod", "in_limits"],
    "/rating/continuous": ["t", "value", "raw", "seq"],
    "/rating/posthoc": ["t", "value", "entered_by", "wall_time"],
    "/rating/section": ["t", "section", "value", "entered_by", "wall_time", "replaces"],
    "/trial/events": ["t", "kind", "detail"],
    "/mca/diagnostics": ["t", "step_ms"],
}


def _leaves(schema, path=""):
    for name, sub in schema.get("properties", {}).items():
        yield f"{path}{name}", sub
        yield from _leaves(sub, f"{path}{name}.")


def test_fields_are_exactly_those_of_the_design():
    for name, fields in DESIGN_FIELDS.items():
        schema = json_schema(TOPICS[name])
        assert schema["required"] == fields
        assert schema["title"].startswith("cuelab.")  # never a foxglove.* well-known name
        if name == "/mca/diagnostics":
            assert schema["additionalProperties"] == {
                "type": ["number", "string", "boolean", "null"]
            }
        else:
            assert schema["additionalProperties"] is False
    command = json_schema(TOPICS["/sim/command"])["properties"]
    assert command["hexapod"]["properties"]["pos"]["minItems"] == 6
    assert command["tripod"]["required"] == ["pos", "vel", "acc"]


def test_every_field_has_a_description_with_its_unit():
    for topic in TOPICS.values():
        for path, sub in _leaves(json_schema(topic)):
            assert sub["description"], (topic.name, path)
            if sub.get("type") in ("number", "integer", ["number", "null"]):
                assert sub["description"].endswith("]"), (topic.name, path)
    f = json_schema(TOPICS["/vehicle/motion"])["properties"]["f"]["description"]
    assert f.endswith("[x, y, z] [m/s^2]")
    pos = json_schema(TOPICS["/sim/command"])["properties"]["tripod"]["properties"]["pos"]
    assert pos["description"].endswith("[x [m], y [m], psi [rad]]")


def test_column_labels_carry_units():
    labels = [c.label for c in TOPICS["/sim/command"].columns]
    assert labels[:4] == ["t [s]", "tripod.pos_x [m]", "tripod.pos_y [m]", "tripod.pos_psi [rad]"]
    assert "hexapod.acc_theta [rad/s^2]" in labels and len(labels) == 28
    assert [c.label for c in TOPICS["/sim/actuators"].columns][-1] == "in_limits"


def test_log_time_is_the_trial_time_in_integer_nanoseconds():
    assert t_to_ns(0.0) == 0
    assert t_to_ns(183.20000000000002) == 183_200_000_000
    assert t_to_ns(0.01 * 7) == 70_000_000


def test_every_generated_message_validates_with_fastjsonschema_and_the_fast_check():
    for name, messages in by_topic(trial_messages(2.0)).items():
        topic = TOPICS[name]
        validate = fastjsonschema.compile(json_schema(topic))
        for message in messages:
            data = encode_message(topic, message)
            validate(json.loads(data))
            assert check_message(topic, data) is None, (name, message)


INVALID = [
    ("/sim/cues", {"t": 0.0, "f": [1.0, 2.0], "omega": [0.0, 0.0, 0.0]}),  # short vector
    ("/sim/cues", {"t": 0.0, "f": [1.0, 2.0, True], "omega": [0.0, 0.0, 0.0]}),  # bool as number
    ("/sim/cues", {"t": -1.0, "f": [1.0, 2.0, 3.0], "omega": [0.0, 0.0, 0.0]}),  # t < 0
    ("/sim/cues", {"t": 0.0, "f": [1.0, 2.0, 3.0], "omega": [0.0, 0.0, 0.0], "x": 1}),  # extra
    ("/sim/cues", {"t": 0.0, "f": [1.0, 2.0, 3.0]}),  # missing omega
    (
        "/vehicle/motion",
        {
            "t": 0.0,
            "f": [0.0] * 3,
            "omega": [0.0] * 3,
            "p": [0.0] * 3,
            "heading": 0.0,
            "speed": 0.0,
            "s": 0.0,
            "section": 1.5,
        },
    ),  # not integer
    (
        "/sim/actuators",
        {
            "t": 0.0,
            "tripod": {"length": [0.0] * 3, "vel": [0.0] * 3, "acc": [0.0] * 3},
            "hexapod": {"length": [0.0] * 6, "vel": [0.0] * 6, "acc": [0.0] * 6},
            "in_limits": 1,
        },
    ),  # number as bool
    ("/rating/continuous", {"t": 0.0, "value": 10.5, "raw": 1.0, "seq": 0}),  # above scale
    ("/rating/continuous", {"t": 0.0, "value": None, "raw": "nan", "seq": 0}),  # bad spelling
    (
        "/rating/posthoc",
        {"t": 0.0, "value": -1.0, "entered_by": "EL", "wall_time": "2025-03-01T09:20:30Z"},
    ),
    (
        "/rating/posthoc",
        {"t": 0.0, "value": 1.0, "entered_by": " ", "wall_time": "2025-03-01T09:20:30Z"},
    ),
    ("/rating/posthoc", {"t": 0.0, "value": 1.0, "entered_by": "EL", "wall_time": "yesterday"}),
    (
        "/rating/section",
        {
            "t": 0.0,
            "section": 0,
            "value": 1.0,
            "entered_by": "EL",
            "wall_time": "2025-03-01T09:20:30Z",
            "replaces": None,
        },
    ),
    ("/trial/events", {"t": 0.0, "kind": "Section Enter", "detail": {}}),
    ("/trial/events", {"t": 0.0, "kind": "note", "detail": [1]}),
    ("/mca/diagnostics", {"t": 0.0}),
    ("/mca/diagnostics", {"t": 0.0, "step_ms": -0.1}),
    ("/mca/diagnostics", {"t": 0.0, "step_ms": 0.1, "slack": [1.0]}),
]


@pytest.mark.parametrize(("name", "message"), INVALID)
def test_fast_check_and_json_schema_agree_on_invalid_messages(name, message):
    topic = TOPICS[name]
    data = json.dumps(message).encode()
    with pytest.raises(fastjsonschema.JsonSchemaException):
        fastjsonschema.compile(json_schema(topic))(json.loads(data))
    assert check_message(topic, data) is not None
    decoded = decode_topic(topic, [encode_message(topic, {"t": 0.0, **_valid(name)}), data])
    assert [i for i, _ in decoded.errors] == [1]
    assert decoded.rows.tolist() == [0]


def _valid(name):
    return by_topic(trial_messages(1.1))[name][0]


def test_nonfinite_values_are_spelled_where_allowed_and_refused_elsewhere():
    raw = encode_message(
        TOPICS["/rating/continuous"], {"t": 0.0, "value": None, "raw": -math.inf, "seq": 0}
    )
    assert b'"raw":"-Infinity"' in raw
    assert nonfinite_to_json({"a": [math.nan, 1.0]}) == {"a": ["NaN", 1.0]}
    assert set(NONFINITE_SPELLINGS) == {"NaN", "Infinity", "-Infinity"}
    cues = encode_message(
        TOPICS["/sim/cues"], {"t": 0.0, "f": [math.nan, 0.0, 0.0], "omega": [0.0, 0.0, 0.0]}
    )
    assert check_message(TOPICS["/sim/cues"], cues) is not None  # NaN never passes as a number


def test_unencodable_message_is_a_clear_error():
    with pytest.raises(MessageError, match="/trial/events: message is not JSON-serialisable"):
        encode_message(
            TOPICS["/trial/events"], {"t": 0.0, "kind": "note", "detail": {"x": object()}}
        )


def test_msgspec_decoders_accept_what_they_encode_exactly():
    for name, messages in by_topic(trial_messages(1.5, seed=3)).items():
        topic = TOPICS[name]
        for message in messages:
            data = encode_message(topic, message)
            assert msgspec.json.decode(data) == json.loads(data)
