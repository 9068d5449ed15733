"""Model-space boundaries discretized and projected ahead for the whole file, against each face alone."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

import scanplan
from scanplan.cad import faces as faces_module
from scanplan.cad.part import _model_extent
from scanplan.cad.sections import read_iges
from scanplan.cad.topology import find_faces
from scanplan.geometry.nurbs import surface_points

PARTS = Path(__file__).resolve().parents[1] / "data" / "parts"


def _prepared(name: str):
    """A bundled part read, its faces found and their boundaries prepared ahead at the loader's tolerance."""
    iges = read_iges(PARTS / name)
    refs, _ = find_faces(iges)
    tolerance = 5e-5 * _model_extent(iges)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        faces_module.prepare_boundaries(iges, refs, tolerance)
    return iges, refs, tolerance


@pytest.mark.parametrize("name", ["twoCars.igs", "bracket.iges", "cube_cylinder.igs"])
def test_batched_polylines_are_those_of_each_curve_alone(name):
    iges, refs, tolerance = _prepared(name)
    cached = [v for k, v in iges.decoded.items() if k[0] == "polyline"]
    assert len(cached) > 10
    for curve, xyz in cached:
        alone = faces_module._discretize_model_curve([curve], tolerance)[0]
        np.testing.assert_array_equal(xyz, alone)


@pytest.mark.parametrize("name", ["twoCars.igs", "bracket.iges", "cube_cylinder.igs", "example_45_faces.iges"])
def test_load_part_is_the_same_without_the_batch(name, monkeypatch):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        batched = scanplan.load_part(PARTS / name)
        monkeypatch.setattr(faces_module, "prepare_boundaries", lambda *args: None)
        alone = scanplan.load_part(PARTS / name)
    assert [f.id for f in batched.faces] == [f.id for f in alone.faces]
    # the batch projects by continuation: each loop point within 2 x the accepted distance
    # (a hundredth of the chordal tolerance) in model space of the one of the multi-start search
    reach_mm = 2 * faces_module._ACCEPT * 5e-5 * _model_extent(read_iges(PARTS / name)) * batched.unit_factor_mm
    for a, b in zip(batched.faces, alone.faces):
        np.testing.assert_array_equal(a.surface.control_points, b.surface.control_points)
        assert len(a.domain.holes) == len(b.domain.holes)
        for la, lb in zip([a.domain.outer, *a.domain.holes], [b.domain.outer, *b.domain.holes]):
            assert la.shape == lb.shape
            gap = np.linalg.norm(surface_points(a.surface, la[:, 0], la[:, 1]) - surface_points(b.surface, lb[:, 0], lb[:, 1]), axis=1)
            assert gap.max() <= reach_mm


@pytest.mark.parametrize("name", ["cube_cylinder.igs", "bracket.iges", "example_45_faces.iges"])
def test_projections_ahead_are_those_of_each_face_alone(name):
    from scanplan.cad.surfaces import decode_surface

    iges, refs, tolerance = _prepared(name)
    ahead = [(k, v) for k, v in iges.decoded.items() if k[0] == "analytic parameters"]
    assert len(ahead) >= 3
    reach = 2 * faces_module._ACCEPT * tolerance  # see test_load_part_is_the_same_without_the_batch
    for (_, de, raw), uv in ahead:
        pts = np.frombuffer(raw).reshape(-1, 3)
        sdef = decode_surface(iges, de)
        exact = sdef.analytic_parameters(pts)
        assert uv.shape == exact.shape
        assert np.linalg.norm(sdef.points(uv) - sdef.points(exact), axis=1).max() <= reach


@pytest.mark.parametrize("name", ["example_45_faces.iges", "hammer.iges"])
def test_agreement_of_few_samples_is_that_of_all_samples(name):
    """Checks of parameter-space curves against model-space ones, in one batch from the spans near
    the probes, give the verdicts and nearest samples of all the dense samples; also for
    polylines moved off, reversed, or paired with another check's curves."""
    from scanplan.cad import curve_agreement as agreement
    from scanplan.cad.curves import decode_curve

    iges, refs, tolerance = _prepared(name)
    checks = [k for k in iges.decoded if k[0] == "disagrees"]
    assert len(checks) >= 10
    polylines, curves, tols = [], [], []
    for _, bptr, cptr, surf_de, _ in checks:
        pieces = faces_module._param_pieces_kept(iges, bptr, faces_module._closed_surface(iges, surf_de), tolerance)
        model, polyline, tol = faces_module._check_of(iges, pieces, cptr, tolerance)
        polylines.append(polyline)
        curves.append(model)
        tols.append(tol)
    rng = np.random.default_rng(1)
    n = len(polylines)
    polylines += [p[::-1] for p in polylines[:n]]
    polylines += [p + 3 * t * rng.standard_normal(p.shape) for p, t in zip(polylines[:n], tols)]
    polylines += polylines[1 : n] + polylines[:1]
    curves, tols = curves * 4, tols * 4
    got = agreement._agreements(polylines, curves, tols)
    dense = [agreement._agrees_dense(p, agreement._dense_samples(c), t, 9) for p, c, t in zip(polylines, curves, tols)]
    assert got == dense
    assert 0 < sum(got) < len(got)
    assert [not v for v in got[:n]] == [iges.decoded[k] for k in checks]
    several = [c for k in checks[:5] for c in decode_curve(iges, k[2])]  # dense parameters: each curve's own
    t, counts = agreement._dense_parameters(several)
    for c, own in zip(several, np.split(t, np.cumsum(counts)[:-1])):
        np.testing.assert_array_equal(own, agreement._dense_parameters([c])[0])
        assert own[0] == c.domain[0] and own[-1] == c.domain[1] and np.all(np.diff(own) > 0)


@pytest.mark.parametrize("name", ["example_45_faces.iges", "bracket.iges", "cube_cylinder.igs"])
def test_faces_from_loops_chained_ahead_are_those_chained_alone(name):
    """Loops chained ahead, their pole probes evaluated together, build the faces built without them."""
    iges, refs, tolerance = _prepared(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ahead = [k for k in iges.decoded if k[0] == "face loops"]
        assert len(ahead) >= 5 and any(p is not None for k in ahead for _, _, p in iges.decoded[k][1])
        built = [faces_module.build_face(iges, ref, tolerance) for ref in refs]
        for k in ahead:
            del iges.decoded[k]
        alone = [faces_module.build_face(iges, ref, tolerance) for ref in refs]
    for a, b in zip(built, alone):
        np.testing.assert_array_equal(a.surface.control_points, b.surface.control_points)
        for la, lb in zip([a.domain.outer, *a.domain.holes], [b.domain.outer, *b.domain.holes], strict=True):
            np.testing.assert_array_equal(la, lb)
