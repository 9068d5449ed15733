"""The fields of IGES records: directory entry fields and free-format parameter records.

A directory entry (IGES 5.3 section 2.2.4.4) is two 80-column records of 8-column
fields, integers right-justified; :func:`_directory_columns` reads the fields of
all entries at once and :func:`_directory_rows` reads them entry by entry, naming
the first faulty field.

A free-format parameter record (section 2.2.3) is a run of parameters separated by
the parameter delimiter and ended by the record delimiter (``,`` and ``;`` unless
the global section names others).  A parameter is blank (defaulted), an integer, a
real (with an ``E`` or Fortran ``D`` exponent) or a Hollerith string ``nH...`` that
may hold either delimiter.  :func:`_fast_record` reads records of numbers only in
bulk; :func:`_read_record` reads any record and names the line of a bad field.
:mod:`scanplan.cad.sections` uses both for the global and the parameter data sections.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from scanplan.errors import IgesError

if TYPE_CHECKING:
    from scanplan.cad.sections import _Notes

_COLUMNS = 80          # an IGES record
_INT_DIGITS = 18       # integers longer than this are out of range (beyond 64 bits)
_INT_RE = re.compile(r"[+-]?[0-9]+")
_REAL_RE = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[EeDd][+-]?[0-9]+)?")
_HOLLERITH_RE = re.compile(r" *([0-9]+)H")
_NON_ASCII_RE = re.compile(r"[\x80-\xff]")
_D_TO_E = str.maketrans("Dd", "Ee")
_BAD = object()        # marks a token that is not a number


@dataclass(frozen=True)
class _Locator:
    """Maps an offset in a section's concatenated data columns to a file line."""

    path: str
    section: str
    first_line: int
    width: int
    entity: int | None = None

    def line(self, offset: int) -> int:
        return self.first_line + max(offset, 0) // self.width

    def error(self, message: str, offset: int) -> IgesError:
        return IgesError(message, path=self.path, section=self.section,
                         line=self.line(offset), entity=self.entity)


class _Unterminated(IgesError):
    """A parameter record that runs off the end of the text it was given."""

    def plain(self) -> IgesError:
        """The same error as a plain IgesError, for the caller."""
        return IgesError(self.message, path=self.path, section=self.section,
                         line=self.line, entity=self.entity)


def _number(token: str) -> object:
    """An IGES integer or real token as int/float, None when blank, _BAD otherwise."""
    text = token.strip(" ")
    if not text:
        return None
    if _INT_RE.fullmatch(text):
        if len(text.lstrip("+-")) > _INT_DIGITS:
            return _BAD
        return int(text)
    if _REAL_RE.fullmatch(text):
        value = float(text.translate(_D_TO_E))
        return value if math.isfinite(value) else _BAD
    return _BAD


def _number_error(token: str) -> str:
    text = token.strip(" ")
    odd = _NON_ASCII_RE.search(text)
    if odd is not None:
        return f"non-ASCII byte 0x{ord(odd.group()):02x} in a number field {text!r}"
    if _INT_RE.fullmatch(text) or _REAL_RE.fullmatch(text):
        return f"number {text[:40]!r} is out of range"
    return f"cannot read {text[:40]!r} as a number (nor a Hollerith string nH...)"


def _decode_text(text: str, notes: _Notes, where: str) -> str:
    """Latin-1 text with non-ASCII bytes decoded as UTF-8 when they form UTF-8."""
    if text.isascii():
        return text
    try:
        decoded = text.encode("latin-1").decode("utf-8")
    except UnicodeDecodeError:
        decoded = text
    notes.add("non-ascii", f"non-ASCII characters in the {where} ({decoded[:30]!r})")
    return decoded


