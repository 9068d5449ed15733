"""Tests of the IGES 5.3 file-format reader (scanplan.cad.sections, scanplan.cad.units).

Truth comes from three independent places: the entity counts and unit flags in
the data set's SOURCES.md table, Open CASCADE's IGES reader on the same files,
and small files written here column by column from the IGES 5.3 layout.
"""

from __future__ import annotations

import re
import warnings
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scanplan.cad import records as records_module
from scanplan.cad import sections
from scanplan.cad.sections import IgesFile, IgesWarning, parse_iges, read_iges
from scanplan.cad.units import unit_factor_mm
from scanplan.errors import IgesError

DATA = Path("/work/shared/data/iges")
REAL_FILES = sorted(DATA.glob("**/*.ig*s"))

GLOBAL = (
    "1H,,1H;,4HTEST,8Htest.igs,6HSYSTEM,3H1.0,32,38,6,308,15,4HRECV,1.0,2,2HMM,"
    "1,0.1,15H20240101.120000,0.001,1000.0,6HAUTHOR,3HORG,11,0,15H20240102.130000,"
    "4HAP01;"
)


# --------------------------------------------------------------------------- writer
def _chunks(text: str, width: int) -> list[str]:
    return [text[k:k + width] for k in range(0, len(text), width)] or [""]


def _rec(data: str, letter: str, seq: int, zeros: bool) -> str:
    number = f"{seq:07d}" if zeros else f"{seq:>7d}"
    return f"{data:<72}{letter}{number}"


def build(entities=(), global_text=GLOBAL, start=("hand-made IGES file",), zeros=False,
          newline="\n", final_newline=True, p_width=64):
    """An IGES file as a list of 80-column lines (joined by the caller or here).

    ``entities`` is a sequence of dicts with keys ``type``, ``params`` (the text
    after the entity type number, including the record delimiter) and optional
    DE fields: ``form``, ``status`` (8 chars), ``color``, ``label``,
    ``subscript``, ``transform``, ``count`` (override of the line count),
    ``pointer`` (override), ``type2`` (entity type on the second D record).
    """
    lines = [_rec(text, "S", k + 1, zeros) for k, text in enumerate(start)]
    lines += [_rec(text, "G", k + 1, zeros) for k, text in enumerate(_chunks(global_text, 72))]
    d_lines, p_lines = [], []
    for index, entity in enumerate(entities):
        de = 2 * index + 1
        pd = _chunks(f"{entity['type']}{entity.get('sep', ',')}{entity['params']}", p_width)
        pointer = entity.get("pointer", len(p_lines) + 1)
        count = entity.get("count", len(pd))
        for chunk in pd:
            p_lines.append(_rec(f"{chunk:<64} {de:>7d}", "P", len(p_lines) + 1, zeros))
        one = (f"{entity['type']:>8d}{pointer:>8d}{0:>8d}{0:>8d}{0:>8d}{0:>8d}"
               f"{entity.get('transform', 0):>8d}{0:>8d}{entity.get('status', '00000000'):>8}")
        two = (f"{entity.get('type2', entity['type']):>8d}{0:>8d}{entity.get('color', 0):>8d}"
               f"{count:>8d}{entity.get('form', 0):>8d}{'':>8}{'':>8}"
               f"{entity.get('label', ''):>8}{entity.get('subscript', 0):>8d}")
        d_lines += [_rec(one, "D", de, zeros), _rec(two, "D", de + 1, zeros)]
    lines += d_lines + p_lines
    counts = Counter(line[72] for line in lines)
    term = "".join(f"{letter}{counts[letter]:>7d}" for letter in "SGDP")
    lines.append(_rec(term, "T", 1, zeros))
    text = newline.join(lines)
    return text + newline if final_newline else text


# build([POINT, LINE]) has the lines: S 1, G 2-4, D 5-8 (DE 1 and DE 3), P 9-10, T 11
POINT = {"type": 116, "params": "1.0,2.0,3.0,0;"}
LINE = {"type": 110, "params": "0.,0.,0.,10.,-5.,2.5;"}


def _lines_of(text: str) -> list[str]:
    return text.rstrip("\n").split("\n")


