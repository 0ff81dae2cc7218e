"""Numbers as text in bulk: printf's ``%.Nf``, ``%.Ne`` and ``%d`` of whole columns with
numpy, the very characters Python's ``%`` gives each value, at a tenth of its time.

A value's digits are its scaled magnitude rounded to an integer (``_mantissa``). The
scaling by a power of ten is correctly rounded, so its error is below half an ulp: only a
value whose scaled magnitude lies within ``_TIE`` of a half could round the other way, and
those few (about one in a million) take their digits from Python's own formatting. A
column with a value that is not finite, or too large for exact integer digits, or an
exponent of three digits, is formatted by Python value by value. ``rows`` joins formatted
columns into lines of text, a field each, ``sep`` between them.
"""
from __future__ import annotations

import numpy as np

_EXACT = 2.0 ** 52       # scaled magnitudes below this have exact integer digits
_TIE = 1e-6              # |fraction - 1/2| below this: digits from Python's formatting
_PAD = 0                 # a byte that is no character: dropped when the rows are joined
_ZERO = ord("0")


_POW10 = 10.0 ** np.arange(23)     # the powers of ten a double holds exactly


def _scaled(mag: np.ndarray, power: np.ndarray | int) -> np.ndarray:
    """mag * 10**power, correctly rounded (a division for negative powers: 10**-k is
    inexact), for |power| <= 22."""
    power = np.asarray(power)
    up = _POW10[np.minimum(np.abs(power), 22)]
    return np.where(power >= 0, mag * up, mag / up)


def _near_half(scaled: np.ndarray) -> np.ndarray:
    return np.abs(scaled - np.floor(scaled) - 0.5) < _TIE


def _digits(m: np.ndarray, width: int) -> np.ndarray:
    """(n, width) ASCII digits of the non-negative integers ``m``, leading zeros kept."""
    out = np.empty((len(m), width), dtype=np.uint8)
    for k in range(width):            # a scalar divisor each: numpy divides by it fast
        out[:, width - 1 - k] = (m // 10 ** k) % 10 + _ZERO
    return out


def _sign(negative: np.ndarray) -> np.ndarray:
    return np.where(negative, ord("-"), _PAD).astype(np.uint8)[:, None]


def _char(n: int, c: str) -> np.ndarray:
    return np.full((n, 1), ord(c), dtype=np.uint8)


def _python(values: np.ndarray, spec: str) -> np.ndarray:
    """The column formatted by Python value by value, as (n, width) bytes padded on the left."""
    text = [(spec % v).encode() for v in values.tolist()]
    width = max((len(s) for s in text), default=1)
    out = np.full((len(text), width), _PAD, dtype=np.uint8)
    for i, s in enumerate(text):
        out[i, width - len(s):] = np.frombuffer(s, dtype=np.uint8)
    return out


def fixed(values, decimals: int) -> np.ndarray:
    """``"%.{decimals}f" % v`` of each value, as (n, width) bytes (pad bytes on the left)."""
    v = np.asarray(values, dtype=float)
    mag = np.abs(v)
    scaled = _scaled(mag, decimals)
    if not (np.all(np.isfinite(v)) and np.all(scaled < _EXACT)):
        return _python(v, f"%.{decimals}f")
    m = np.rint(scaled).astype(np.int64)
    for i in np.flatnonzero(_near_half(scaled)):
        m[i] = int((f"%.{decimals}f" % mag[i]).replace(".", ""))
    whole = m // 10 ** decimals
    width = len(str(int(whole.max()))) if len(m) else 1
    head = _digits(whole, width)
    head[:, :-1][np.cumsum(head[:, :-1] != _ZERO, axis=1) == 0] = _PAD     # no leading zeros
    parts = [_sign(np.signbit(v)), head]
    if decimals:
        parts += [_char(len(v), "."), _digits(m % 10 ** decimals, decimals)]
    return np.hstack(parts)


def scientific(values, decimals: int) -> np.ndarray:
    """``"%.{decimals}e" % v`` of each value, as (n, width) bytes (pad bytes on the left)."""
    v = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(v)):
        return _python(v, f"%.{decimals}e")
    mag = np.abs(v)
    nonzero = mag > 0
    e = np.where(nonzero, np.floor(np.log10(np.where(nonzero, mag, 1.0))), 0).astype(np.int64)
    if np.any(np.abs(decimals - e) > 21):
        return _python(v, f"%.{decimals}e")
    low, high = 10.0 ** decimals - 0.5, 10.0 ** (decimals + 1) - 0.5
    scaled = _scaled(mag, decimals - e)
    e = e - (nonzero & (scaled < low)) + (scaled >= high)          # log10's last bit, a round-up to 10
    scaled = _scaled(mag, decimals - e)
    if np.any(np.abs(e) > 99) or np.any(np.abs(decimals - e) > 22) or np.any(nonzero & ((scaled < low) | (scaled >= high))):
        return _python(v, f"%.{decimals}e")
    m = np.rint(scaled).astype(np.int64)
    for i in np.flatnonzero(_near_half(scaled)):
        text = f"%.{decimals}e" % mag[i]
        m[i], e[i] = int(text[:text.index("e")].replace(".", "")), int(text[text.index("e") + 1:])
    digits = _digits(m, decimals + 1)
    parts = [_sign(np.signbit(v)), digits[:, :1]]
    if decimals:
        parts += [_char(len(v), "."), digits[:, 1:]]
    exp_sign = np.where(e < 0, ord("-"), ord("+")).astype(np.uint8)[:, None]
    return np.hstack([*parts, _char(len(v), "e"), exp_sign, _digits(np.abs(e), 2)])


def integer(values) -> np.ndarray:
    """``"%d" % v`` of each value (truncated towards zero), as (n, width) bytes."""
    return fixed(np.trunc(np.asarray(values, dtype=float)) + 0.0, 0)     # + 0.0: no "-0"


def rows(columns: list[np.ndarray], sep: str = ",") -> bytes:
    """Lines of text, one a row, the formatted columns' fields joined by ``sep``."""
    n = len(columns[0]) if columns else 0
    if not n:
        return b""
    parts = []
    for k, col in enumerate(columns):
        parts += [col, _char(n, sep if k < len(columns) - 1 else "\n")]
    table = np.hstack(parts).ravel()
    return table[table != _PAD].tobytes()
