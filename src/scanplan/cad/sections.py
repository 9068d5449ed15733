"""The IGES 5.3 fixed-format ASCII file: records, sections, directory and parameters.

An IGES file (IGES 5.3, chapter 2) is a sequence of 80-column records.  Column
73 holds the section letter (S start, G global, D directory entry, P parameter
data, T terminate) and columns 74-80 a sequence number that restarts at 1 in
each section.  This module splits a file into its sections, reads the global
parameters (section 2.2.4.3), the two-record directory entries (2.2.4.4) and
the free-format parameter records (2.2.4.5), and hands back an :class:`IgesFile`
whose parameters are plain Python values (the tokens of a record are read by
:mod:`scanplan.cad.records`).  It knows nothing of what an entity means;
``scanplan.cad`` decoders work from here.

Every malformed input raises :class:`scanplan.errors.IgesError` naming the file,
the section, the 1-based line and, where known, the directory-entry number.
Recoverable oddities are reported once per kind with ``warnings.warn`` under the
category :class:`IgesWarning`.

Bytes are read one byte per column (Latin-1), so Hollerith counts count bytes as
the exporters wrote them; non-ASCII bytes are accepted inside Hollerith strings
and in the start section (decoded as UTF-8 where they form valid UTF-8, with a
warning) and rejected everywhere else.
"""

from __future__ import annotations

import hashlib
import os
import re
import warnings
from collections import Counter
from dataclasses import dataclass, fields
from functools import cached_property

import numpy as np

from scanplan.cad.records import (
    _COLUMNS, _HOLLERITH_RE, _NON_ASCII_RE, _decode_text, _directory_columns, _directory_rows, _fast_record,
    _Locator, _read_record, _Unterminated,
)
from scanplan.cad.units import model_to_mm_factor, resolve_unit
from scanplan.errors import IgesError

__all__ = [
    "IgesWarning",
    "DirectoryEntry",
    "GlobalSection",
    "IgesFile",
    "read_iges",
    "parse_iges",
]


class IgesWarning(UserWarning):
    """A recoverable oddity in an IGES file (the file is still read)."""


_SECTIONS = "SGDPT"
_RANKS = {letter: rank for rank, letter in enumerate(_SECTIONS)}
_SEQUENCE_FORMS = ("%7d", "%07d")   # columns 74-80 as writers fill them
_SECTION_NAMES = {
    "S": "start", "G": "global", "D": "directory entry",
    "P": "parameter data", "T": "terminate",
}
_G_WIDTH = 72          # global records: data in columns 1-72
_P_WIDTH = 64          # parameter records: data in columns 1-64, DE pointer in 66-72
_DATA_WIDTH = {"S": _G_WIDTH, "G": _G_WIDTH, "P": _P_WIDTH}   # columns checked for bytes > 127: from here

_CONTROL_RE = re.compile(r"[\x00-\x1f\x7f]")
_FORBIDDEN_DELIMITERS = " 0123456789+-.DEdeH"   # IGES 5.3 section 2.2.2


@dataclass(frozen=True)
class DirectoryEntry:
    """One directory entry (two 80-column D records), IGES 5.3 section 2.2.4.4.

    Blank fields read as 0.  Fields that may point to another entity hold its
    DE number: negated for structure, line_font, level and color (a positive
    value there is a plain number: a pattern, level or colour code), as is for
    view, transform and label_display.

    Attributes
    ----------
    number : int
        DE sequence number of the first record (odd): the entity's id.
    entity_type, form : int
        Fields 1 (and 11) and 15.
    parameter_pointer, parameter_line_count : int
        Fields 2 and 14: first P sequence number and number of P records.
    structure, line_font, level, view, transform, label_display : int
        Fields 3-8; ``transform`` is the DE of the 124 matrix that applies, 0 if none.
    blank_status, subordinate, entity_use, hierarchy : int
        Digits 1-2, 3-4, 5-6 and 7-8 of the status field 9 (blanks read as 0).
        entity_use: 0 geometry, 1 annotation, 2 definition, 3 other, 4 logical,
        5 2D parametric, 6 construction.
    line_weight, color : int
        Fields 12 and 13.
    label : str
        Field 18, blanks stripped.
    subscript : int
        Field 19.
    line : int
        1-based file line of the first record.
    """

    number: int
    entity_type: int
    parameter_pointer: int
    structure: int
    line_font: int
    level: int
    view: int
    transform: int
    label_display: int
    blank_status: int
    subordinate: int
    entity_use: int
    hierarchy: int
    line_weight: int
    color: int
    parameter_line_count: int
    form: int
    label: str
    subscript: int
    line: int

    @classmethod
    def _of_checked_fields(cls, values: dict) -> DirectoryEntry:
        """An entry from all its fields, read and checked by the reader.

        The generated ``__init__`` of a frozen dataclass sets each of the 20 fields
        through ``object.__setattr__`` (about 5 us an entry, as long as the rest of
        reading the directory); these fields go into the instance at once.
        """
        entry = object.__new__(cls)
        entry.__dict__.update(values)
        return entry