def _error(text, **match) -> IgesError:
    with pytest.raises(IgesError) as info:
        parse_iges(text, path="t.igs")
    err = info.value
    assert type(err) is IgesError                 # no private subclass reaches the caller
    for key, value in match.items():
        assert getattr(err, key) == value, (key, getattr(err, key), str(err))
    assert err.path == "t.igs"
    return err


# ----------------------------------------------------------------- the real files
def _sources_table() -> dict[str, dict[str, str]]:
    rows = [line for line in (DATA / "SOURCES.md").read_text().splitlines()
            if line.startswith("|")]
    header = [cell.strip() for cell in rows[0].strip("|").split("|")]
    table = {}
    for row in rows[2:]:
        cells = [cell.strip() for cell in row.strip("|").split("|")]
        record = dict(zip(header, cells))
        table[record["file"].strip("`")] = record
    return table


SOURCES = _sources_table()


def test_sources_table_lists_every_file():
    assert len(REAL_FILES) == 12
    assert {str(p.relative_to(DATA)) for p in REAL_FILES} == set(SOURCES)


@pytest.mark.parametrize("path", REAL_FILES, ids=lambda p: p.name)
def test_real_file_entity_counts_and_units_match_sources(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IgesWarning)
        iges = read_iges(path)
    record = SOURCES[str(path.relative_to(DATA))]
    expected = Counter({int(k): int(v) for k, v in
                        (pair.split(":") for pair in record["entity counts"].split())})
    assert Counter(e.entity_type for e in iges.entries.values()) == expected
    flag = int(record["units flag"].split("=")[0])
    assert iges.global_section.unit_flag == flag
    assert iges.units[1] == {1: 25.4, 2: 1.0}[flag]
    assert set(iges.parameters) == set(iges.entries) == set(iges.parameter_lines)
    numbers = list(iges.entries)
    assert numbers == list(range(1, 2 * len(numbers), 2))


def _occt_model(path):
    from OCP.IGESControl import IGESControl_Reader

    reader = IGESControl_Reader()
    reader.ReadFile(str(path))
    return reader, reader.IGESModel()      # the model lives only as long as the reader


def _text(handle):
    return "" if handle is None else handle.ToCString()


