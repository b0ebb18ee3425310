"""Argument checks written once per kind of argument (the ground floor: numpy and stdlib only).

Every public constructor, env, plant, optimiser and the CLI check their arguments with these
functions, so that every bad value gets the same kind of message: the argument's name, the value
given and what is allowed, e.g. ``yaw_weight = -5.0; allowed: a finite number >= 0``.

Errors: :class:`ValueError` for a value of the right type outside what is allowed; for a value of
the wrong type (a string where a number is wanted, ``"no"`` for a flag) :class:`ArgumentTypeError`,
which is both a :class:`TypeError` and a :class:`ValueError` (as numpy's ``AxisError`` is both an
``IndexError`` and a ``ValueError``), so ``except ValueError`` catches every refusal.
"""

from __future__ import annotations

import argparse
import math
import numbers
from collections.abc import Callable, Collection, Iterable, Mapping
from typing import Any, TypeVar

import numpy as np

__all__ = ["ArgumentTypeError", "arg_type", "bool_flag", "check_options", "choice", "comma_list",
           "finite_float", "finite_vector", "positive_int"]

T = TypeVar("T")


class ArgumentTypeError(TypeError, ValueError):
    """A value of the wrong type (a TypeError that ``except ValueError`` also catches)."""


def _range_text(low: float | None, high: float | None, low_open: bool, high_open: bool) -> str:
    parts = []
    if low is not None:
        parts.append(f"{'>' if low_open else '>='} {low:g}")
    if high is not None:
        parts.append(f"{'<' if high_open else '<='} {high:g}")
    return " and ".join(parts)


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def finite_float(name: str, value: Any, low: float | None = None, high: float | None = None, *,
                 low_open: bool = False, high_open: bool = False) -> float:
    """``value`` as a float if it is a real number (not a bool), finite and within the bounds.

    Args:
        name: the argument's name in the message.
        low, high: bounds (None: unbounded on that side); ``low_open`` / ``high_open`` exclude
            the bound itself (``low=0, low_open=True``: strictly positive).

    Raises:
        ArgumentTypeError: not a real number (a string, None, a bool, an array).
        ValueError: NaN, infinite or outside the bounds.
    """
    rng = _range_text(low, high, low_open, high_open)
    allowed = f"a finite number{' ' + rng if rng else ''}"
    if not _is_real(value):
        raise ArgumentTypeError(f"{name} = {value!r} is not a number; allowed: {allowed}")
    v = float(value)
    bad = not math.isfinite(v)
    if low is not None:
        bad = bad or (v <= low if low_open else v < low)
    if high is not None:
        bad = bad or (v >= high if high_open else v > high)
    if bad:
        raise ValueError(f"{name} = {value!r}; allowed: {allowed}")
    return v


def positive_int(name: str, value: Any, minimum: int = 1, maximum: int | None = None) -> int:
    """``value`` as an int if it is an integer (not a bool, not a float such as 1.5) >= minimum
    and, given ``maximum``, <= maximum (the upper bound of a count, a length or a duration in
    ticks, so that a typo such as ``--seeds 99999999999999999999`` is refused before anything
    is allocated).

    Raises:
        ArgumentTypeError: not an integer.
        ValueError: below ``minimum`` or above ``maximum``.
    """
    allowed = f"an integer >= {minimum}" + ("" if maximum is None else f" and <= {maximum}")
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise ArgumentTypeError(f"{name} = {value!r} is not an integer; allowed: {allowed}")
    if value < minimum or (maximum is not None and value > maximum):
        raise ValueError(f"{name} = {value!r}; allowed: {allowed}")
    return int(value)


def choice(name: str, value: T, allowed: Iterable[T]) -> T:
    """``value`` if it is one of ``allowed`` (ValueError listing them otherwise)."""
    options = list(allowed)
    try:
        ok = value in options
    except TypeError:  # an unhashable or uncomparable value
        ok = False
    if not ok:
        raise ValueError(f"{name} = {value!r}; allowed: {', '.join(map(str, options))}")
    return value


def bool_flag(name: str, value: Any) -> bool:
    """``value`` if it is a real bool (``True``/``False`` or a numpy bool); anything else --
    ``"no"``, 0, 1, None -- is refused, so that a truthy string never turns a flag on."""
    if not isinstance(value, (bool, np.bool_)):
        raise ArgumentTypeError(f"{name} = {value!r} is not a bool; allowed: True, False")
    return bool(value)


