"""Field checks shared by the parameter dataclasses: one message format, naming the field."""
from __future__ import annotations

from typing import Iterable


def _number(value: object) -> bool:
    return isinstance(value, (int, float))


def require_positive(obj: object, where: str, names: Iterable[str]) -> None:
    """Raise ``ValueError("<where>.<name> must be > 0, got <value>")`` for the first field that is
    not a number > 0 (NaN fails too)."""
    for name in names:
        value = getattr(obj, name)
        if not (_number(value) and value > 0):
            raise ValueError(f"{where}.{name} must be > 0, got {value!r}")


def require_non_negative(obj: object, where: str, names: Iterable[str]) -> None:
    """Raise ``ValueError("<where>.<name> must be >= 0, got <value>")`` for the first field that is
    not a number >= 0 (NaN fails too)."""
    for name in names:
        value = getattr(obj, name)
        if not (_number(value) and value >= 0):
            raise ValueError(f"{where}.{name} must be >= 0, got {value!r}")