@pytest.mark.parametrize("path", REAL_FILES, ids=lambda p: p.name)
def test_real_file_agrees_with_open_cascade(path):
    """Directory fields, global values and B-spline / line parameters against OCCT."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IgesWarning)
        iges = read_iges(path)
    _reader, model = _occt_model(path)
    assert model.NbEntities() == len(iges.entries)
    g, og = iges.global_section, model.GlobalSection()
    assert (g.parameter_delimiter, g.record_delimiter) == (og.Separator(), og.EndMark())
    assert g.unit_flag == og.UnitFlag()
    assert g.unit_name == _text(og.UnitName())
    assert g.file_name == _text(og.FileName())
    assert g.created == _text(og.Date())
    assert g.model_scale == pytest.approx(og.Scale())
    assert g.min_resolution == pytest.approx(og.Resolution())
    assert (g.max_coordinate or 0.0) == pytest.approx(og.MaxCoord())
    assert (g.integer_bits, g.iges_version) == (og.IntegerBits(), og.IGESVersion())
    checked = Counter()
    for rank in range(1, model.NbEntities() + 1):
        entity = model.Entity(rank)
        de = iges.entries[model.DNum(entity)]
        assert (de.entity_type, de.form) == (entity.TypeNumber(), entity.FormNumber())
        assert (de.blank_status, de.subordinate, de.entity_use, de.hierarchy) == (
            entity.BlankStatus(), entity.SubordinateStatus(), entity.UseFlag(),
            entity.HierarchyStatus())
        assert de.line_weight == entity.LineWeightNumber()
        if entity.HasTransf():
            assert de.transform == model.DNum(entity.Transf())
        else:
            assert de.transform == 0
        if entity.HasShortLabel():
            assert de.label == entity.ShortLabel().ToCString().strip()
        params = iges.parameters[de.number]
        if de.entity_type == 126:
            k, degree = params[0], params[1]
            assert (k + 1, degree) == (entity.NbPoles(), entity.Degree())
            knots = params[6:6 + k + degree + 2]
            assert knots == pytest.approx([entity.Knot(i) for i in range(-degree, k + 2)])
            base = 6 + k + degree + 2
            assert params[base:base + k + 1] == pytest.approx(
                [entity.Weight(i) for i in range(k + 1)])
            poles = params[base + k + 1:base + 4 * (k + 1)]
            pole = [entity.Pole(i) for i in range(k + 1)]
            assert poles == pytest.approx([c for p in pole for c in (p.X(), p.Y(), p.Z())])
            checked[126] += 1
        elif de.entity_type == 110:
            a, b = entity.StartPoint(), entity.EndPoint()
            assert params[:6] == pytest.approx([a.X(), a.Y(), a.Z(), b.X(), b.Y(), b.Z()])
            checked[110] += 1
    counts = Counter(e.entity_type for e in iges.entries.values())
    assert checked[126] == counts[126] and checked[110] == counts[110]


def test_real_files_specific_facts():
    cube = read_iges(DATA / "gmsh/cube1000.igs")
    assert (cube.global_section.parameter_delimiter,
            cube.global_section.record_delimiter) == (",", ";")
    assert cube.global_section.min_resolution == pytest.approx(0.01)   # written .01D0
    assert cube.global_section.model_scale == 1.0                      # written 1.0D0
    hammer = read_iges(DATA / "occt/hammer.iges")                       # D0000005 style
    assert hammer.entries[5].line == hammer.entries[3].line + 2
    with pytest.warns(IgesWarning, match="non-ASCII"):
        bored = read_iges(DATA / "inventor-eggtol/BoredCube.igs")
    strings = [v for p in bored.parameters.values() for v in p if isinstance(v, str)]
    assert "Sólido1" in strings                                         # 8H counts bytes
    assert read_iges(DATA / "gmsh/model1.igs").units == ("IN", 25.4)


# ------------------------------------------- whole-column reading against one by one
def _split_line_by_line(data: bytes) -> tuple[dict, dict]:
    text = data.decode("latin-1")
    lines = text.split("\n")
    while lines and not lines[-1].strip(" \r"):
        lines.pop()
    notes = sections._Notes("t.igs")
    return sections._sections_line_by_line(lines, "t.igs", notes, True, text.isascii())


@pytest.mark.parametrize("path", REAL_FILES, ids=lambda p: p.name)
def test_real_file_read_at_once_agrees_with_line_by_line(path):
    """Sections, directory rows and number records: the bulk readers give what the careful ones give."""
    data = path.read_bytes()
    quick = sections._well_formed_sections(data)
    careful = _split_line_by_line(data)
    if quick is not None:
        assert quick == careful
    records, first = careful
    d, p_count = records["D"], len(records["P"])
    assert records_module._directory_columns(d, p_count).tolist() == \
        records_module._directory_rows(d, first["D"], p_count, "t.igs")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IgesWarning)
        iges = read_iges(path)
    pdelim = iges.global_section.parameter_delimiter
    rdelim = iges.global_section.record_delimiter
    notes = sections._Notes("t.igs")
    for entry in iges.entries.values():
        begin = entry.parameter_pointer - 1
        text = "".join(line[:64] for line in records["P"][begin:begin + entry.parameter_line_count])
        fast = records_module._fast_record(text, pdelim, rdelim)
        if fast is not None:
            locator = records_module._Locator("t.igs", "P", 1, 64, entry.number)
            slow = records_module._read_record(text, 0, pdelim, rdelim, locator, notes)[0]
            assert [(type(v), v) for v in fast] == [(type(v), v) for v in slow]


def test_sequence_numbers_of_any_padding_are_read_at_once():
    """Blank-padded, zero-padded and partly zero-padded sequence numbers: the whole-column path reads them."""
    lines = _lines_of(build([POINT, LINE]))
    lines[1] = lines[1][:73] + "0000001"
    lines[2] = lines[2][:73] + "    002"
    data = ("\r\n".join(lines) + "\r\n\r\n").encode()
    assert sections._well_formed_sections(data) == _split_line_by_line(data.replace(b"\r", b""))
    assert parse_iges(data).parameters == parse_iges(build([POINT, LINE])).parameters
    lines[3] = lines[3][:73] + "3      "                  # left-aligned: line by line only
    data = "\n".join(lines).encode()
    assert sections._well_formed_sections(data) is None
    assert parse_iges(data).parameters == parse_iges(build([POINT, LINE])).parameters


def test_non_ascii_data_columns_are_read_at_once():
    """Bytes beyond ASCII in strings and start text go the whole-column way; elsewhere line by line."""
    raw = "Sólido1".encode().decode("latin-1")
    text = build([{"type": 406, "params": f"1,{len(raw)}H{raw};"}], start=(f"from {raw}",))
    data = text.encode("latin-1")
    assert sections._well_formed_sections(data) == _split_line_by_line(data)
    lines = _lines_of(text)
    k = next(k for k, line in enumerate(lines) if line[72] == "P")
    lines[k] = lines[k][:66] + "\xe9" + lines[k][67:]     # in the P record's back pointer
    assert sections._well_formed_sections("\n".join(lines).encode("latin-1")) is None
    lines = _lines_of(text)
    lines[k] = lines[k][:60] + "\xe9" + lines[k][61:]     # in its data columns
    assert sections._well_formed_sections("\n".join(lines).encode("latin-1")) is not None


_FIELD_BYTES = st.sampled_from(list(" 0123456789+-x"))


@settings(max_examples=400, deadline=None)
@given(st.lists(st.text(_FIELD_BYTES, min_size=8, max_size=8), min_size=1, max_size=6))
def test_directory_fields_read_at_once_as_one_by_one(fields):
    """_integer_fields reads a field exactly where _field_int does, to the same value."""
    cells = np.frombuffer("".join(fields).encode(), dtype=np.uint8).reshape(len(fields), 8)
    values, readable = records_module._integer_fields(cells)
    for field, value, ok in zip(fields, values.tolist(), readable.tolist()):
        try:
            expected = records_module._field_int(field, "f", "t.igs", 1, 1)
        except IgesError:
            assert not ok, field
        else:
            assert ok and value == expected, field


_TOKENS = st.one_of(
    st.integers(-10**20, 10**20).map(str),
    st.floats(allow_nan=False, allow_infinity=False).map(repr),
    st.sampled_from(["", " ", "1.", ".5", "+.5", "-0", "1D3", "1.5d-2", "2e+300", "1E999",
                     "1.2.3", "1E", "--1", "1 2", " 7 ", "0000000000000000000001", "E5",
                     ".", "+", "1e5", "3HA,B", "1H;", "x"]),
)


@settings(max_examples=400, deadline=None)
@given(st.lists(_TOKENS, min_size=1, max_size=12))
def test_fast_record_reads_what_the_careful_reader_reads(tokens):
    """_fast_record gives _read_record's values (and types), or leaves the record to it."""
    text = ",".join(tokens).replace("inf", "x") + ";"
    fast = records_module._fast_record(text, ",", ";")
    locator = records_module._Locator("t.igs", "P", 1, 64, 1)
    try:
        slow = records_module._read_record(text, 0, ",", ";", locator, sections._Notes("t.igs"))[0]
    except IgesError:
        assert fast is None
    else:
        assert fast is None or [(type(v), v) for v in fast] == [(type(v), v) for v in slow]


