"""Config values checked before anything is built from them: types, ranges, choices, sizes.

A config field declares what it accepts beside its default (:func:`setting`); one checker
(:func:`check_config_values`) reads the declarations of any config dataclass, so it knows
no algorithm. Why and how values are bounded: ``docs/reliability.md``.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass
from typing import Any, Sequence

from pagar_bench.errors import PagarBenchError

INT_MAX = 10**9
FLOAT_MAX = 1e12
POSITIVE_MAX = 1e9
STR_MAX = 64
LAYERS_MAX = 8
LAYER_RANGE = (1, 4096)
#: frame counts anywhere (a run's budget, a saved learner's counters)
MAX_FRAMES = 10**11


@dataclass(frozen=True)
class Allowed:
    """What one config field accepts (the field's type says int, float, bool or str).

    ``low``/``high`` bound numbers (inclusive; ``positive`` means (0, ``POSITIVE_MAX``]);
    ``choices`` lists the strings a str field takes; ``layers`` marks a list of layer sizes
    or None; ``at_least`` names a field this one must not be below.
    """

    low: float | None = None
    high: float | None = None
    positive: bool = False
    choices: tuple[str, ...] | None = None
    layers: bool = False
    at_least: str | None = None


def setting(default: Any, *, low: float | None = None, high: float | None = None, positive: bool = False,
            choices: Sequence[str] | None = None, layers: bool = False, at_least: str | None = None) -> Any:
    """A dataclass field with its default and what it accepts (see :class:`Allowed`).

    Unbounded ints take [0, 1e9], unbounded floats finite values of at most 1e12 in magnitude.
    """
    allowed = Allowed(low, high, positive, tuple(choices) if choices is not None else None, layers, at_least)
    return dataclasses.field(default=default, metadata={"allowed": allowed})


def is_int(x: Any) -> bool:
    """A JSON integer (``True`` is not one)."""
    return isinstance(x, int) and not isinstance(x, bool)


def is_number(x: Any) -> bool:
    """A finite JSON number (``True`` is not one)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def check_int(value: Any, name: str, low: int, high: int, where: str) -> int:
    """``value`` as an int in ``[low, high]``, or a :class:`PagarBenchError` naming ``where.name``."""
    if not is_int(value) or not low <= value <= high:
        raise PagarBenchError(f"{where}: {name} must be an integer in [{low}, {high}], got {_show(value)}")
    return int(value)


def check_config_values(cls: type, values: dict[str, Any], where: str) -> dict[str, Any]:
    """Check ``values`` against the fields of dataclass ``cls``; return them typed.

    Unknown keys, wrong types and out-of-range values raise :class:`PagarBenchError`
    naming ``where`` (a file or "--set"), the field, and what it accepts. Missing keys
    are fine (the dataclass defaults fill them).
    """
    if not isinstance(values, dict):
        raise PagarBenchError(f"{where}: the config must be a JSON object, got {type(values).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise PagarBenchError(f"{where}: unknown {cls.__name__} option(s) {', '.join(map(str, unknown))[:200]}; "
                              f"known: {', '.join(sorted(fields))}")
    hints = typing.get_type_hints(cls)
    out = {name: _check_field(name, hints[name], _allowed(fields[name]), value, where) for name, value in values.items()}
    merged = {**{k: getattr(cls, k, None) for k in fields}, **out}
    for name, f in fields.items():
        floor = _allowed(f).at_least
        if floor and is_number(merged[floor]) and is_number(merged[name]) and merged[floor] > merged[name]:
            raise PagarBenchError(f"{where}: {floor} ({merged[floor]}) must not exceed {name} ({merged[name]})")
    return out


def check_config(config: Any, where: str = "config") -> None:
    """Check every field of a config dataclass instance (see :func:`check_config_values`)."""
    check_config_values(type(config), dataclasses.asdict(config), where)


def _allowed(f: dataclasses.Field) -> Allowed:
    return f.metadata.get("allowed", Allowed())


def _check_field(name: str, annotation: Any, allowed: Allowed, value: Any, where: str) -> Any:
    label = f"{where}: {name}"
    if allowed.layers:
        if value is None:
            return None
        low, high = LAYER_RANGE
        if (not isinstance(value, (list, tuple)) or len(value) > LAYERS_MAX
                or not all(is_int(h) and low <= h <= high for h in value)):
            raise PagarBenchError(f"{label} must be null or a list of at most {LAYERS_MAX} layer sizes "
                                  f"in [{low}, {high}], got {_show(value)}")
        return list(value)
    if annotation is bool:
        if not isinstance(value, bool):
            raise PagarBenchError(f"{label} must be true or false, got {_show(value)}")
        return value
    if annotation is int:
        low = 0 if allowed.low is None else allowed.low
        high = INT_MAX if allowed.high is None else allowed.high
        return check_int(value, name, int(low), int(high), where)
    if annotation is float:
        if not is_number(value):
            raise PagarBenchError(f"{label} must be a finite number, got {_show(value)}")
        if allowed.positive:
            high = POSITIVE_MAX if allowed.high is None else allowed.high
            if not 0 < value <= high:
                raise PagarBenchError(f"{label} must be in (0, {high:g}], got {_show(value)}")
        else:
            low = -FLOAT_MAX if allowed.low is None else allowed.low
            high = FLOAT_MAX if allowed.high is None else allowed.high
            if not low <= value <= high:
                raise PagarBenchError(f"{label} must be in [{low:g}, {high:g}], got {_show(value)}")
        return float(value)
    if annotation is str:
        if not isinstance(value, str) or len(value) > STR_MAX:
            raise PagarBenchError(f"{label} must be a string of at most {STR_MAX} characters, got {_show(value)}")
        if allowed.choices is not None and value not in allowed.choices:
            raise PagarBenchError(f"{label} must be one of {', '.join(allowed.choices)}, got {_show(value)}")
        return value
    raise PagarBenchError(f"{label}: fields of type {annotation} cannot be set from a file")


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
