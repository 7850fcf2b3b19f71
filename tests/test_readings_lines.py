"""Any line a program under `sonarhil conform` prints is a reading, not a reading, or a
`ReadingError` (a warning finding quoting it); nothing else (docs/conform.md, "Readings").

Found in review: `{"device": ["x"]}` (or a list as the unit) raised TypeError (unhashable) in
the thread that passes the program's stdout through: the rest of the program's output was
neither shown nor judged, and a program that kept printing could block on the full pty."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conformance import readings as rd
from tests.examples_budget import examples

JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=8,
)
FIELDS = st.sampled_from(["device", "value", "unit", "quantity", "address", "port"])
NAMES = st.sampled_from(["srf02", "cmps03", "adns3080", "tic", "cm", "deg", "dx", "range"])


@pytest.mark.parametrize(
    "line",
    [
        '{"device": ["x"]}',
        '{"device": {"a": 1}, "value": 1}',
        '{"device": "srf02", "value": 1, "unit": ["cm"]}',
        '{"device": "cmps03", "value": 1, "unit": {"deg": 1}}',
        '{"device": "adns3080", "quantity": ["dx"], "value": 1}',
    ],
)
def test_a_device_or_unit_of_the_wrong_type_is_a_reading_error(line):
    with pytest.raises(rd.ReadingError):
        rd.parse_reading(line, 0, 1)


@given(st.dictionaries(FIELDS, NAMES | JSON, max_size=6).map(lambda d: {"device": "srf02", **d}))
@settings(max_examples=examples(300))
def test_any_json_object_with_a_device_parses_or_is_a_reading_error(obj):
    try:
        got = rd.parse_reading(json.dumps(obj), 0, 1)
    except rd.ReadingError:
        return
    assert got is not None and got.device in rd.DEVICES