# -------------------------------------------------------------- hand-made features
def test_minimal_file_fields():
    text = build([dict(POINT, form=0, status="01010203", color=-7, label="PT  1",
                       subscript=12), LINE])
    iges = parse_iges(text)
    assert isinstance(iges, IgesFile) and iges.path == "<string>"
    assert iges.start == "hand-made IGES file"
    g = iges.global_section
    assert (g.sender_product_id, g.file_name, g.native_system_id) == ("TEST", "test.igs",
                                                                     "SYSTEM")
    assert (g.preprocessor_version, g.integer_bits, g.double_significant) == ("1.0", 32, 15)
    assert (g.receiver_product_id, g.unit_flag, g.unit_name) == ("RECV", 2, "MM")
    assert (g.max_line_width, g.created, g.min_resolution) == (0.1, "20240101.120000", 0.001)
    assert (g.max_coordinate, g.author, g.organization) == (1000.0, "AUTHOR", "ORG")
    assert (g.iges_version, g.drafting_standard) == (11, 0)
    assert (g.modified, g.application_protocol) == ("20240102.130000", "AP01")
    point = iges.entries[1]
    assert (point.entity_type, point.parameter_pointer, point.parameter_line_count) == (116, 1, 1)
    assert (point.blank_status, point.subordinate, point.entity_use, point.hierarchy) == (
        1, 1, 2, 3)
    assert (point.color, point.label, point.subscript, point.line) == (-7, "PT  1", 12, 5)
    assert iges.parameters[1] == (1.0, 2.0, 3.0, 0)
    assert iges.parameters[3] == (0.0, 0.0, 0.0, 10.0, -5.0, 2.5)
    assert iges.parameter_lines == {1: 9, 3: 10}
    assert iges.units == ("MM", 1.0)