@dataclass(frozen=True)
class GlobalSection:
    """The 26 global parameters of IGES 5.3 table 3, with their defaults applied.

    Strings are the Hollerith contents; ``unit_name`` is ``""`` when defaulted;
    ``max_coordinate``, ``modified`` and ``application_protocol`` are None when
    the file does not give them.  ``model_scale`` is the ratio of model space to
    real-world space (see :mod:`scanplan.cad.units`).
    """

    parameter_delimiter: str = ","
    record_delimiter: str = ";"
    sender_product_id: str = ""
    file_name: str = ""
    native_system_id: str = ""
    preprocessor_version: str = ""
    integer_bits: int = 32
    single_max_power: int = 38
    single_significant: int = 6
    double_max_power: int = 308
    double_significant: int = 15
    receiver_product_id: str = ""
    model_scale: float = 1.0
    unit_flag: int = 1
    unit_name: str = ""
    max_line_weight_gradations: int = 1
    max_line_width: float = 0.0
    created: str = ""
    min_resolution: float = 0.0
    max_coordinate: float | None = None
    author: str = ""
    organization: str = ""
    iges_version: int = 3
    drafting_standard: int = 0
    modified: str | None = None
    application_protocol: str | None = None


@dataclass(frozen=True, eq=False)
class IgesFile:
    """A parsed IGES file: start text, global parameters, entries and parameters.

    Attributes
    ----------
    path : str
        The file the data came from (``"<string>"`` for text).
    start : str
        Start-section text, one line per record (columns 1-72, right-stripped).
    global_section : GlobalSection
    entries : dict of int to DirectoryEntry
        By DE number, in file order.
    parameters : dict of int to tuple
        DE number -> the parameter values after the entity type number: int for
        integer tokens, float for real tokens (E or D exponent, or a point), str
        for Hollerith strings, None for defaulted fields.
    parameter_lines : dict of int to int
        DE number -> 1-based file line of its first parameter record.
    sha256 : str
        Hex SHA-256 of the bytes read (of the UTF-8 encoding for text); empty for
        an IgesFile built otherwise.
    """

    path: str
    start: str
    global_section: GlobalSection
    entries: dict[int, DirectoryEntry]
    parameters: dict[int, tuple]
    parameter_lines: dict[int, int]
    sha256: str = ""

    @cached_property
    def decoded(self) -> dict:
        """Memo of decoded entities, filled by the decoders (:mod:`scanplan.cad.curves`).

        Keys are ``(kind, DE number)``; an entity is decoded from the immutable
        parameters once per file, however many faces and passes ask for it.
        """
        return {}

    def error(self, message: str, entity: int | None = None) -> IgesError:
        """An :class:`IgesError` located in this file, for the caller to raise.

        Parameters
        ----------
        message : str
            What is wrong.
        entity : int, optional
            DE number; the error then names the line of the entity's first
            parameter record (or of its directory entry when it has none).
        """
        if entity is None:
            return IgesError(message, path=self.path)
        line = self.parameter_lines.get(entity)
        if line is not None:
            return IgesError(message, path=self.path, section="P", line=line, entity=entity)
        entry = self.entries.get(entity)
        if entry is not None:
            return IgesError(message, path=self.path, section="D", line=entry.line,
                             entity=entity)
        return IgesError(message, path=self.path, entity=entity)

    @cached_property
    def units(self) -> tuple[str, float]:
        """(canonical unit name such as ``"IN"``, mm per model-space unit).

        The factor includes the model scale: real size in mm =
        coordinate * factor (see :func:`scanplan.cad.units.model_to_mm_factor`).
        """
        g = self.global_section
        name, factor, _ = resolve_unit(g.unit_flag, g.unit_name)
        return name, model_to_mm_factor(factor, g.model_scale)


