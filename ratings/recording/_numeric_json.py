r"""Compiled decoding of numeric topics: one pass over the messages, straight into columns.

The telemetry topics (/vehicle/motion, /sim/command, /sim/cues, /sim/actuators) and the
continuous rating hold only numbers, vectors and booleans, which the recorder writes in one
fixed layout, e.g. ``{"t":150.0,"f":[-1.46,-0.22,9.81],...,"section":5}``. For such a topic
the layout is a *template*: literal text between value slots. :class:`NumericTemplate`
compares every message with the template byte by byte and parses each slot — a JSON number
(``-?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?``), ``null`` where the field is nullable,
a non-finite spelling in ``raw`` fields, ``true``/``false`` — in one numba-compiled loop.

It never decides what a message means: anything it does not take for certain (another key
order, whitespace, a value of another type, more than 19 significant digits, a subnormal or
overflowing number, an exponent beyond the fast algorithm's range, the integer ``-0``, a
bound or integrality broken) makes it decline, and msgspec (:mod:`ratings.recording._decode`)
decodes the topic as before, with its checks and error messages. What it accepts equals msgspec's
result bit for bit (``tests/ratings/recording/test_numeric_json.py``: correctly rounded against
``float()`` on random doubles of every exponent, fuzzed messages, recorded trials).

Numbers are converted with the Eisel-Lemire algorithm (D. Lemire, "Number parsing at a
gigabyte per second", Software: Practice and Experience 51(8), 2021), with the 128-bit
powers of five of the fast_float library: correctly rounded (ties to even) for up to 19
significant digits; its rare undecidable case is declined.

Speed: ``benchmarks/reader_bench.py`` and ``docs/recording.md``. The loop is compiled once
per machine on first use (``cache=True`` keeps the machine code in ``__pycache__``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import msgspec
import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.cpython.unsafe.numbers import leading_zeros, trailing_zeros
from numba.extending import intrinsic

from ratings.recording.topics import Field, Topic

__all__ = ["NumericTemplate", "Slots", "joined", "layout_template", "numeric_template"]

_SMALLEST_POWER = -342
_LARGEST_POWER = 308


def _powers_of_five() -> np.ndarray:
    """(651, 2) uint64: 5**q for q in [-342, 308], normalised to 128 bits (high, low word).

    For q >= 0 the truncated value; for q < 0 the 128-bit reciprocal, rounded up for
    q >= -27 (where it is exact enough to be used alone) and truncated below.
    """
    rows = []
    for q in range(_SMALLEST_POWER, 0):
        power5 = 5**-q
        z = power5.bit_length() if power5 & (power5 - 1) else power5.bit_length() - 1
        if q >= -27:
            c = 2 ** (z + 127) // power5 + 1
        else:
            c = 2 ** (2 * z + 128) // power5 + 1
            c >>= max(c.bit_length() - 128, 0)
        rows.append(c)
    for q in range(0, _LARGEST_POWER + 1):
        power5 = 5**q
        shift = power5.bit_length() - 128
        rows.append(power5 >> shift if shift > 0 else power5 << -shift)
    return np.array([(c >> 64, c & (2**64 - 1)) for c in rows], dtype=np.uint64)


_POWERS = _powers_of_five()

_U = np.uint64

NUMBER, NULLABLE, RAW, BOOLEAN, STRING = 0, 1, 2, 3, 4
"""Slot kinds: a finite number; a number or ``null``; a number, ``null`` or a non-finite
spelling (:data:`ratings.recording.topics.NONFINITE_SPELLINGS`); ``true`` or ``false``; a string of
at most 255 printable ASCII characters without escapes."""

_NULL = np.frombuffer(b"null", np.uint8)
_TRUE = np.frombuffer(b"true", np.uint8)
_FALSE = np.frombuffer(b"false", np.uint8)
_SPELLED_NAN = np.frombuffer(b'"NaN"', np.uint8)
_SPELLED_INFINITY = np.frombuffer(b'"Infinity"', np.uint8)
_SPELLED_MINUS_INFINITY = np.frombuffer(b'"-Infinity"', np.uint8)
_NAN_BITS = np.float64(np.nan).view(np.int64)
_INFINITY_BITS = np.float64(np.inf).view(np.int64)
_MINUS_INFINITY_BITS = np.float64(-np.inf).view(np.int64)
_ALL_ONES = _U(0xFFFFFFFFFFFFFFFF)


@intrinsic
def _multiply(typingctx, a, b):
    """Full 128-bit product of two uint64 as (high, low) (one LLVM i128 multiplication)."""
    signature = types.UniTuple(types.uint64, 2)(types.uint64, types.uint64)

    def codegen(context, builder, signature, args):
        wide = ir.IntType(128)
        product = builder.mul(builder.zext(args[0], wide), builder.zext(args[1], wide))
        low = builder.trunc(product, ir.IntType(64))
        high = builder.trunc(builder.lshr(product, ir.Constant(wide, 64)), ir.IntType(64))
        return context.make_tuple(builder, signature.return_type, [high, low])

    return signature, codegen


@numba.njit(cache=True, inline="always")
def _to_bits(q, w, negative, powers):
    """IEEE 754 bits of (-1)**negative * w * 10**q (w > 0), or -1 where it declines."""
    if q < _SMALLEST_POWER or q > _LARGEST_POWER:
        return np.int64(-1)
    lz = np.int64(leading_zeros(w))
    w = w << _U(lz)
    index = q - _SMALLEST_POWER
    high, low = _multiply(w, powers[index, 0])
    if high & _U(0x1FF) == _U(0x1FF):  # 55 bits of precision needed: add the second word
        second_high, _ = _multiply(w, powers[index, 1])
        low = low + second_high
        if second_high > low:
            high = high + _U(1)
    if low == _ALL_ONES and (q < -27 or q > 55):
        return np.int64(-1)  # the approximation cannot decide
    upperbit = np.int64(high >> _U(63))
    shift = _U(upperbit + 9)
    mantissa = high >> shift
    power2 = ((217706 * q) >> 16) + 63 + upperbit - lz + 1023
    if power2 <= 0:
        return np.int64(-1)  # subnormal or zero: left to msgspec
    halfway = low <= _U(1) and -4 <= q <= 23 and mantissa & _U(3) == _U(1)
    if halfway and (mantissa << shift) == high:  # exactly half-way: round to even
        mantissa &= ~_U(1)
    mantissa += mantissa & _U(1)
    mantissa >>= _U(1)
    if mantissa >= _U(1) << _U(53):
        mantissa = _U(1) << _U(52)
        power2 += 1
    mantissa &= ~(_U(1) << _U(52))
    if power2 >= 0x7FF:
        return np.int64(-1)  # overflow: not a finite double
    bits = mantissa | (_U(power2) << _U(52))
    if negative:
        bits |= _U(1) << _U(63)
    return np.int64(bits)


@intrinsic
def _load8(typingctx, data, p):
    """``data[p:p + 8]`` (a uint8 array) as one little-endian uint64: one unaligned load."""
    signature = types.uint64(data, types.intp)

    def codegen(context, builder, signature, args):
        array = context.make_array(signature.args[0])(context, builder, args[0])
        address = builder.gep(array.data, [args[1]])
        return builder.load(builder.bitcast(address, ir.IntType(64).as_pointer()), align=1)

    return signature, codegen


_POWERS_OF_TEN = np.array([10**k for k in range(9)], dtype=np.uint64)


@numba.njit(cache=True, inline="always")
def _digit_run(data, p):
    """(value, count) of the up to 8 ASCII digits at ``data[p:]``, in a few word operations.

    The first non-digit of the 8 bytes is the lowest byte whose ``b + 0x46`` or ``b - 0x30``
    has its top bit set (carries and borrows only run towards later bytes); the digits
    before it, shifted up behind ``'0'`` padding, are summed by SWAR multiplications
    (as in fast_float's ``parse_eight_digits_unrolled``).
    """
    v = _load8(data, p)
    nondigit = ((v + _U(0x4646464646464646)) | (v - _U(0x3030303030303030))) & _U(
        0x8080808080808080
    )
    count = 8 if nondigit == _U(0) else np.int64(trailing_zeros(nondigit)) >> 3
    if count == 0:
        return _U(0), 0
    if count < 8:
        shift = _U(8 * (8 - count))
        v = (v << shift) | (_U(0x3030303030303030) >> _U(8 * count))
    v = v - _U(0x3030303030303030)
    v = v * _U(10) + (v >> _U(8))
    mask = _U(0x000000FF000000FF)
    v = (v & mask) * _U(0x000F424000000064) + ((v >> _U(16)) & mask) * _U(0x0000271000000001)
    return v >> _U(32), count


@numba.njit(cache=True, inline="always")
def _digits(data, p, w, digits):
    """Append the digits at ``data[p:]`` to ``w``; return (w, digits counted, end)."""
    while p + 8 <= data.shape[0]:
        value, count = _digit_run(data, p)
        w = w * _POWERS_OF_TEN[count] + value
        digits += count
        p += count
        if count < 8:
            return w, digits, p
    while _digit(data[p]) <= _U(9):
        w = w * _U(10) + _digit(data[p])
        digits += 1
        p += 1
    return w, digits, p


@numba.njit(cache=True, inline="always")
def _digit(c):
    """Return the value of an ASCII digit byte; 10 or more for any other byte."""
    return _U(c) - _U(48)


@numba.njit(cache=True, inline="always")
def _number(data, p, powers):
    """Parse the JSON number at ``data[p:]``; return (IEEE bits or -1, end position).

    A byte that cannot continue a number must follow in ``data`` (every message ends with
    ``}``), so the loops need no bounds checks.
    """
    negative = data[p] == 45  # '-'
    if negative:
        p += 1
    if _digit(data[p]) > _U(9):
        return np.int64(-1), p
    w = _U(0)
    digits = 0  # significant digits (after leading zeros)
    if data[p] == 48:  # '0' must stand alone
        p += 1
        if _digit(data[p]) <= _U(9):
            return np.int64(-1), p
    else:
        w, digits, p = _digits(data, p, w, digits)
    exponent = 0
    fraction = False
    if data[p] == 46:  # '.'
        fraction = True
        p += 1
        first = p
        if digits == 0:
            while data[p] == 48:  # leading zeros: not significant
                p += 1
        w, digits, p = _digits(data, p, w, digits)
        if p == first:
            return np.int64(-1), p
        exponent = first - p
    if data[p] == 101 or data[p] == 69:  # 'e' or 'E'
        fraction = True
        p += 1
        negative_exponent = data[p] == 45
        if data[p] == 43 or data[p] == 45:
            p += 1
        first = p
        explicit = 0
        while _digit(data[p]) <= _U(9) and p - first < 5:
            explicit = explicit * 10 + np.int64(_digit(data[p]))
            p += 1
        if p == first or _digit(data[p]) <= _U(9):
            return np.int64(-1), p
        exponent += -explicit if negative_exponent else explicit
    if digits > 19:
        return np.int64(-1), p
    if w == _U(0):
        if negative and not fraction:
            return np.int64(-1), p  # msgspec reads the integer -0 as +0.0: left to it
        return (np.int64(1) << np.int64(63)) if negative else np.int64(0), p
    return _to_bits(exponent, w, negative, powers), p


@numba.njit(cache=True, inline="always")
def _word(data, p, stop, word):
    """Whether the bytes ``word`` stand at ``data[p:]``."""
    if p + word.shape[0] > stop:
        return False
    for j in range(word.shape[0]):  # noqa: SIM110  (numba compiles loops, not all())
        if data[p + j] != word[j]:
            return False
    return True


@numba.njit(cache=True, inline="always")
def _string(data, p, stop):
    """Parse the string at ``data[p:]``: (start of its text or -1, its length, end)."""
    if p >= stop or data[p] != 34:  # '"'
        return np.int64(-1), 0, p
    q = p + 1
    while q < stop and data[q] != 34:
        if data[q] == 92 or data[q] < 32 or data[q] >= 128:  # escape, control, non-ASCII
            return np.int64(-1), 0, p
        q += 1
    if q >= stop or q - p - 1 > 255:
        return np.int64(-1), 0, p
    return np.int64(p + 1), q - p - 1, q + 1


@numba.njit(cache=True, inline="always")
def _value(data, p, stop, kind, powers):
    """Parse the slot value at ``data[p:]``: (bits or -1, flag, end).

    The flag is 1 for ``null`` (0 otherwise); for strings, bits and flag are the start
    and length of the text.
    """
    if kind == STRING:
        return _string(data, p, stop)
    if kind == BOOLEAN:
        if _word(data, p, stop, _TRUE):
            return np.int64(1), 0, p + 4
        if _word(data, p, stop, _FALSE):
            return np.int64(0), 0, p + 5
        return np.int64(-1), 0, p
    if kind != NUMBER and _word(data, p, stop, _NULL):
        return _NAN_BITS, 1, p + 4
    if kind == RAW and p < stop and data[p] == 34:  # '"': a spelled non-finite number
        if _word(data, p, stop, _SPELLED_NAN):
            return _NAN_BITS, 0, p + 5
        if _word(data, p, stop, _SPELLED_INFINITY):
            return _INFINITY_BITS, 0, p + 10
        if _word(data, p, stop, _SPELLED_MINUS_INFINITY):
            return _MINUS_INFINITY_BITS, 0, p + 11
        return np.int64(-1), 0, p
    bits, p = _number(data, p, powers)
    return bits, 0, p


@numba.njit(cache=True, nogil=True)
def _decode(data, starts, stops, literals, literal_starts, kinds, out, flags, powers):
    """Fill ``out`` (messages × slots: IEEE bits, booleans 0/1) and ``flags`` (see _value).

    Returns the index of the first message not in the template layout, or -1.
    """
    slots = out.shape[1]
    final = literals[literals.shape[0] - 1]  # every message ends with it: a sentinel
    for m in range(starts.shape[0]):
        p = starts[m]
        stop = stops[m]
        if stop <= p or data[stop - 1] != final:
            return m
        for k in range(slots + 1):
            a = literal_starts[k]
            b = literal_starts[k + 1]
            if p + (b - a) > stop:
                return m
            for j in range(b - a):
                if data[p + j] != literals[a + j]:
                    return m
            p += b - a
            if k == slots:
                break
            bits, flag, p = _value(data, p, stop, kinds[k], powers)
            if bits == -1:
                return m
            out[m, k] = bits
            flags[m, k] = flag
        if p != stop:
            return m
    return -1


@dataclass(frozen=True)
class Slots:
    """The values of every slot of the decoded messages.

    Attributes
    ----------
    values : numpy.ndarray
        (messages, slots) float64: numbers (NaN for ``null``), booleans as 0.0/1.0.
    nulls : numpy.ndarray
        (messages, slots) bool: where a slot holds ``null``.
    strings : dict
        Slot index → the text of every message, for string slots.
    """

    values: np.ndarray
    nulls: np.ndarray
    strings: dict[int, list[str]]


class NumericTemplate:
    """A fixed message layout: literal text around value slots, each of one kind.

    Parameters
    ----------
    pieces : list of bytes
        The literal text before each slot, and after the last (one more than slots).
    kinds : sequence of int
        :data:`NUMBER`, :data:`NULLABLE`, :data:`RAW`, :data:`BOOLEAN` or :data:`STRING`.
    bounds : sequence of (float or None, float or None)
        Inclusive minimum and maximum of each slot's numbers.
    """

    def __init__(self, pieces: list[bytes], kinds: Sequence[int], bounds: Sequence) -> None:
        self._literals = np.frombuffer(b"".join(pieces), dtype=np.uint8)
        self._literal_starts = np.cumsum([0] + [len(p) for p in pieces]).astype(np.int64)
        self._kinds = np.array(kinds, dtype=np.int64)
        self._bounds = tuple(bounds)

    def decode(self, data: np.ndarray, starts: np.ndarray, stops: np.ndarray) -> Slots | None:
        """Decode the messages ``data[starts[i]:stops[i]]``; None if any is declined.

        Parameters
        ----------
        data : numpy.ndarray
            uint8 buffer holding the messages (the joined decompressed chunks).
        starts, stops : numpy.ndarray
            int64 offsets of every message in ``data``.
        """
        data = np.ascontiguousarray(data, dtype=np.uint8)  # _load8 reads 8 bytes at once
        shape = (len(starts), len(self._kinds))
        bits, flags = np.empty(shape, dtype=np.int64), np.empty(shape, dtype=np.uint8)
        declined = _decode(data, starts, stops, self._literals, self._literal_starts,
                           self._kinds, bits, flags, _POWERS)
        if declined != -1:
            return None
        strings = {
            k: _texts(data, bits[:, k], flags[:, k])
            for k in np.flatnonzero(self._kinds == STRING).tolist()
        }
        values = bits.view(np.float64)
        booleans = self._kinds == BOOLEAN
        values[:, booleans] = bits[:, booleans]
        values[:, self._kinds == STRING] = np.nan
        for k, (low, high) in enumerate(self._bounds):
            if (low is not None and (values[:, k] < low).any()) or (
                high is not None and (values[:, k] > high).any()
            ):
                return None
        nulls = flags.view(bool) & (self._kinds != STRING)
        return Slots(values, nulls, strings)


def _texts(data: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> list[str]:
    """Return the ASCII strings ``data[start:start + length]``, gathered at once."""
    width = int(lengths.max()) if len(lengths) else 0
    if width == 0:
        return [""] * len(starts)
    columns = np.arange(width)
    gathered = data[np.minimum(starts[:, None] + columns, len(data) - 1)]
    gathered[columns >= lengths[:, None]] = 0  # shorter strings: padded with NUL (dropped)
    return np.char.decode(gathered.view(f"S{width}").ravel(), "ascii").tolist()


def _slot_kind(leaf: Field) -> int:
    if leaf.kind == "boolean":
        return BOOLEAN
    if leaf.kind == "raw":
        return RAW
    return NULLABLE if leaf.nullable else NUMBER


def _literal_pieces(fields: tuple[Field, ...]) -> list[bytes]:
    """Return the literal text before each slot of a message of ``fields``, and after the last.

    Keys in declaration order, no whitespace: the recorder's encoding (msgspec) of the
    topic's struct.
    """
    pieces: list[bytes] = []
    text = bytearray()

    def slot() -> None:
        pieces.append(bytes(text))
        text.clear()

    def walk(members: tuple[Field, ...]) -> None:
        text.extend(b"{")
        for i, leaf in enumerate(members):
            text.extend(b'%s"%s":' % (b"," if i else b"", leaf.name.encode()))
            if leaf.kind == "object":
                walk(leaf.fields)
            elif leaf.kind == "vector":
                for j in range(len(leaf.components)):
                    text.extend(b"," if j else b"[")
                    slot()
                text.extend(b"]")
            else:
                slot()
        text.extend(b"}")

    walk(fields)
    slot()
    return pieces


def _numeric(fields: tuple[Field, ...]) -> bool:
    return all(
        f.required
        and (
            f.kind in ("number", "integer", "raw", "boolean")
            or (f.kind == "vector" and len(f.components) > 0)
            or (f.kind == "object" and bool(f.fields) and _numeric(f.fields))
        )
        for f in fields
    )


_TEMPLATES: dict[str, NumericTemplate | None] = {}


def numeric_template(topic: Topic) -> NumericTemplate | None:
    """Return the template of a topic of numbers, vectors and booleans only, else None."""
    if topic.name not in _TEMPLATES:
        eligible = not topic.extra_fields and bool(topic.fields) and _numeric(topic.fields)
        _TEMPLATES[topic.name] = (
            NumericTemplate(
                _literal_pieces(topic.fields),
                [_slot_kind(c.field) for c in topic.columns],
                [(c.field.minimum, c.field.maximum) for c in topic.columns],
            )
            if eligible
            else None
        )
    return _TEMPLATES[topic.name]


def layout_template(message: dict[str, Any]) -> NumericTemplate | None:
    """Return the template of messages laid out as ``message`` (decoded JSON), else None.

    For topics with extra fields, whose layout is known only from a message. Numbers
    (including integers), booleans and strings are slots, without bounds (the caller checks
    the declared ones); None for any other value.
    """
    pieces, kinds, text = [], [], b"{"
    for i, (key, value) in enumerate(message.items()):
        if type(value) in (int, float):
            kinds.append(NUMBER)
        elif type(value) is bool:
            kinds.append(BOOLEAN)
        elif type(value) is str:
            kinds.append(STRING)
        else:
            return None
        pieces.append(text + (b"," if i else b"") + msgspec.json.encode(key) + b":")
        text = b""
    return NumericTemplate([*pieces, b"}"], kinds, [(None, None)] * len(kinds)) if kinds else None


def joined(datas: Sequence[bytes]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``datas`` joined into one uint8 buffer, and the start and stop offset of each."""
    sizes = np.array([len(d) for d in datas], dtype=np.int64)
    stops = np.cumsum(sizes)
    return np.frombuffer(b"".join(datas), dtype=np.uint8), stops - sizes, stops