def test_default_delimiters_and_defaulted_globals():
    iges = parse_iges(build([POINT], global_text=",,4HTEST,,,,32,38,6,308,15,,,2;"))
    g = iges.global_section
    assert (g.parameter_delimiter, g.record_delimiter) == (",", ";")
    assert g.receiver_product_id == "TEST"          # defaults to the sender's id
    assert (g.model_scale, g.unit_flag, g.unit_name) == (1.0, 2, "")
    assert (g.iges_version, g.max_coordinate, g.modified) == (3, None, None)
    assert iges.parameters[1] == (1.0, 2.0, 3.0, 0)


def test_custom_delimiters_in_global_and_parameters():
    text = build([{"type": 116, "sep": "/", "params": "1.5/2HA;/-3#"}],
                 global_text="1H//1H#/4HTEST/4Ha,b;/6HSYSTEM/3H1.0/32/38/6/308/15#")
    iges = parse_iges(text)
    assert iges.global_section.parameter_delimiter == "/"
    assert iges.global_section.file_name == "a,b;"
    assert iges.parameters[1] == (1.5, "A;", -3)


def test_fortran_and_signed_reals():
    params = "1.0D0,.01D0,-2.5D-3,1.E-06,1E-008,+.5,3.9e-007,7,-0,+12,1.,-.25E+2;"
    iges = parse_iges(build([{"type": 116, "params": params}]))
    values = iges.parameters[1]
    assert values == (1.0, 0.01, -2.5e-3, 1e-6, 1e-8, 0.5, 3.9e-7, 7, 0, 12, 1.0, -25.0)
    assert [type(v) for v in values[7:10]] == [int, int, int]
    assert isinstance(values[10], float)


def test_hollerith_with_delimiters_and_spanning_records():
    long = "x" * 50 + ",;" + "y" * 40
    params = f"3H,;,,,{len(long)}H{long}, 4Hab c ,;"
    iges = parse_iges(build([{"type": 406, "params": params}]))
    assert iges.entries[1].parameter_line_count == 2
    assert iges.parameters[1] == (",;,", None, long, "ab c", None)
    glob = GLOBAL.replace("8Htest.igs", "90H" + "z" * 60 + ",;" + "w" * 28)
    assert parse_iges(build([POINT], global_text=glob)).global_section.file_name == (
        "z" * 60 + ",;" + "w" * 28)


def test_multi_line_record_and_comment_after_record_delimiter():
    coords = ",".join(f"{k}.5" for k in range(40))
    params = f"{coords};  comment after the delimiter 1.2.3 5H"
    iges = parse_iges(build([{"type": 106, "params": params}, POINT]))
    assert iges.entries[1].parameter_line_count > 2
    assert iges.parameters[1] == tuple(k + 0.5 for k in range(40))
    assert iges.parameters[3] == (1.0, 2.0, 3.0, 0)
    assert iges.parameter_lines[3] == iges.parameter_lines[1] + iges.entries[1].parameter_line_count


@pytest.mark.parametrize("zeros", [False, True])
def test_sequence_number_styles(zeros):
    text = build([POINT, LINE], zeros=zeros)
    assert ("P0000002" in text) == zeros
    assert parse_iges(text).parameters[3][3] == 10.0


def test_crlf_trailing_spaces_short_lines_and_no_final_newline():
    reference = parse_iges(build([POINT, LINE]))
    crlf = build([POINT, LINE], newline="\r\n", final_newline=False)
    spaced = "\n".join(line + "   " for line in _lines_of(build([POINT, LINE])))
    assert parse_iges(crlf).parameters == reference.parameters
    assert parse_iges(spaced).parameters == reference.parameters
    lines = _lines_of(build([POINT, LINE]))
    lines[0] = lines[0][:72] + "S1"                    # 74 columns: padded
    with pytest.warns(IgesWarning, match="padded"):
        short = parse_iges("\n".join(lines))
    assert short.parameters == reference.parameters


