"""JSON output helpers: the schema checker's keywords, code fences, narrowing, and complete_json on the server."""

import pytest

from admemo.vlm import InvalidOutput, narrow, parse_json_output, schema_errors

SCHEMA = {"type": "object", "additionalProperties": False, "required": ["n", "xs", "kind", "v"],
          "properties": {"n": {"type": "integer", "minimum": 0, "maximum": 5},
                         "xs": {"type": "array", "minItems": 1, "maxItems": 2, "items": {"type": "string", "minLength": 1}},
                         "kind": {"enum": ["a", "b"]}, "v": {"type": ["number", "null"]},
                         "c": {"const": 1}, "u": {"anyOf": [{"type": "string"}, {"type": "null"}]}}}


def test_schema_errors_each_keyword():
    assert schema_errors({"n": 3, "xs": ["x"], "kind": "a", "v": None, "u": None}, SCHEMA) == []
    bad = {"n": 9, "xs": ["", "y", "z"], "kind": "c", "v": True, "c": 2, "u": 3, "extra": 0}
    errs = schema_errors(bad, SCHEMA)
    for frag in ("$.n: 9 > maximum 5", "$.xs: 3 items, more than 2", "$.xs[0]: shorter than 1", "$.kind: 'c' is not one",
                 "$.v: expected number|null, got boolean", "$.c: 2 is not 1", "$.u: matches none of anyOf",
                 "$: unexpected key 'extra'"):
        assert any(frag in e for e in errs), frag
    assert schema_errors({"n": -1, "xs": [], "kind": "a", "v": 1.5}, SCHEMA) == ["$.n: -1 < minimum 0",
                                                                                 "$.xs: 0 items, fewer than 1"]
    assert schema_errors({"n": True, "xs": ["x"], "kind": "a", "v": 1}, SCHEMA) == ["$.n: expected integer, got boolean"]


def test_parse_json_output_and_narrow():
    assert parse_json_output('```json\n{"a": 1}\n```') == {"a": 1} and parse_json_output(' [1] ') == [1]
    with pytest.raises(InvalidOutput, match="not JSON") as e:
        parse_json_output("Sure! {a: 1}")
    assert e.value.content == "Sure! {a: 1}"
    s = {"type": "object", "properties": {"objs": {"type": "array", "items": {"type": "object", "properties": {
        "id": {"type": "string"}}}}}}
    n = narrow(s, **{"objs[].id": {"enum": ["#1"]}})
    assert n["properties"]["objs"]["items"]["properties"]["id"]["enum"] == ["#1"]
    assert "enum" not in s["properties"]["objs"]["items"]["properties"]["id"]  # the original is untouched
    assert schema_errors({"objs": [{"id": "#2"}]}, n) == ["$.objs[0].id: '#2' is not one of ['#1']"]