def read_iges(path: str | os.PathLike) -> IgesFile:
    """Read an IGES 5.3 fixed-format ASCII file.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    IgesFile

    Raises
    ------
    IgesError
        For an unreadable or malformed file (and for the compressed and binary
        IGES forms, which are not supported).
    """
    try:
        name = os.fspath(path)
    except TypeError:
        raise IgesError(f"expected a file path, got {type(path).__name__}") from None
    name = name.decode("utf-8", "replace") if isinstance(name, bytes) else name
    try:
        with open(name, "rb") as stream:
            data = stream.read()
    except OSError as exc:
        raise IgesError(f"cannot read the file: {exc.strerror or exc}", path=name) from None
    return _parse_bytes(data, name)


def parse_iges(text: str, path: str = "<string>") -> IgesFile:
    """Parse the text of an IGES 5.3 fixed-format ASCII file.

    Parameters
    ----------
    text : str
        The file's content (bytes are accepted too).  A str is encoded as UTF-8,
        so that columns and Hollerith counts count bytes as in a file.
    path : str
        Name used in error messages.

    Raises
    ------
    IgesError
        For malformed text.
    """
    if isinstance(text, str):
        data = text.encode("utf-8", "surrogatepass")
    elif isinstance(text, (bytes, bytearray, memoryview)):
        data = bytes(text)
    else:
        raise IgesError(f"expected the IGES text as str, got {type(text).__name__}",
                        path=path)
    return _parse_bytes(data, str(path))


