"""envs.core.fileio: YAML reading with clear errors, validation messages, atomic writes."""

from __future__ import annotations

import pytest
from pydantic import BaseModel, ConfigDict, ValidationError

from envs.core.fileio import read_json, read_yaml, validation_message, write_atomic
from envs.core.spec import SpecModel


class _Err(ValueError):
    pass


def test_read_yaml_names_the_file_and_the_problem(tmp_path):
    ok = tmp_path / "ok.yaml"
    ok.write_text("a: 1\nb: [2, 3]\n")
    assert read_yaml(ok, what="thing") == {"a": 1, "b": [2, 3]}
    with pytest.raises(_Err, match=r"missing\.yaml: cannot read thing"):
        read_yaml(tmp_path / "missing.yaml", what="thing", error=_Err)
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1\n")
    with pytest.raises(_Err, match=r"bad\.yaml: malformed YAML"):
        read_yaml(bad, what="thing", error=_Err)
    binary = tmp_path / "bin.yaml"
    binary.write_bytes(b"\xff\xfe\x00a")
    with pytest.raises(_Err, match=r"bin\.yaml: thing is not UTF-8"):
        read_yaml(binary, what="thing", error=_Err)
    with pytest.raises(_Err, match="cannot read thing"):
        read_yaml(tmp_path, what="thing", error=_Err)  # a folder


def test_read_json_names_the_file_and_the_problem(tmp_path):
    ok = tmp_path / "ok.json"
    ok.write_text('{"a": [1, 2]}')
    assert read_json(ok) == {"a": [1, 2]}
    with pytest.raises(_Err, match=r"none\.json: missing \(not a folder of mine\)$"):
        read_json(tmp_path / "none.json", error=_Err, missing="not a folder of mine")
    with pytest.raises(_Err, match=r"none\.json: corrupt \("):
        read_json(tmp_path / "none.json", error=_Err, unreadable="corrupt")  # no `missing`: unreadable
    bad = tmp_path / "bad.json"
    bad.write_text('{"a": ')
    with pytest.raises(_Err, match=r"bad\.json: unreadable \("):
        read_json(bad, error=_Err, missing="unused when the file exists")
    binary = tmp_path / "bin.json"
    binary.write_bytes(b"\xff\xfe\x00a")
    with pytest.raises(_Err, match=r"bin\.json: unreadable"):
        read_json(binary, error=_Err)


def test_validation_message_lists_every_field():
    class Inner(BaseModel):
        model_config = ConfigDict(extra="forbid")
        n: int

    class Outer(BaseModel):
        model_config = ConfigDict(extra="forbid")
        inner: Inner
        x: float

    with pytest.raises(ValidationError) as info:
        Outer.model_validate({"inner": {"n": "many"}, "x": "no", "y": 1})
    msg = validation_message(info.value, title="f.yaml: invalid")
    lines = msg.splitlines()
    assert lines[0] == "f.yaml: invalid:"
    assert {ln.split(":")[0].strip() for ln in lines[1:]} == {"inner.n", "x", "y"}


def test_write_atomic_keeps_the_old_file_on_failure(tmp_path):
    p = tmp_path / "out.bin"
    write_atomic(p, lambda fh: fh.write(b"first"))
    assert p.read_bytes() == b"first"

    def boom(fh):
        fh.write(b"half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        write_atomic(p, boom)
    assert p.read_bytes() == b"first"  # untouched
    assert sorted(x.name for x in tmp_path.iterdir()) == ["out.bin"]  # no temporary left behind


def test_read_package_yaml_and_missing_data():
    from envs.core.fileio import read_package_yaml

    data = read_package_yaml("baselines.data", "planner.yaml", what="planner defaults")
    assert isinstance(data, dict) and "solver" in data
    with pytest.raises(KeyError, match="no_such.yaml: planner defaults missing"):
        read_package_yaml("baselines.data", "no_such.yaml", what="planner defaults", error=KeyError)
    with pytest.raises(ValueError, match="not installed"):
        read_package_yaml("no_such_package_xyz", "a.yaml", what="x")


def test_with_defaults_completes_nested_mappings():
    from envs.core.fileio import with_defaults

    defaults = {"a": 1, "b": {"x": 1, "y": 2}, "c": [1, 2]}
    data = {"b": {"y": 5}, "c": [3], "d": None}
    out = with_defaults(defaults, data)
    assert out == {"a": 1, "b": {"x": 1, "y": 5}, "c": [3], "d": None}
    assert defaults == {"a": 1, "b": {"x": 1, "y": 2}, "c": [1, 2]} and data == {"b": {"y": 5}, "c": [3], "d": None}
    assert with_defaults(defaults, {"b": 7})["b"] == 7  # a value replaces a mapping


class _Spec(SpecModel):
    gain_db: float = 1.0
    name: str = "a"


def test_validate_spec_names_every_field_and_the_title():
    from envs.core.fileio import validate_spec

    assert validate_spec(_Spec, {"gain_db": 2.5}, title="t").gain_db == 2.5
    with pytest.raises(KeyError, match="my config: expected a mapping, got list"):
        validate_spec(_Spec, [1], title="my config", error=KeyError)
    with pytest.raises(ValueError, match=r"my config: \(top level\): gain_db: expected a number, got the boolean True"):
        validate_spec(_Spec, {"gain_db": True}, title="my config", one_line=True)
    with pytest.raises(ValueError, match=r"(?s)my config:\n  bogus: Extra inputs are not permitted"):
        validate_spec(_Spec, {"bogus": 1}, title="my config")


def test_load_spec_names_the_file_and_refuses_location_keys(tmp_path):
    from envs.core.fileio import load_spec

    p = tmp_path / "c.yaml"
    p.write_text("gain_db: 3.0\n")
    assert load_spec(p, _Spec, what="test config").gain_db == 3.0
    p.write_text("gain_db: '3'\n")
    with pytest.raises(ValueError, match=rf"{p}: invalid test config.*gain_db: expected a number, got the string '3'"):
        load_spec(p, _Spec, what="test config", one_line=True)
    p.write_text("name: x\n")
    with pytest.raises(ValueError, match="name is set from the file's location"):
        load_spec(p, _Spec, what="test config", extra={"name": "y"})
    assert load_spec(p, _Spec, what="test config", extra={"gain_db": 4.0}).gain_db == 4.0
