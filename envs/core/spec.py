"""The base of every validated specification (scenario, radio): unknown keys are errors, objects
are immutable, defaults are validated too, and types are strict where a config file could
smuggle in a wrong one: a number field takes only a real number (YAML ``true`` / ``"5"`` are
errors, not 1.0 / 5.0), a bool field only ``true`` / ``false``, and a number must be finite."""

from __future__ import annotations

import math
import types
import typing
from typing import Any, Literal, Union

from pydantic import BaseModel, ConfigDict, model_validator

__all__ = ["SpecModel", "strict_type_problem"]


def _kinds(annotation: Any) -> set[str]:
    """The strictly checked kinds an annotation admits: "number", "bool", "tuple:<kinds>" markers."""
    origin = typing.get_origin(annotation)
    if annotation is bool:
        return {"bool"}
    if annotation in (int, float):
        return {"number"}
    if origin is Literal:
        args = typing.get_args(annotation)
        if args and all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in args):
            return {"number"}
        return set()
    if origin in (Union, types.UnionType):
        out: set[str] = set()
        for a in typing.get_args(annotation):
            out |= _kinds(a)
        return out
    if origin in (tuple, list):
        args = [a for a in typing.get_args(annotation) if a is not Ellipsis]
        inner: set[str] = set()
        for a in args:
            inner |= _kinds(a)
        return {"tuple:" + k for k in inner}
    return set()


def strict_type_problem(value: Any, kinds: set[str]) -> str | None:
    """Why ``value`` does not fit ``kinds`` (see :func:`_kinds`), or None when it fits or is not checked."""
    if not kinds:
        return None
    if isinstance(value, (list, tuple)):
        inner = {k.removeprefix("tuple:") for k in kinds if k.startswith("tuple:")}
        for i, x in enumerate(value):
            why = strict_type_problem(x, inner)
            if why is not None:
                return f"item {i}: {why}"
        return None
    plain = {k for k in kinds if not k.startswith("tuple:")}
    if "bool" in plain and isinstance(value, bool):
        return None
    if "number" in plain:
        if isinstance(value, bool):
            return f"expected a number, got the boolean {value!r}"
        if isinstance(value, str):
            return f"expected a number, got the string {value!r}"
        if isinstance(value, float) and not math.isfinite(value):
            return f"expected a finite number, got {value!r}"
        return None
    if plain == {"bool"} and not isinstance(value, bool):
        return f"expected true or false, got {value!r}"
    return None


class SpecModel(BaseModel):
    """A frozen pydantic model that forbids unknown keys and checks number and bool fields strictly."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)

    @model_validator(mode="before")
    @classmethod
    def _strict_types(cls, data: Any) -> Any:
        if isinstance(data, dict):
            problems = []
            for name, info in cls.model_fields.items():
                key = info.alias or name
                if key in data:
                    why = strict_type_problem(data[key], _kinds(info.annotation))
                    if why is not None:
                        problems.append(f"{key}: {why}")
            if problems:
                raise ValueError("; ".join(problems))
        return data
