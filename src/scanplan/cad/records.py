"""Free-format parameter records (IGES 5.3 section 2.2.3): numbers, strings, delimiters.

A record is a run of parameters separated by the parameter delimiter and ended by
the record delimiter (``,`` and ``;`` unless the global section names others).  A
parameter is blank (defaulted), an integer, a real (with an ``E`` or Fortran ``D``
exponent) or a Hollerith string ``nH...`` that may hold either delimiter.
:func:`_fast_record` reads records of numbers only in bulk; :func:`_read_record`
reads any record and names the line of a bad field.  :mod:`scanplan.cad.sections`
uses both for the global and the parameter data sections.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import TYPE_CHECKING

from scanplan.errors import IgesError

if TYPE_CHECKING:
    from scanplan.cad.sections import _Notes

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


_NUMBER_FIELD = r" *(?:[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[EeDd][+-]?[0-9]+)?)? *"  # blank, _INT_RE or _REAL_RE
_RECORD_PATTERNS: dict[str, re.Pattern] = {}


def _record_pattern(pdelim: str) -> re.Pattern:
    """A record body of number fields (or blanks) separated by ``pdelim``, as one pattern."""
    pattern = _RECORD_PATTERNS.get(pdelim)
    if pattern is None:
        pattern = re.compile(f"{_NUMBER_FIELD}(?:{re.escape(pdelim)}{_NUMBER_FIELD})*")
        _RECORD_PATTERNS[pdelim] = pattern
    return pattern


def _fast_record(text: str, pdelim: str, rdelim: str) -> list | None:
    """The parameters of a record without Hollerith strings, or None to take the slow path.

    One pattern match checks that every field is blank, an integer (``_INT_RE``) or a
    real (``_REAL_RE``); the fields are then converted as :func:`_number` does: an
    integer token to int, any other to float, a blank to None.  Without blank fields
    all tokens go through ``float`` at once and the integer ones are converted again.
    Integers longer than ``_INT_DIGITS`` and reals that overflow are left to the slow
    path, which names them.
    """
    head, found, _ = text.partition(rdelim)
    if not found or "H" in head or _record_pattern(pdelim).fullmatch(head) is None:
        return None
    tokens = head.translate(_D_TO_E).split(pdelim)
    try:
        floats = list(map(float, tokens))  # float() skips the spaces around a number
    except ValueError:  # a blank field
        return _field_by_field(tokens)
    if not math.isfinite(sum(floats)):
        return _field_by_field(tokens)
    values = [
        f if ("." in tok or "E" in tok or "e" in tok) else (int(tok) if len(tok) <= _INT_DIGITS else _BAD)
        for tok, f in zip(tokens, floats)
    ]
    return _field_by_field(tokens) if _BAD in values else values


def _field_by_field(tokens: list[str]) -> list | None:
    """Matched number fields (``D`` exponents already written ``E``) one by one; None on a bad one."""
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
            value = float(token)
            if not math.isfinite(value):
                return None
            append(value)
    return values