def test_directory_status_blank_padded_and_negative_pointers():
    iges = parse_iges(build([dict(POINT, status="   10001", color=-3)]))
    entry = iges.entries[1]
    assert (entry.blank_status, entry.subordinate, entry.entity_use, entry.hierarchy) == (
        0, 1, 0, 1)
    assert entry.color == -3


def test_terminate_count_mismatch_warns():
    lines = _lines_of(build([POINT]))
    t = lines.index(next(line for line in lines if line[72:73] == "T"))
    lines[t] = "S      9" + lines[t][8:]
    with pytest.warns(IgesWarning, match="terminate"):
        parse_iges("\n".join(lines))


def test_non_ascii_in_hollerith_is_decoded_with_a_warning():
    name = "Sólido1"
    raw = name.encode().decode("latin-1")            # one column per byte, as in a file
    params = f"1,{len(raw)}H{raw};"
    with pytest.warns(IgesWarning, match="non-ASCII"):
        iges = parse_iges(build([{"type": 406, "params": params}]).encode("latin-1"))
    assert iges.parameters[1] == (1, name)


def test_parameter_line_count_too_small_is_extended_with_a_warning():
    coords = ",".join(f"{k}.25" for k in range(30))
    with pytest.warns(IgesWarning, match="runs past"):
        iges = parse_iges(build([{"type": 106, "params": coords + ";", "count": 1}, POINT]))
    assert iges.parameters[1] == tuple(k + 0.25 for k in range(30))
    assert iges.parameters[3] == (1.0, 2.0, 3.0, 0)


def test_back_pointer_mismatch_warns():
    text = build([POINT, LINE])
    lines = _lines_of(text)
    lines[9] = lines[9][:65] + "      1" + lines[9][72:]
    with pytest.warns(IgesWarning, match="point back"):
        iges = parse_iges("\n".join(lines))
    assert iges.parameters[3][3] == 10.0


def test_byte_order_mark_and_eof_mark_are_ignored():
    data = build([POINT]).encode()
    with pytest.warns(IgesWarning, match="byte-order mark"):
        assert parse_iges(b"\xef\xbb\xbf" + data).parameters[1] == (1.0, 2.0, 3.0, 0)
    with pytest.warns(IgesWarning, match="end-of-file mark"):
        assert parse_iges(data + b"\x1a").parameters[1] == (1.0, 2.0, 3.0, 0)


def test_error_method_locates_entities():
    iges = parse_iges(build([POINT, LINE]), path="f.igs")
    err = iges.error("bad curve", entity=3)
    assert (err.path, err.section, err.line, err.entity) == ("f.igs", "P", 10, 3)
    assert "line 10" in str(err) and "DE 3" in str(err)
    assert iges.error("whole file").line is None


# ------------------------------------------------------------------------- units
@pytest.mark.parametrize("flag,name,factor", [
    (1, "INCH", 25.4), (1, "IN", 25.4), (2, "MM", 1.0), (4, "FT", 304.8),
    (5, "MI", 1609344.0), (6, "M", 1000.0), (7, "KM", 1e6), (8, "MIL", 0.0254),
    (9, "UM", 1e-3), (10, "CM", 10.0), (11, "UIN", 2.54e-5), (2, "", 1.0),
    (3, "INCH", 25.4), (3, "mm", 1.0), (3, "M", 1000.0), (3, " ft ", 304.8),
])
def test_unit_factor(flag, name, factor):
    with warnings.catch_warnings():
        warnings.simplefilter("error", IgesWarning)
        assert unit_factor_mm(flag, name) == pytest.approx(factor, rel=1e-15)


def test_unit_flag_wins_over_name_with_warning():
    with pytest.warns(IgesWarning, match="disagree"):
        assert unit_factor_mm(2, "INCH") == 1.0
    with pytest.warns(IgesWarning, match="not an IGES unit flag"):
        assert unit_factor_mm(0, "CM") == 10.0
    with pytest.raises(IgesError, match="unit flag 3"):
        unit_factor_mm(3, "FURLONG")
    with pytest.raises(IgesError, match="unknown units"):
        unit_factor_mm(12, "")


