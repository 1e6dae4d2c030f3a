"""CSV rows of a stamp and float values, formatted for a whole array at once: the text
``estimate`` writes (``stamp,qx,qy,qz,qw``), byte for byte what Python's formatting gives
row by row, ten times faster (an hour of 100 Hz IMU: 0.6 s of ``%.9f`` calls).

A row is ``format_nanoseconds(ns)`` (:mod:`.timestamps`: sign, whole seconds, ``.``, nine
digits) and each value as ``f"{v:.9f}"``, comma-separated, ending in ``\\n``. ``%.9f`` of a
float64 ``v`` is the exact binary value rounded to 9 decimals (half to even), i.e. the
integer nearest to ``v·10⁹``. Computed in float64, ``r = v·10⁹`` is within half a unit in
its last place of the exact product, so ``rint(r)`` is that integer unless ``r`` lies
within that distance of a half-integer: values with ``|v| < 1000`` whose ``r`` is more
than two units in its last place from a half-integer are formatted here with integer
arithmetic; every other row (a value at or near a tie such as ``1/1024``, large, NaN or
infinite; the stamp −2⁶³) is formatted by Python and put in its place.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .timestamps import NS_PER_S, format_nanoseconds

__all__ = ["format_rows", "format_row"]

_LIMIT = 1000.0     # |v| below this: exact in the integer path
_SEC_DIGITS = 10    # int64 nanoseconds hold at most 9223372036 whole seconds
_INT_DIGITS = 4     # |v| < 1000 rounds to at most 1000.000000000
_FRAC_DIGITS = 9


def format_row(ns: int, values) -> str:
    """One row the plain way (what :func:`format_rows` equals)."""
    return format_nanoseconds(ns) + "".join(f",{float(v):.9f}" for v in values) + "\n"


def _digits(out: np.ndarray, x: np.ndarray) -> None:
    """Write the ASCII digits of the non-negative ``x`` into the rows of ``out``
    ``(width, n)``, zero-padded (one scalar division a digit: numpy divides by a scalar
    without a division instruction, in 32 bits where the values fit)."""
    x = x.astype(np.uint32 if out.shape[0] <= 9 else np.uint64)
    for j in range(out.shape[0] - 1, -1, -1):
        np.remainder(x, 10, out=out[j], casting="unsafe")
        x //= 10
    out += 48


def _leading(keep: np.ndarray, x: np.ndarray) -> None:
    """Clear the rows of ``keep`` ``(width, n)`` that are leading zeros of ``x`` (at least
    one digit stays)."""
    width = keep.shape[0]
    for j in range(width - 1):
        keep[j] = x >= 10 ** (width - 1 - j)


def _number(chars: np.ndarray, keep: np.ndarray, col: int, negative, whole, frac,
            width: int) -> int:
    """``[-]whole.frac`` (``frac`` nine digits) into the rows from ``col`` of ``chars`` /
    ``keep`` (``(columns, n)``: one text column a row); the row after it."""
    chars[col] = ord("-")
    keep[col] = negative
    _digits(chars[col + 1:col + 1 + width], whole)
    _leading(keep[col + 1:col + 1 + width], whole)
    col += 1 + width
    chars[col] = ord(".")
    _digits(chars[col + 1:col + 1 + _FRAC_DIGITS], frac)
    return col + 1 + _FRAC_DIGITS


def format_rows(ns: ArrayLike, values: ArrayLike) -> str:
    """The rows ``stamp,v1,...,vK\\n`` of ``ns`` ``(N,)`` integer nanoseconds and
    ``values`` ``(N, K)`` floats: ``"".join(format_row(n, v) for ...)``, exactly."""
    ns = np.asarray(ns, dtype=np.int64).reshape(-1)
    if ns.size == 0:
        return ""
    v = np.asarray(values, dtype=np.float64).reshape(ns.size, -1)
    # In blocks of rows that stay in the processor's cache.
    return "".join(_block(ns[s:s + _ROWS], v[s:s + _ROWS])
                   for s in range(0, ns.size, _ROWS))


#: Rows formatted at a time (about 6 MB of text).
_ROWS = 1 << 16


def _block(ns: np.ndarray, v: np.ndarray) -> str:
    """:func:`format_rows` of one block."""
    n, k = v.shape
    if n == 0:
        return ""
    with np.errstate(invalid="ignore", over="ignore"):
        r = v * 1e9
        # Within two units in the last place (≤ |r| 2⁻⁵¹) of a half-integer: Python decides.
        near_tie = np.abs(np.abs(r - np.floor(r)) - 0.5) <= np.abs(r) * 2.0 ** -51
        fast = np.isfinite(v) & (np.abs(v) < _LIMIT) & ~near_tie
    slow_row = ~fast.all(axis=1) | (ns == np.iinfo(np.int64).min)
    m = np.rint(np.abs(np.where(fast, r, 0.0))).astype(np.int64).T
    a = np.abs(np.where(slow_row, 0, ns))
    width = (2 + _SEC_DIGITS + _FRAC_DIGITS) + k * (3 + _INT_DIGITS + _FRAC_DIGITS) + 1
    # Built one text column a row (contiguous writes), turned into rows once at the end.
    chars = np.empty((width, n), dtype=np.uint8)
    mask = np.ones((width, n), dtype=bool)
    col = _number(chars, mask, 0, ns < 0, a // NS_PER_S, a % NS_PER_S, _SEC_DIGITS)
    negative = np.signbit(v).T
    for j in range(k):
        chars[col] = ord(",")
        col = _number(chars, mask, col + 1, negative[j], m[j] // NS_PER_S, m[j] % NS_PER_S,
                      _INT_DIGITS)
    chars[col] = ord("\n")
    mask[:, slow_row] = False
    chars, mask = chars.T.copy(), mask.T.copy()
    text = chars[mask].tobytes().decode("ascii")
    slow = np.flatnonzero(slow_row)
    if not slow.size:
        return text
    # Splice the rows Python formats into their places (their fast rows are empty).
    starts = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(mask.sum(axis=1), out=starts[1:])
    parts, prev = [], 0
    for i in slow.tolist():
        parts.append(text[prev:starts[i]])
        parts.append(format_row(int(ns[i]), v[i].tolist()))
        prev = int(starts[i])
    parts.append(text[prev:])
    return "".join(parts)