def _read_record(text: str, start: int, pdelim: str, rdelim: str, locator: _Locator,
                 notes: _Notes) -> tuple[list, list[int], int]:
    """Read delimited parameters from ``text[start:]`` up to the record delimiter.

    Returns the values, the offset of each value in ``text`` and the offset of
    the record delimiter.  Hollerith strings ``nH...`` may hold either delimiter.
    """
    values: list = []
    offsets: list[int] = []
    size = len(text)
    index = start
    while True:
        match = _HOLLERITH_RE.match(text, index)
        if match is not None:
            digits = match.group(1)
            begin = match.end()
            count = int(digits) if len(digits) <= 9 else size + 1
            if begin + count > size:
                raise _Unterminated(
                    f"unterminated Hollerith string: {digits[:12]}H announces {count} "
                    f"characters, only {size - begin} follow", path=locator.path,
                    section=locator.section, line=locator.line(match.start(1)),
                    entity=locator.entity)
            values.append(_decode_text(text[begin:begin + count], notes, "strings"))
            offsets.append(match.start(1))
            end = begin + count
            while end < size and text[end] == " ":
                end += 1
            if end >= size:
                raise _Unterminated(f"no record delimiter {rdelim!r} after the string",
                                    path=locator.path, section=locator.section,
                                    line=locator.line(size - 1), entity=locator.entity)
            if text[end] not in (pdelim, rdelim):
                raise locator.error(
                    f"unexpected {text[end]!r} after the string {text[begin:end][:20]!r}"
                    f": expected the delimiter {pdelim!r} or {rdelim!r}", end)
        else:
            p_at, r_at = text.find(pdelim, index), text.find(rdelim, index)
            if r_at < 0 and p_at < 0:
                raise _Unterminated(f"no record delimiter {rdelim!r}: the record is "
                                    f"unterminated", path=locator.path,
                                    section=locator.section,
                                    line=locator.line(size - 1), entity=locator.entity)
            end = r_at if p_at < 0 or 0 <= r_at < p_at else p_at
            value = _number(text[index:end])
            if value is _BAD:
                raise locator.error(_number_error(text[index:end]), index)
            values.append(value)
            offsets.append(index)
        if text[end] == rdelim:
            return values, offsets, end
        index = end + 1


_NUMBER_BYTES = b"0123456789+-.EeDd "   # the bytes of number fields and the blanks around them
_EXPONENTS = str.maketrans("Dde", "EEE")  # every exponent letter as E, for float() and the int test


def _fast_record(text: str, pdelim: str, rdelim: str) -> list | None:
    """The parameters of a record without Hollerith strings, or None to take the slow path.

    Fields are converted as :func:`_number` does: an integer token to int, a real
    (with a point or an exponent) to float, a blank to None.  A record of digits,
    signs, points, exponent letters, blanks and delimiters only is read with one
    ``float`` per field: for such tokens ``float`` accepts exactly ``_INT_RE`` and
    ``_REAL_RE`` with blanks around them, and refuses the rest (a blank field among
    them, which :func:`_field_by_field` reads).  Integers longer than ``_INT_DIGITS``,
    reals that overflow and malformed fields are left to the slow path, which names them.
    """
    head, found, _ = text.partition(rdelim)
    if not found or head.encode("latin-1").translate(None, _NUMBER_BYTES + pdelim.encode("latin-1")):
        return None
    tokens = head.translate(_EXPONENTS).split(pdelim)
    try:
        values = list(map(float, tokens))
    except ValueError:  # a blank or malformed field
        return _field_by_field(tokens)
    if not math.isfinite(sum(values)):
        return _field_by_field(tokens)
    for index in [k for k, token in enumerate(tokens) if "." not in token and "E" not in token]:
        token = tokens[index]
        if len(token) > _INT_DIGITS:
            return _field_by_field(tokens)
        values[index] = int(token)
    return values


def _field_by_field(tokens: list[str]) -> list | None:
    """Number fields (exponents already written ``E``) one by one; None on a bad one."""
    values: list = []
    append = values.append
    for token in tokens:
        token = token.strip(" ")
        if not token:
            append(None)
        elif token.isdigit() or (token[1:].isdigit() and token[0] in "+-"):
            if len(token.lstrip("+-")) > _INT_DIGITS:
                return None
            append(int(token))
        else:
            try:
                value = float(token)
            except ValueError:
                return None
            if not math.isfinite(value):
                return None
            append(value)
    return values


def _field_int(field: str, name: str, path: str, line: int, entity: int) -> int:
    """One directory field as an integer (0 when blank); IgesError naming its line otherwise."""
    text = field.strip(" ")
    if not text:
        return 0
    if text.isdigit() and text.isascii():  # the common case, without the pattern
        return int(text)
    if not _INT_RE.fullmatch(text):
        raise IgesError(f"directory field {name} should be an integer, got {field!r}",
                        path=path, section="D", line=line, entity=entity)
    return int(text)