@pytest.mark.parametrize("flag_name,scale,expected", [
    ("1,4HINCH", "1.0", ("IN", 25.4)),
    ("3,4HINCH", "1.0", ("IN", 25.4)),
    ("3,1HM", "1.0", ("M", 1000.0)),
    ("3,2HMM", "0.5", ("MM", 2.0)),            # model/real = 0.5: a unit stands for 2 mm
    ("10,2HCM", "4.", ("CM", 2.5)),
])
def test_file_units_with_model_scale(flag_name, scale, expected):
    glob = GLOBAL.replace("1.0,2,2HMM", f"{scale},{flag_name}")
    name, factor = parse_iges(build([POINT], global_text=glob)).units
    assert name == expected[0] and factor == pytest.approx(expected[1])


def test_file_unit_errors():
    glob = GLOBAL.replace("1.0,2,2HMM", "1.0,3,6HPARSEC")
    err = _error(build([POINT], global_text=glob), section="G", line=2)
    assert "unit flag 3" in err.message and "PARSEC" in err.message
    glob = GLOBAL.replace("1.0,2,2HMM", "0.0,2,2HMM")
    err = _error(build([POINT], global_text=glob), section="G", line=2)
    assert "scale" in err.message
    glob = GLOBAL.replace("1.0,2,2HMM", "1.0E-320,1,2HIN")   # 25.4 / 1e-320 overflows
    err = _error(build([POINT], global_text=glob), section="G", line=2)
    assert "scale" in err.message
    glob = GLOBAL.replace("1.0,2,2HMM", "1.0,0,4HFOOT")   # unknown flag, known name
    with pytest.warns(IgesWarning, match="not an IGES unit flag"):
        assert parse_iges(build([POINT], global_text=glob)).units == ("FT", 304.8)
    glob = GLOBAL.replace("1.0,2,2HMM", "1.0,2,4HINCH")
    with pytest.warns(IgesWarning, match="disagree"):
        assert parse_iges(build([POINT], global_text=glob)).units == ("MM", 1.0)


# ------------------------------------------------------------------------ errors
def _replace(text: str, line: int, new: str) -> str:
    lines = _lines_of(text)
    lines[line - 1] = new
    return "\n".join(lines)


def test_error_bad_section_letter():
    text = build([POINT])
    lines = _lines_of(text)
    _error(_replace(text, 2, lines[1][:72] + "X" + lines[1][73:]), line=2)


def test_error_out_of_order_sections():
    lines = _lines_of(build([POINT, LINE]))
    d = [k for k, line in enumerate(lines) if line[72:73] == "D"]
    p = [k for k, line in enumerate(lines) if line[72:73] == "P"]
    order = lines[:d[0]] + [lines[p[0]]] + lines[d[0]:p[0]] + lines[p[0] + 1:]
    _error("\n".join(order), line=d[0] + 2, section="D")
    extra = lines[:-1] + [lines[-1], lines[d[0]]]
    _error("\n".join(extra), section="D", line=len(lines) + 1)


def test_error_bad_sequence_numbers():
    text = build([POINT, LINE])
    lines = _lines_of(text)
    _error(_replace(text, 4, lines[3][:73] + "      9"), line=4, section="G")
    _error(_replace(text, 6, lines[5][:73] + "   1 2 "), line=6, section="D")
    _error(_replace(text, 10, lines[9][:73] + "0000003"), line=10, section="P")
    _error(_replace(text, 1, lines[0][:73] + "       "), line=1, section="S")


def test_error_pointer_beyond_the_file():
    err = _error(build([POINT, dict(LINE, pointer=40)]), section="D", line=7, entity=3)
    assert "outside the P section" in err.message
    _error(build([POINT, dict(LINE, count=9)]), section="D", line=7, entity=3)
    _error(build([dict(POINT, pointer=0), LINE]), section="D", line=5, entity=1)


def test_error_parameter_type_differs_from_directory():
    lines = _lines_of(build([POINT, LINE]))
    text = "\n".join(line.replace("110,0.", "126,0.") if line[72:73] == "P" else line
                     for line in lines)
    err = _error(text, section="P", line=10, entity=3)
    assert "126" in err.message and "110" in err.message
    _error(build([dict(POINT, type2=110)]), section="D", line=6, entity=1)


def test_error_odd_number_of_directory_lines():
    lines = _lines_of(build([POINT, LINE]))
    del lines[7]                                        # second record of DE 3
    err = _error("\n".join(lines), section="D", line=7)
    assert "odd number" in err.message


