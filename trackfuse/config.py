"""The one bounds-checked config mechanism for every config dataclass.

Config classes are frozen, keyword-only dataclasses. A numeric field with bounds is declared
with `bounded`, and the class calls `check_bounds(self)` in `__post_init__` (or inherits
`Config`, which does it):

    @dataclass(frozen=True, kw_only=True)
    class MyConfig(Config):
        gap_s: float = bounded(1.0, 0.0, 60.0, "longest gap filled, seconds")
        steps: int = bounded(5, 1, 1000, "sampler steps", integer=True)

`check_bounds` refuses a non-number, NaN, a bool, a value outside [lo, hi] and (with
`integer=True`) a non-integral value, with one line naming the class, the field, the bounds
and the field's doc. Cross-field rules (low <= high) stay in the class's own `__post_init__`,
after `check_bounds`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

__all__ = ["Config", "bounded", "check_bounds"]


def bounded(
    default: float,
    lo: float,
    hi: float,
    doc: str = "",
    *,
    integer: bool = False,
) -> Any:  # noqa: ANN401  (a dataclass field stands in for its value's type)
    """A dataclass field with closed bounds [lo, hi] (and a one-line doc for error messages)."""
    if not lo <= default <= hi:
        raise ValueError(f"bounded: default {default} outside [{lo}, {hi}]")
    return dataclasses.field(
        default=default, metadata={"min": lo, "max": hi, "doc": doc, "integer": integer}
    )


def check_bounds(obj: object) -> None:
    """Check every `bounded` field of the dataclass instance `obj`.

    Raises:
        ValueError: a field is not a finite number, is outside its bounds, or (integer
            fields) is not integral; the message names `Class.field`.
    """
    cls = type(obj).__name__
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        if "min" not in f.metadata:
            continue
        value = getattr(obj, f.name)
        lo, hi, doc = f.metadata["min"], f.metadata["max"], f.metadata.get("doc", "")
        why = f" ({doc})" if doc else ""
        try:
            ok = not isinstance(value, bool) and math.isfinite(float(value))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ValueError(f"{cls}.{f.name} must be a finite number, got {value!r}{why}")
        if f.metadata.get("integer") and int(value) != value:
            raise ValueError(f"{cls}.{f.name} must be an integer, got {value!r}{why}")
        if not lo <= value <= hi:
            raise ValueError(f"{cls}.{f.name}={value} outside [{lo}, {hi}]{why}")


@dataclasses.dataclass(frozen=True, kw_only=True)
class Config:
    """Base of config dataclasses: checks the `bounded` fields on construction.

    A subclass with its own `__post_init__` calls `super().__post_init__()` first.
    """

    def __post_init__(self) -> None:
        check_bounds(self)