def finite_vector(name: str, value: Any, shape: tuple[int, ...], low: float | None = None,
                  high: float | None = None, *, low_open: bool = False,
                  high_open: bool = False) -> np.ndarray:
    """``value`` as a fresh float array of ``shape`` (-1 matches any length) whose entries are
    real numbers (not strings or bools), finite and within the bounds (as :func:`finite_float`).

    Raises:
        ArgumentTypeError: not numeric (strings, bools, None, objects).
        ValueError: a wrong shape, a NaN or infinite entry, an entry outside the bounds.
    """
    shape_text = "(" + ", ".join("N" if s == -1 else str(s) for s in shape) + \
        ("," if len(shape) == 1 else "") + ")"
    rng = _range_text(low, high, low_open, high_open)
    allowed = f"finite numbers{' ' + rng if rng else ''} of shape {shape_text}"
    try:
        kind = np.asarray(value).dtype.kind
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        kind = "O"
    if kind not in "iuf":
        raise ArgumentTypeError(f"{name} = {value!r} is not numeric; allowed: {allowed}")
    if arr.ndim != len(shape) or any(s not in (-1, a) for s, a in zip(shape, arr.shape,
                                                                        strict=True)):
        raise ValueError(f"{name} has shape {arr.shape}; allowed: {allowed}")
    bad = ~np.isfinite(arr)
    if low is not None:
        bad |= (arr <= low) if low_open else (arr < low)
    if high is not None:
        bad |= (arr >= high) if high_open else (arr > high)
    if bad.any():
        raise ValueError(f"{name} = {arr.tolist()}; allowed: {allowed}")
    return arr


def check_options(name: str, given: Mapping[str, Any] | None,
                  allowed: Collection[str]) -> dict[str, Any]:
    """``given`` as a fresh dict if every key is in ``allowed`` (None gives ``{}``); an unknown
    key is a ValueError listing the allowed ones, a non-mapping an ArgumentTypeError."""
    if given is None:
        return {}
    if not isinstance(given, Mapping):
        raise ArgumentTypeError(f"{name} = {given!r} is not a dict; allowed keys: "
                                f"{', '.join(sorted(allowed)) or 'none'}")
    unknown = sorted(str(k) for k in given if k not in allowed)
    if unknown:
        raise ValueError(f"unknown {name} {unknown}; allowed: "
                         f"{', '.join(sorted(allowed)) or 'none'}")
    return dict(given)


def comma_list(name: str, text: Any, allowed: Iterable[str] | None = None) -> list[str]:
    """A comma-separated option (``"nominal,wind"``) as its list of items, each stripped.

    An empty list (``""``, ``","``), an empty item (``"smc,,pid"``), an item listed twice and,
    given ``allowed``, an item not in it are refused naming the option and the allowed values
    (an empty list would otherwise run nothing and overwrite an earlier run's outputs).

    Raises:
        ArgumentTypeError: ``text`` is not a string.
        ValueError: as above.
    """
    options = None if allowed is None else list(allowed)
    what = ("a comma-separated list of " + ", ".join(options) if options is not None
            else "a comma-separated list of names")
    if not isinstance(text, str):
        raise ArgumentTypeError(f"{name} = {text!r} is not a string; allowed: {what}")
    items = [t.strip() for t in text.split(",")]
    if not any(items):
        raise ValueError(f"{name} = {text!r} is empty; allowed: {what}")
    if not all(items):
        raise ValueError(f"{name} = {text!r} has an empty item; allowed: {what}")
    twice = sorted({t for t in items if items.count(t) > 1})
    if twice:
        raise ValueError(f"{name} = {text!r} lists {', '.join(twice)} twice; allowed: {what}, "
                         "each once")
    if options is not None:
        unknown = [t for t in items if t not in options]
        if unknown:
            raise ValueError(f"{name} = {text!r}: unknown {', '.join(map(repr, unknown))}; "
                             f"allowed: {what}")
    return items


def arg_type(convert: Callable[[str], Any], check: Callable[..., Any],
             **bounds: Any) -> Callable[[str], Any]:
    """An ``argparse`` ``type=``: the command-line text through ``convert`` (``int``, ``float``)
    and then ``check(name, value, **bounds)`` (e.g. :func:`finite_float` with ``low=0``); a
    refusal becomes argparse's usage error (``error: argument --x: ...``, exit status 2)."""
    def parse(text: str) -> Any:
        try:
            value = convert(text)
        except ValueError:
            digits = text.strip().lstrip("+-")
            if convert is int and digits.isdigit():  # past Python's 4300-digit limit
                raise argparse.ArgumentTypeError(
                    f"{text[:20]!r}... ({len(digits)} digits) is out of range") from None
            raise argparse.ArgumentTypeError(
                f"{text!r} is not {'an integer' if convert is int else 'a number'}") from None
        try:
            return check("value", value, **bounds)
        except ValueError as exc:
            msg = str(exc)
            if len(text) > 40:  # a number of hundreds of digits: not echoed whole
                msg = msg.replace(repr(value), f"{text[:20]}... ({len(text)} characters)")
            raise argparse.ArgumentTypeError(msg) from None

    parse.__name__ = getattr(convert, "__name__", "value")  # argparse names the type with it
    return parse