_DE_NAMES = (
    "entity type", "parameter data", "structure", "line font pattern", "level",
    "view", "transformation matrix", "label display", "status number",
    "entity type (second record)", "line weight", "color", "parameter line count",
    "form", "reserved", "reserved", "entity label", "entity subscript",
)
_DE_INTEGERS = (0, 1, 2, 3, 4, 5, 6, 7, 9, 10, 11, 12, 13, 17)   # fields read as integers
# byte columns of the 8-column fields of an entry's two records laid end to end (160 columns)
_DE_FIELD_COLUMNS = np.array([[(k // 9) * _COLUMNS + (k % 9) * 8 + j for j in range(8)]
                              for k in _DE_INTEGERS])
_DE_STATUS_COLUMNS = np.arange(64, 72)


def _directory_columns(lines: list[str], p_count: int) -> np.ndarray | None:
    """The numbers of every entry, (n, 17) int, or None where any entry has a fault.

    Per entry: the integer fields of ``_DE_INTEGERS`` in order but the second
    record's entity type (13 numbers), then the four two-digit parts of the status
    number.  A fault is what :func:`_directory_rows` raises for: a field that is not
    blank or an optionally signed integer, a status that is not digits and blanks,
    entity types that differ between the two records, parameter lines outside the P
    section.
    """
    if not lines:
        return np.zeros((0, 17), dtype=np.int64)
    raw = np.frombuffer("".join(lines).encode("latin-1"), dtype=np.uint8)
    raw = raw.reshape(len(lines) // 2, 2 * _COLUMNS)
    values, readable = _integer_fields(raw[:, _DE_FIELD_COLUMNS])
    status = raw[:, _DE_STATUS_COLUMNS]
    digits = status - np.uint8(48)          # blanks wrap round to 240
    is_digit = digits <= 9
    if not readable.all() or not (is_digit | (status == 32)).all():
        return None
    entity_type, pointer, count = values[:, 0], values[:, 1], values[:, 11]
    last = pointer + np.maximum(count, 1) - 1
    if (values[:, 8] != entity_type).any() or (pointer < 1).any() or (last > p_count).any():
        return None
    pairs = np.where(is_digit, digits, 0).astype(np.int64)
    return np.column_stack([values[:, :8], values[:, 9:], 10 * pairs[:, 0::2] + pairs[:, 1::2]])


def _integer_fields(cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fixed-width integer fields read at once, as :func:`_field_int` reads one.

    Parameters
    ----------
    cells : (..., width) uint8
        The bytes of each field.

    Returns
    -------
    values : (...) int64
        The integers, 0 for a blank field.
    readable : (...) bool
        Whether the field, blanks stripped, is empty or an optional sign and digits.
    """
    shape = cells.shape[:-1]
    value = np.zeros(shape, dtype=np.int64)
    state = np.zeros(shape, dtype=np.int8)    # 0 leading blanks, 1 sign, 2 digits, 3 trailing blanks
    readable = np.ones(shape, dtype=bool)
    negative = np.zeros(shape, dtype=bool)
    for j in range(cells.shape[-1]):
        byte = cells[..., j]
        digit = byte - np.uint8(48)
        is_digit = digit <= 9
        blank = byte == 32
        sign = (byte == 43) | (byte == 45)
        readable &= (blank & (state != 1)) | (sign & (state == 0)) | (is_digit & (state != 3))
        negative |= byte == 45
        value = np.where(is_digit, 10 * value + digit, value)
        state = np.where(is_digit, 2, np.where(sign, 1, np.where(blank & (state == 2), 3, state)))
    readable &= state != 1
    return np.where(negative, -value, value), readable


def _directory_rows(lines: list[str], first_line: int, p_count: int,
                    path: str) -> list[list[int]]:
    """The rows of :func:`_directory_columns` read entry by entry, raising for the first fault."""
    rows = []
    for index in range(0, len(lines), 2):
        number = index + 1
        line = first_line + index
        one, two = lines[index], lines[index + 1]
        cells = [one[c:c + 8] for c in range(0, 72, 8)] + [two[c:c + 8] for c in range(0, 72, 8)]
        ints = [_field_int(cells[k], _DE_NAMES[k], path, line + k // 9, number)
                for k in _DE_INTEGERS]
        status = cells[8].replace(" ", "0")
        if not (status.isdigit() and status.isascii()):
            raise IgesError(f"directory field status number should be 8 digits, got "
                            f"{cells[8]!r}", path=path, section="D", line=line,
                            entity=number)
        if ints[8] != ints[0]:
            raise IgesError(f"entity type {ints[8]} on the second record disagrees with "
                            f"{ints[0]} on the first", path=path, section="D",
                            line=line + 1, entity=number)
        pointer, count = ints[1], ints[11]
        if not 1 <= pointer <= p_count or pointer + max(count, 1) - 1 > p_count:
            raise IgesError(f"parameter data lines {pointer} to {pointer + max(count, 1) - 1}"
                            f" lie outside the P section (lines 1 to {p_count})",
                            path=path, section="D", line=line, entity=number)
        rows.append(ints[:8] + ints[9:] + [int(status[k:k + 2]) for k in range(0, 8, 2)])
    return rows