class _Notes:
    """Warnings collected during one parse, emitted once per kind at the end."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.first: dict[str, str] = {}
        self.count: Counter[str] = Counter()

    def add(self, kind: str, message: str) -> None:
        self.count[kind] += 1
        self.first.setdefault(kind, message)

    def emit(self) -> None:
        for kind, message in self.first.items():
            more = self.count[kind] - 1
            suffix = f" ({more} more like it)" if more else ""
            warnings.warn(f"{self.path}: {message}{suffix}", IgesWarning, stacklevel=4)


def _parse_bytes(data: bytes, path: str) -> IgesFile:
    notes = _Notes(path)
    records, first = _split_sections(data, path, notes)
    global_section, global_lines = _parse_global(records["G"], first["G"], path, notes)
    entries = _parse_directory(records["D"], first.get("D", 0), len(records["P"]), path)
    parameters, parameter_lines = _parse_parameters(
        entries, records["P"], first.get("P", 0), global_section, path, notes
    )
    _check_terminate(records, first["T"], notes)
    start = "\n".join(_decode_text(line[:_G_WIDTH].rstrip(" "), notes, "start section")
                      for line in records["S"])
    iges = IgesFile(path=path, start=start, global_section=global_section,
                    entries=entries, parameters=parameters,
                    parameter_lines=parameter_lines, sha256=hashlib.sha256(data).hexdigest())
    _check_units(iges, global_lines, first["G"], notes)
    notes.emit()
    return iges


def _split_sections(data: bytes, path: str, notes: _Notes
                    ) -> tuple[dict[str, list[str]], dict[str, int]]:
    """Split the file into 80-column records per section, checking letters and sequence.

    Returns the records of each section (padded to 80 columns) and the 1-based
    file line of each present section's first record.
    """
    if data.startswith(b"\xef\xbb\xbf"):
        notes.add("bom", "a UTF-8 byte-order mark before the first record is ignored")
        data = data[3:]
    if data.rstrip(b"\r\n").endswith(b"\x1a"):
        notes.add("eof", "an end-of-file mark (0x1a) after the last record is ignored")
        data = data.rstrip(b"\r\n")[:-1]
    if not data.strip():
        raise IgesError("empty file", path=path)
    quick = _well_formed_sections(data)
    if quick is None:
        text = data.decode("latin-1")
        lines = text.split("\n") if "\n" in text else text.split("\r")
        while lines and not lines[-1].strip(" \r"):
            lines.pop()
        _reject_other_forms(data, lines[0], path)
        # without control characters besides the line ends, a record of exactly 80 columns
        # needs no _fixed_width; without any non-ASCII byte none needs the column search
        plain = _CONTROL_RE.search(text.replace("\r\n", "").replace("\n", "")) is None
        records, first = _sections_line_by_line(lines, path, notes, plain, text.isascii())
        if "T" not in first:
            last = _SECTIONS[max(_RANKS[letter] for letter in first)]
            raise IgesError(f"truncated file: it ends in the {_SECTION_NAMES[last]} "
                            f"section without a terminate record", path=path, section=last,
                            line=len(lines))
    else:
        records, first = quick
    if "S" not in first:
        notes.add("no-start", "no start section")
    if len(records["D"]) % 2:
        raise IgesError(f"odd number of directory entry records ({len(records['D'])}): "
                        f"each entry takes two", path=path, section="D",
                        line=first["D"] + len(records["D"]) - 1)
    return records, first


_SECTION_ORDER_RE = re.compile("(S*)(G+)(D*)(P*)(T)")
_CONTROL_BYTES = bytes(range(32)) + b"\x7f"
_SEQUENCE_POWERS = 10 ** np.arange(6, -1, -1)   # columns 74-80 as decimal digits
_COLUMN_NUMBERS = np.arange(_COLUMNS)
_DATA_WIDTH_OF_LETTER = np.zeros(256, dtype=int)   # _DATA_WIDTH by the byte in column 73
_DATA_WIDTH_OF_LETTER[[ord(letter) for letter in _DATA_WIDTH]] = list(_DATA_WIDTH.values())


def _well_formed_sections(data: bytes) -> tuple[dict[str, list[str]], dict[str, int]] | None:
    """The records of a file whose every line is well formed, or None for the line-by-line path.

    Well formed: no control characters, bytes beyond ASCII only in the data columns
    of the start, global and parameter sections, every record of 80 columns ended
    by the same line end (LF or CR LF; the last record may lack it, empty lines may
    follow it), the section letters in the order S, G, D, P and one T at the end, and
    each section's sequence numbers 1, 2, ... right-aligned (blank or zero padded).
    With records at a fixed stride the checks run on whole columns at once.  Anything
    else goes line by line (:func:`_sections_line_by_line`), which accepts these files
    too and reports the first fault of the others (the compressed and binary forms
    among them: neither passes these checks).
    """
    eol = b"\r\n" if data[_COLUMNS:_COLUMNS + 2] == b"\r\n" else b"\n"
    data = data.rstrip(b"\r\n") + eol   # empty lines after the last record are ignored
    stride = _COLUMNS + len(eol)
    count = len(data) // stride
    if len(data) != count * stride or data[_COLUMNS::stride] != eol[:1] * count \
            or data[stride - 1::stride] != b"\n" * count \
            or len(data) - len(data.translate(None, _CONTROL_BYTES)) != count * len(eol):
        return None
    text = data.decode("latin-1")
    order = _SECTION_ORDER_RE.fullmatch(text[72::stride])
    if order is None:
        return None
    table = np.frombuffer(data, dtype=np.uint8).reshape(count, stride)
    if not data.isascii():
        widths = _DATA_WIDTH_OF_LETTER[table[:, 72]]
        if ((table[:, :_COLUMNS] > 127) & (_COLUMN_NUMBERS >= widths[:, None])).any():
            return None
    columns = table[:, 73:80]
    digits = columns - np.uint8(48)         # blanks wrap round to 240
    is_digit = digits <= 9
    if not (is_digit | (columns == 32)).all() or not is_digit[:, -1].all() \
            or (is_digit[:, :-1] & ~is_digit[:, 1:]).any():   # a blank after a digit
        return None
    sequence = np.where(is_digit, digits, 0) @ _SEQUENCE_POWERS
    lines = text.split(eol.decode("latin-1"))
    records: dict[str, list[str]] = {letter: [] for letter in _SECTIONS}
    first: dict[str, int] = {}
    for group, letter in enumerate(_SECTIONS, start=1):
        start, stop = order.span(group)
        if start == stop:
            continue
        if not np.array_equal(sequence[start:stop], np.arange(1, stop - start + 1)):
            return None
        records[letter] = lines[start:stop]
        first[letter] = start + 1
    return records, first


def _sections_line_by_line(lines: list[str], path: str, notes: _Notes, plain: bool, ascii_text: bool
                           ) -> tuple[dict[str, list[str]], dict[str, int]]:
    """Records and first lines of the sections, checking every line in order."""
    records: dict[str, list[str]] = {letter: [] for letter in _SECTIONS}
    first: dict[str, int] = {}
    order = -1
    for index, raw in enumerate(lines):
        number = index + 1
        if plain and (len(raw) == _COLUMNS or (len(raw) == _COLUMNS + 1 and raw[-1] == "\r")):
            line = raw[:_COLUMNS]
        else:
            line = _fixed_width(raw, number, path, notes, last=number == len(lines))
        letter = line[72]
        if letter not in _SECTIONS:
            shown = f"byte 0x{ord(letter):02x}" if ord(letter) > 126 else repr(letter)
            raise IgesError(
                f"bad section letter {shown} in column 73: expected one of S, G, D, P, T",
                path=path, line=number,
            )
        rank = _RANKS[letter]
        if rank < order or (letter == "T" and records["T"]):
            what = "a second terminate record" if rank == order else (
                f"a {_SECTION_NAMES[letter]} record after the "
                f"{_SECTION_NAMES[_SECTIONS[order]]} section")
            raise IgesError(f"{what}: sections must come in the order S, G, D, P, T "
                            f"and end with one T record", path=path, section=letter,
                            line=number)
        if rank > order:
            if rank >= 2 and "G" not in first:
                raise IgesError(f"no global section before the "
                                f"{_SECTION_NAMES[letter]} section", path=path,
                                section=letter, line=number)
            first[letter] = number
            order = rank
        odd = None if ascii_text else _NON_ASCII_RE.search(line, _DATA_WIDTH.get(letter, 0))
        if odd is not None:
            raise IgesError(f"non-ASCII byte 0x{ord(odd.group()):02x} in column "
                            f"{odd.start() + 1}", path=path, section=letter, line=number)
        expected = len(records[letter]) + 1
        sequence = line[73:80]
        if sequence == _SEQUENCE_FORMS[0] % expected or sequence == _SEQUENCE_FORMS[1] % expected:
            pass  # "      5" or "0000005", the usual forms
        elif not ((sequence := sequence.strip(" ")).isdigit() and sequence.isascii()
                  and int(sequence) == expected):
            raise IgesError(f"bad sequence number {line[73:80]!r} in columns 74-80: "
                            f"expected {expected}", path=path, section=letter, line=number)
        records[letter].append(line)
    return records, first


def _reject_other_forms(data: bytes, first_line: str, path: str) -> None:
    """Reject the compressed ASCII and binary IGES forms (IGES 5.3 appendices B, C)."""
    head = first_line.rstrip("\r")
    if len(head) >= 73 and head[72] == "C":
        raise IgesError("compressed ASCII IGES form (flag record 'C' in column 73) is "
                        "not supported: convert the file to the fixed 80-column form",
                        path=path, section="C", line=1)
    binary_start = data[:1] == b"B" and (len(head) < 73 or head[72] not in _SECTIONS)
    if binary_start or b"\x00" in data[:_COLUMNS]:
        raise IgesError("binary IGES form (or not an IGES text file) is not supported: "
                        "convert the file to the fixed 80-column ASCII form",
                        path=path, line=1)


def _fixed_width(raw: str, number: int, path: str, notes: _Notes, last: bool) -> str:
    """One record padded or cut to 80 columns; rejects control characters."""
    line = raw[:-1] if raw.endswith("\r") else raw
    if len(line) > _COLUMNS:
        if line[_COLUMNS:].strip(" "):
            raise IgesError(f"record has {len(line)} columns: expected 80", path=path,
                            line=number)
        line = line[:_COLUMNS]
    bad = _CONTROL_RE.search(line)
    if bad is not None:
        raise IgesError(f"control character 0x{ord(bad.group()):02x} in column "
                        f"{bad.start() + 1}", path=path, line=number)
    if len(line) < _COLUMNS:
        if len(line) <= 72:
            what = "truncated file: the last record" if last else "record"
            raise IgesError(f"{what} has only {len(line)} columns: the section letter "
                            f"belongs in column 73", path=path, line=number)
        notes.add("short", f"line {number} has {len(line)} columns (padded to 80)")
        line = line.ljust(_COLUMNS)
    return line


def _parse_global(lines: list[str], first_line: int, path: str,
                  notes: _Notes) -> tuple[GlobalSection, dict[str, int]]:
    """The global section (IGES 5.3 section 2.2.4.3) with defaults applied.

    Also returns the file line of each parameter the file gives, by field name.
    """
    text = "".join(line[:_G_WIDTH] for line in lines)
    locator = _Locator(path, "G", first_line, _G_WIDTH)
    index = len(text) - len(text.lstrip(" "))
    if index >= len(text):
        raise locator.error("empty global section", 0)
    pdelim, index, ended = _global_delimiter(text, index, ",", None, locator)
    rdelim = ";"
    if not ended:
        rdelim, index, ended = _global_delimiter(text, index, ";", pdelim, locator)
    if pdelim == rdelim:
        raise locator.error(f"parameter and record delimiters are both {pdelim!r}", 0)
    values: list = []
    offsets: list[int] = []
    if not ended:
        try:
            values, offsets, end = _read_record(text, index, pdelim, rdelim, locator, notes)
        except _Unterminated as exc:
            raise exc.plain() from None
        if text[end + 1:].strip(" "):
            notes.add("global-tail", "text after the global record delimiter is ignored")
    specs = fields(GlobalSection)[2:]
    if len(values) > len(specs):
        notes.add("global-extra", f"{len(values) - len(specs)} global parameters "
                                  f"beyond the 26 of IGES 5.3 are ignored")
    chosen: dict[str, object] = {"parameter_delimiter": pdelim, "record_delimiter": rdelim}
    where: dict[str, int] = {}
    for spec, value, offset in zip(specs, values, offsets):
        where[spec.name] = locator.line(offset)
        if value is not None:
            chosen[spec.name] = _global_value(spec.name, spec.type, value,
                                              locator, offset, notes)
    if "receiver_product_id" not in chosen and "sender_product_id" in chosen:
        chosen["receiver_product_id"] = chosen["sender_product_id"]
    return GlobalSection(**chosen), where


def _global_delimiter(text: str, index: int, default: str, pdelim: str | None,
                      locator: _Locator) -> tuple[str, int, bool]:
    """Global parameter 1 or 2: a ``1Hc`` string or defaulted.

    Returns the delimiter, the offset after the parameter's delimiter, and
    whether the global record ended there.  ``pdelim`` is None while reading
    parameter 1 (the delimiter that follows is then the one just defined).
    """
    size = len(text)
    while index < size and text[index] == " ":
        index += 1
    which = "parameter" if pdelim is None else "record"
    if index >= size:
        raise locator.error(f"global section ends before the {which} delimiter", index)
    separator = default if pdelim is None else pdelim
    if text[index] == separator:
        return default, index + 1, False
    if pdelim is not None and text[index] == default:
        return default, index + 1, True
    match = _HOLLERITH_RE.match(text, index)
    if match is None or match.group(1).lstrip("0") != "1" or match.end() >= size:
        raise locator.error(f"global parameter {1 if pdelim is None else 2} ({which} "
                            f"delimiter) must be defaulted or a 1H string, got "
                            f"{text[index:index + 8]!r}", index)
    delimiter = text[match.end()]
    if delimiter in _FORBIDDEN_DELIMITERS or not delimiter.isascii() \
            or not delimiter.isprintable():
        raise locator.error(f"{delimiter!r} cannot be a delimiter", index)
    after = match.end() + 1
    while after < size and text[after] == " ":
        after += 1
    follow = delimiter if pdelim is None else pdelim
    if after < size and text[after] == follow:
        return delimiter, after + 1, False
    if pdelim is not None and after < size and text[after] == delimiter:
        return delimiter, after + 1, True
    raise locator.error(f"global {which} delimiter {delimiter!r} is not followed by "
                        f"the parameter delimiter {follow!r}", after)


def _global_value(name: str, kind: str, value: object, locator: _Locator, offset: int,
                  notes: _Notes) -> object:
    """A global parameter converted to its declared type (expected-versus-got errors)."""
    if kind.startswith("str"):
        if isinstance(value, str):
            return value
        notes.add("global-type", f"global {name} should be a string, got {value!r}")
        return str(value)
    if isinstance(value, str):
        raise locator.error(f"global {name} should be a number, got the string "
                            f"{value[:20]!r}", offset)
    if kind == "int":
        if isinstance(value, float):
            if not value.is_integer():
                raise locator.error(f"global {name} should be an integer, got {value!r}",
                                    offset)
            notes.add("global-type", f"global {name} should be an integer, got {value!r}")
            return int(value)
        return value
    return float(value)


def _parse_directory(lines: list[str], first_line: int, p_count: int,
                     path: str) -> dict[int, DirectoryEntry]:
    """Directory entries (IGES 5.3 section 2.2.4.4), two records each.

    The fields of all entries are read at once (:func:`_directory_columns`); where
    any entry has a fault, :func:`_directory_rows` reads them one by one and names
    the first faulty one.
    """
    columns = _directory_columns(lines, p_count)
    rows = _directory_rows(lines, first_line, p_count, path) if columns is None else columns.tolist()
    labels = [two[56:64].strip(" ") for two in lines[1::2]]
    entries: dict[int, DirectoryEntry] = {}
    for index, (row, label) in enumerate(zip(rows, labels)):
        number = 2 * index + 1
        entries[number] = DirectoryEntry._of_checked_fields(
            dict(zip(_ROW_FIELDS, row), number=number, label=label, line=first_line + 2 * index))
    return entries


# the DirectoryEntry fields of a row of _directory_columns, in its order
_ROW_FIELDS = (
    "entity_type", "parameter_pointer", "structure", "line_font", "level", "view",
    "transform", "label_display", "line_weight", "color", "parameter_line_count", "form",
    "subscript", "blank_status", "subordinate", "entity_use", "hierarchy",
)


def _parse_parameters(entries: dict[int, DirectoryEntry], lines: list[str],
                      first_line: int, global_section: GlobalSection, path: str,
                      notes: _Notes) -> tuple[dict[int, tuple], dict[int, int]]:
    """The parameter record of every entry (IGES 5.3 section 2.2.4.5).

    Each record is read from its lines' data columns (1-64) with :func:`_fast_record`,
    or :func:`_record_values` where that declines; the back pointers in columns
    65-72 are compared for all its lines at once, and line by line only where they
    differ from what writers put there.
    """
    pdelim = global_section.parameter_delimiter
    rdelim = global_section.record_delimiter
    data = "".join([line[:_P_WIDTH] for line in lines])
    pointers = "".join([line[_P_WIDTH:72] for line in lines])
    parameters: dict[int, tuple] = {}
    parameter_lines: dict[int, int] = {}
    for number, entry in entries.items():
        begin = entry.parameter_pointer - 1
        stop = begin + max(entry.parameter_line_count, 1)
        if entry.parameter_line_count < 1:
            notes.add("line-count", f"DE {number} gives parameter line count "
                                    f"{entry.parameter_line_count}")
        values = _fast_record(data[begin * _P_WIDTH:stop * _P_WIDTH], pdelim, rdelim)
        if values is None:
            values, stop = _record_values(data, lines, begin, stop, entry, first_line,
                                          global_section, path, notes)
        field = pointers[8 * begin:8 * stop]
        # columns 65-72 as writers fill them: blank or zero padded
        if field != ("%8d" % number) * (stop - begin) and field != (" %07d" % number) * (stop - begin):
            _check_back_pointers(lines, begin, stop, number, first_line, notes)
        kind = values[0]
        if kind != entry.entity_type or not isinstance(kind, int):
            raise IgesError(f"parameter record starts with entity type {kind!r}, its "
                            f"directory entry says {entry.entity_type}", path=path,
                            section="P", line=first_line + begin, entity=number)
        parameters[number] = tuple(values[1:])
        parameter_lines[number] = first_line + begin
    return parameters, parameter_lines


def _record_values(data: str, lines: list[str], begin: int, stop: int, entry: DirectoryEntry,
                   first_line: int, global_section: GlobalSection, path: str,
                   notes: _Notes) -> tuple[list, int]:
    """One parameter record read by :func:`_read_record`, and the line after its last.

    ``data`` holds the data columns of all P records; the record is expected on
    lines ``begin`` to ``stop - 1`` (0-based in the P section).  One that runs past
    them goes on over the lines that still point back to its entry (with a note).
    """
    number = entry.number
    locator = _Locator(path, "P", first_line + begin, _P_WIDTH, number)
    while True:
        text = data[begin * _P_WIDTH:stop * _P_WIDTH]
        try:
            values = _read_record(text, 0, global_section.parameter_delimiter,
                                  global_section.record_delimiter, locator, notes)[0]
            return values, stop
        except _Unterminated as exc:
            more = stop
            while more < len(lines) and _back_pointer(lines[more]) == number:
                more += 1
            if more == stop:
                raise exc.plain() from None
            notes.add("line-count", f"DE {number}'s parameter record runs past its "
                                    f"{entry.parameter_line_count} lines")
            stop = more


def _check_back_pointers(lines: list[str], begin: int, stop: int, number: int,
                         first_line: int, notes: _Notes) -> None:
    """Note the lines ``begin`` to ``stop - 1`` whose columns 65-72 do not point back to DE ``number``."""
    for offset, line in enumerate(lines[begin:stop]):
        if _back_pointer(line) != number:
            notes.add("back-pointer", f"line {first_line + begin + offset}: columns "
                                      f"66-72 {line[65:72]!r} do not point back to "
                                      f"DE {number}")


def _back_pointer(line: str) -> int | None:
    text = line[_P_WIDTH:72].strip(" ")
    return int(text) if text.isdigit() and text.isascii() else None


def _check_terminate(records: dict[str, list[str]], line: int, notes: _Notes) -> None:
    """Compare the terminate record's counts with the sections (warn on mismatch)."""
    record = records["T"][0]
    for k, letter in enumerate("SGDP"):
        cell = record[8 * k:8 * k + 8]
        count = cell[1:].strip(" ")
        actual = len(records[letter])
        if cell[0] != letter or not (count.isdigit() and count.isascii()) \
                or int(count) != actual:
            notes.add("terminate", f"line {line}: terminate record field {cell!r} does "
                                   f"not match the {actual} {letter} records")


def _check_units(iges: IgesFile, where: dict[str, int], first_line: int,
                 notes: _Notes) -> None:
    """Resolve the units once at parse time, so that bad units fail the read."""
    g = iges.global_section
    try:
        _, factor, note = resolve_unit(g.unit_flag, g.unit_name)
    except IgesError as exc:
        line = where.get("unit_flag", first_line)
        raise IgesError(exc.message, path=iges.path, section="G", line=line) from None
    try:
        model_to_mm_factor(factor, g.model_scale)
    except IgesError as exc:
        line = where.get("model_scale", first_line)
        raise IgesError(exc.message, path=iges.path, section="G", line=line) from None
    if note is not None:
        notes.add("units", note)