def test_error_unterminated_hollerith():
    err = _error(build([{"type": 406, "params": "1,90Habc;"}]), section="P", line=7,
                 entity=1)
    assert "Hollerith" in err.message
    glob = GLOBAL.replace("8Htest.igs,", "900Htest.igs,")
    _error(build([POINT], global_text=glob), section="G", line=2)


def test_error_unparseable_numbers():
    coords = ",".join(f"{k}.5" for k in range(30)) + ",1.2.3,4.;"
    err = _error(build([{"type": 106, "params": coords}]), section="P", entity=1, line=9)
    assert "1.2.3" in err.message
    for junk in ("NaN", "inf", "1E999", "1_0", "0x10", "9" * 40, "1 2", "--1"):
        _error(build([{"type": 116, "params": f"1.,{junk},0.;"}]), section="P", line=7)
    _error(build([POINT], global_text=GLOBAL.replace(",32,", ",3Z,")), section="G", line=2)


def test_error_no_record_delimiter():
    _error(build([{"type": 116, "params": "1.,2.,3."}]), section="P", line=7, entity=1)


def test_error_non_ascii_bytes():
    lines = [line.encode() for line in _lines_of(build([POINT, LINE]))]

    def with_byte(line, column, byte=b"\xe9"):
        changed = list(lines)
        changed[line - 1] = changed[line - 1][:column - 1] + byte + changed[line - 1][column:]
        return b"\n".join(changed)

    err = _error(with_byte(6, 60), line=6, section="D")            # in a DE field
    assert "non-ASCII byte 0xe9" in err.message
    err = _error(with_byte(10, 2), line=10, section="P", entity=3)  # in a number
    assert "non-ASCII" in err.message
    _error(with_byte(10, 75), line=10, section="P")                # in the sequence number
    _error(with_byte(3, 73), line=3)                               # as the section letter
    _error(with_byte(10, 70, b"\x07"), line=10)                    # a control character
    _error(with_byte(10, 70, b"\t"), line=10)


def test_error_empty_and_truncated_files():
    _error("", line=None)
    _error(" \n  \n")
    text = build([POINT, LINE])
    lines = _lines_of(text)
    err = _error("\n".join(lines[:-2]), section="P", line=len(lines) - 2)
    assert "truncated" in err.message
    err = _error(text[: text.index(lines[5]) + 30], line=6)
    assert "truncated" in err.message
    _error("\n".join(lines[:2]), section="G", line=2)


def test_error_compressed_and_binary_forms():
    lines = _lines_of(build([POINT]))
    err = _error("\n".join([lines[0][:72] + "C      1"] + lines[1:]), line=1)
    assert "compressed" in err.message
    with pytest.raises(IgesError, match="binary"):
        parse_iges(b"B\x00\x00\x01\x02\x03" + bytes(range(256)))


def test_error_bad_delimiters():
    _error(build([POINT], global_text="1H5,1H;,4HTEST;"), section="G", line=2)
    _error(build([POINT], global_text="1H;,,4HTEST;"), section="G")
    _error(build([POINT], global_text="2H,,,4HTEST;"), section="G")
    _error(build([POINT], global_text="1HH,1H;H4HTEST;"), section="G", line=2)


def test_read_iges_missing_file(tmp_path):
    with pytest.raises(IgesError) as info:
        read_iges(tmp_path / "nope.igs")
    assert info.value.path == str(tmp_path / "nope.igs")
    with pytest.raises(IgesError):
        read_iges(tmp_path)
    (tmp_path / "a.igs").write_bytes(build([POINT]).encode())
    assert read_iges(tmp_path / "a.igs").parameters[1] == (1.0, 2.0, 3.0, 0)


def test_str_of_error_names_everything():
    text = build([POINT, LINE])
    lines = _lines_of(text)
    with pytest.raises(IgesError) as info:
        parse_iges(_replace(text, 10, "110,0.,x" + lines[9][8:]), path="part.igs")
    message = str(info.value)
    assert re.search(r"part\.igs, section P, line 10, entity DE 3: ", message)


def test_parse_iges_rejects_non_text():
    with pytest.raises(IgesError, match="expected the IGES text as str, got int"):
        parse_iges(42)
