"""Checks every design dataclass runs on construction: field types first, then ranges and design rules.

Types come first so that a string or a float where a count belongs is named as such, instead of surfacing as a
``TypeError`` inside a range expression that mixes two fields.
"""

from __future__ import annotations

import dataclasses
import math

from .errors import ParameterError


def check_field_types(obj: object) -> None:
    """Raise :class:`ParameterError` for a field whose value does not match its annotation.

    ``int`` fields (counts: facets, segments) need an integer, ``float`` fields a finite real number (an int is
    fine), ``str`` fields a string, ``dict[str, str]`` fields a table of strings. bool is never a number.
    """
    cls = type(obj).__name__
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        kind = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
        if kind == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise ParameterError(f"{cls}.{f.name}={value!r} is not an integer; a count needs a whole number",
                                     cls=cls, field=f.name, value=value, expected="an integer")
        elif kind == "float":
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ParameterError(f"{cls}.{f.name}={value!r} is not a number", cls=cls, field=f.name,
                                     value=value, expected="a number")
        elif kind == "str":
            if not isinstance(value, str):
                raise ParameterError(f"{cls}.{f.name}={value!r} is not a string", cls=cls, field=f.name,
                                     value=value, expected="a string")
        elif kind.startswith("dict"):
            if not isinstance(value, dict) or not all(isinstance(k, str) and isinstance(v, str)
                                                      for k, v in value.items()):
                raise ParameterError(f"{cls}.{f.name}={value!r} is not a table of strings", cls=cls,
                                     field=f.name, value=value, expected="a table of strings")


def check_range(obj: object, name: str, lo: float, hi: float, unit: str = "mm") -> None:
    """Raise :class:`ParameterError` unless ``lo <= obj.name <= hi`` (finite); the message names the range."""
    value = getattr(obj, name)
    cls = type(obj).__name__
    expected = f"{lo} <= {name} <= {hi} {unit}"
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(f"{cls}.{name}={value!r} is not a number; allowed {expected}",
                             cls=cls, field=name, value=value, expected=expected)
    if not math.isfinite(value) or not (lo <= value <= hi):
        raise ParameterError(f"{cls}.{name}={value!r} out of range; allowed {expected}",
                             cls=cls, field=name, value=value, expected=expected)


def check_choice(obj: object, name: str, allowed) -> None:
    """Raise :class:`ParameterError` unless ``obj.name`` is one of `allowed`."""
    value = getattr(obj, name)
    cls = type(obj).__name__
    if value not in allowed:
        raise ParameterError(f"{cls}.{name}={value!r} unknown; allowed: {sorted(allowed)}",
                             cls=cls, field=name, value=value, expected=f"one of {sorted(allowed)}")


def check_rule(ok: bool, cls: str, name: str, value: object, why: str) -> None:
    """Raise :class:`ParameterError` for a cross-field design rule that `value` of ``cls.name`` breaks."""
    if not ok:
        raise ParameterError(f"{cls}.{name}={value!r} violates a design rule: {why}",
                             cls=cls, field=name, value=value, expected=why)
