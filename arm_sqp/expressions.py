"""Tiny arithmetic expressions for numbers given as text: ``pi/2``, ``-2*pi/3``, ``1e-3``.

Used by the command line's options and by sweep spec files (nothing is ``eval``-ed).
"""

from __future__ import annotations

import math
import re

from .errors import InputError

_TOKEN = re.compile(
    r"\s*(?:(\d+\.?\d*(?:[eE][+-]?\d+)?|\.\d+(?:[eE][+-]?\d+)?)|([A-Za-z_]\w*)|(.))"
)
_NAMES = {"pi": math.pi}
MAX_NESTING = 100
"""Deepest nesting of parentheses and unary signs :func:`parse_number` accepts."""


def parse_number(text: str) -> float:
    """Evaluate a tiny arithmetic expression: numbers, ``pi``, ``+ - * /``, parentheses.

    ``"pi/2"``, ``"-pi"``, ``"2*pi/3"``, ``"1e-3"`` are accepted; nothing is ``eval``-ed.
    Raises InputError (a ValueError) for anything else and for non-finite results.
    """
    tokens: list[tuple[str, object]] = []
    for m in _TOKEN.finditer(text):
        number, name, other = m.groups()
        if number is not None:
            tokens.append(("num", float(number)))
        elif name is not None:
            if name.lower() in ("nan", "inf", "infinity"):
                raise InputError(f"{text!r} is not a finite number")
            if name.lower() not in _NAMES:
                raise InputError(
                    f"unknown name {name!r} in {text!r}: use numbers, pi, + - * / and parentheses"
                )
            tokens.append(("num", _NAMES[name.lower()]))
        elif other is not None and other.strip():
            if other not in "+-*/()":
                raise InputError(f"unexpected character {other!r} in {text!r}")
            tokens.append(("op", other))
    if not tokens:
        raise InputError(f"empty value {text!r}")
    pos = 0

    def peek():
        return tokens[pos] if pos < len(tokens) else ("end", None)

    def take():
        nonlocal pos
        token = peek()
        pos += 1
        return token

    def expr() -> float:
        value = term()
        while peek() in (("op", "+"), ("op", "-")):
            value = value + term() if take()[1] == "+" else value - term()
        return value

    def term() -> float:
        value = factor()
        while peek() in (("op", "*"), ("op", "/")):
            op = take()[1]
            rhs = factor()
            if op == "/" and rhs == 0:
                raise InputError(f"division by zero in {text!r}")
            value = value * rhs if op == "*" else value / rhs
        return value

    depth = 0

    def factor() -> float:
        nonlocal depth
        depth += 1
        if depth > MAX_NESTING:
            raise InputError(
                f"{text[:40]!r}... nests parentheses or signs deeper than {MAX_NESTING} levels"
            )
        try:
            return _factor()
        finally:
            depth -= 1

    def _factor() -> float:
        token = take()
        if token[0] == "num":
            return float(token[1])
        if token == ("op", "-"):
            return -factor()
        if token == ("op", "+"):
            return factor()
        if token == ("op", "("):
            inner = expr()
            if take() != ("op", ")"):
                raise InputError(f"missing ')' in {text!r}")
            return inner
        raise InputError(f"malformed number {text!r}")

    value = expr()
    if pos != len(tokens):
        raise InputError(f"malformed number {text!r}")
    if not math.isfinite(value):
        raise InputError(f"value {text!r} is not finite")
    return value
