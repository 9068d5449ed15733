"""Entity transforms and surface definitions composed once per file: the same answers, warnings and errors on every call."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from scanplan.cad.sections import DirectoryEntry, GlobalSection, IgesFile
from scanplan.cad.surfaces import decode_surface
from scanplan.cad.transforms import _entity_transform, entity_transform
from scanplan.errors import IgesError


def _file(entities: dict[int, tuple]) -> IgesFile:
    """An in-memory file: ``{de: (type, params, form, transform)}``."""
    entries = {
        de: DirectoryEntry(
            number=de, entity_type=t, parameter_pointer=de, structure=0, line_font=0, level=0, view=0,
            transform=tr, label_display=0, blank_status=0, subordinate=0, entity_use=0, hierarchy=0,
            line_weight=0, color=0, parameter_line_count=1, form=form, label="", subscript=0, line=de,
        )
        for de, (t, _, form, tr) in entities.items()
    }
    params = {de: tuple(spec[1]) for de, spec in entities.items()}
    return IgesFile("<memo>", "", GlobalSection(), entries, params, {de: 100 + de for de in entities})


REFLECTION = (1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, -1.0, 5.0)  # det = -1, written as form 0 (a rotation)
TURN = (0.0, -1.0, 0, 1.0, 1.0, 0, 0, 2.0, 0, 0, 1.0, 3.0)


def test_transform_chain_is_composed_once_and_warns_every_time():
    iges = _file({1: (124, REFLECTION, 0, 0), 3: (124, TURN, 0, 1), 5: (116, (0.0, 0.0, 0.0), 0, 3)})
    for _ in range(2):
        with pytest.warns(UserWarning, match="not a rotation"):
            m = entity_transform(iges, 5)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            np.testing.assert_array_equal(m, _entity_transform(iges, 5))
        np.testing.assert_allclose(m[:3, 3], np.array(REFLECTION).reshape(3, 4)[:, :3] @ [1.0, 2.0, 3.0] + [0, 0, 5.0])
        m[:] = 0.0  # the caller's copy: the next call is not affected


def test_transform_failures_are_raised_on_every_call():
    iges = _file({1: (124, TURN, 0, 3), 3: (124, TURN, 0, 1), 5: (116, (0.0, 0.0, 0.0), 0, 1)})
    for _ in range(2):
        with pytest.raises(IgesError, match="cycle"):
            entity_transform(iges, 5)


def test_entities_on_one_124_share_its_chain_and_their_errors_name_each():
    iges = _file({
        1: (124, REFLECTION, 0, 3), 3: (124, TURN, 0, 0),
        5: (116, (0.0, 0.0, 0.0), 0, 1), 7: (116, (1.0, 1.0, 1.0), 0, 1),
        9: (124, TURN, 0, 11), 11: (124, TURN, 0, 9), 13: (116, (0.0, 0.0, 0.0), 0, 9), 15: (116, (0.0,) * 3, 0, 9),
    })
    matrices = []
    for de in (5, 7, 1, 5):
        with pytest.warns(UserWarning, match="DE 1 .* not a rotation"):
            matrices.append(entity_transform(iges, de))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        expect = _entity_transform(iges, 5)
    for m in matrices:
        np.testing.assert_array_equal(m, expect)
    for de in (13, 15, 9, 13):
        with pytest.raises(IgesError, match="cycle") as info:
            entity_transform(iges, de)
        assert info.value.entity == de


def test_surface_definition_is_decoded_once_and_failures_every_time():
    plane = (0.0, 0.0, 1.0, 2.0, 0, 0.0, 0.0, 0.0, 0.0)  # A x + B y + C z = D, unbounded
    iges = _file({1: (108, plane, 0, 0), 3: (108, (0.0, 0.0), 0, 0)})
    first = decode_surface(iges, 1)
    assert decode_surface(iges, 1) is first
    for _ in range(2):
        with pytest.raises(IgesError):
            decode_surface(iges, 3)
