"""Plain records: Material validation and its strength (the one size-law formula), Contact, Verdict."""
import math

import numpy as np
import pytest

import granbreak as gb
from granbreak.records import strength


def test_material_strength_is_the_one_formula():
    """Material.strength draws the same stream as records.strength, the size law with its Weibull scatter (the DEM's CSVs depend on it)."""
    m = gb.Material(nu=0.2, eps=1e7, b=0.5, d_ref=1e-3, weibull_m=4.0, d_min=1e-4)
    d = np.array([0.5e-3, 1e-3, 2e-3, 1e-5])
    a = m.strength(d, np.random.default_rng(3))
    b = strength(d, 1e7, 0.5, 1e-3, 4.0, np.random.default_rng(3), 1e-4)
    np.testing.assert_array_equal(a, b)
    assert math.isinf(a[3])
    # without rng: the size law and d_min, no scatter; a scalar gives a float
    assert m.strength(4e-3) == pytest.approx(1e7 * 4.0 ** -0.5, rel=1e-14)
    assert m.strength(1e-5) == math.inf and isinstance(m.strength(2e-3), float)


def test_size_law_stops_at_d_cap():
    """d_cap: below it every grain is as strong as one of d_cap; above, the size law unchanged."""
    m = gb.Material(nu=0.2, eps=1e7, b=1.0, d_ref=2e-3, d_cap=2.5e-4, d_min=5e-5)
    d = np.array([4e-3, 2e-3, 5e-4, 2.5e-4, 1e-4, 6e-5, 4e-5])
    expected = 1e7 * 2e-3 / np.maximum(d, 2.5e-4)
    expected[d < 5e-5] = np.inf
    np.testing.assert_allclose(m.strength(d), expected, rtol=1e-14)
    no_cap = gb.Material(nu=0.2, eps=1e7, b=1.0, d_ref=2e-3)
    assert no_cap.strength(1e-4) == pytest.approx(2e8, rel=1e-14)


@pytest.mark.parametrize("kw,name", [(dict(d_cap=-1e-4), "d_cap"), (dict(d_min=-1.0), "d_min"), (dict(d_min=float("nan")), "d_min"),
                                     (dict(b=float("nan")), "b"), (dict(d_ref=float("nan")), "d_ref"),
                                     (dict(thickness=float("inf")), "thickness"), (dict(lam=float("nan")), "lam"),
                                     (dict(contact_width=0.0), "contact_width"), (dict(weibull_m=0.0), "weibull_m"),
                                     (dict(d_ref=-2e-3), "d_ref"), (dict(eps="1e6"), "eps")])
def test_material_rejects_each_bad_argument_by_name(kw, name):
    args = dict(nu=0.2, eps=1e6) | kw
    with pytest.raises((ValueError, TypeError), match=name):
        gb.Material(**args)


def test_contact_rejects_bad_points_forces_and_widths():
    for bad in (dict(point=(0, 1, 2)), dict(point=(np.nan, 0)), dict(force=(np.inf, 0)), dict(width=0.0),
                dict(width=-1.0)):
        kw = dict(point=(0.0, 0.0), force=(1.0, 0.0)) | bad
        with pytest.raises(ValueError, match="Contact"):
            gb.Contact(**kw)


def test_verdict_reasons_are_the_documented_ones():
    assert gb.records.REASONS == ("broken", "holds", "only_chips", "too_few_contacts", "unbreakable")
    assert gb.Verdict(False, math.inf).contacts == [] and gb.Verdict(False, math.inf).reason == "holds"
