"""granbreak.plausibility.input_warnings: pulling contacts, the default thickness on a millimetre
grain, and forces far off scale are each named; a sound input earns none."""
import warnings

import numpy as np
import pytest

import granbreak as gb
from granbreak.plausibility import (PullingContactWarning, StressScaleWarning, ThicknessWarning,
                                    input_warnings)

T = 1e-3
MAT = gb.Material.from_brazilian(nu=0.2, radius=1e-3, thickness=T, tensile_strength=5e6)
SQUARE = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1.0]]) * 1e-3          # a 2 mm grain
PRESS = [gb.Contact((0, 1e-3), (0.3, -10.0)), gb.Contact((0, -1e-3), (-0.3, 10.0))]   # 10 N, friction


def kinds(ws):
    return sorted(type(w).__name__ for w in ws)


def test_sound_input_earns_no_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert input_warnings(SQUARE, PRESS, MAT) == []
    # at a corner, a frictional push on one face is not a pull
    corner = [gb.Contact((1e-3, 0.95e-3), (-10.0, 4.0)), gb.Contact((-1e-3, -0.95e-3), (10.0, -4.0))]
    assert input_warnings(SQUARE, corner, MAT, emit=False) == []


def test_flipped_forces_pull_and_are_named():
    flipped = [gb.Contact(c.point, (-c.force[0], -c.force[1])) for c in PRESS]
    with pytest.warns(PullingContactWarning, match=r"2 of 2 contact forces point out of the grain \(contact 0, 1\)"):
        ws = input_warnings(SQUARE, flipped, MAT)
    assert kinds(ws) == ["PullingContactWarning"]
    one = [PRESS[0], gb.Contact((0, -1e-3), (0.0, -10.0))]               # the bottom one pulls
    assert "contact 1)" in str(input_warnings(SQUARE, one, MAT, emit=False)[0])


def test_default_thickness_on_a_millimetre_grain():
    loose = gb.Material.from_brazilian(nu=0.2, radius=1e-3, tensile_strength=5e6)   # thickness 1 m
    per_metre = [gb.Contact(c.point, (1e3 * c.force[0], 1e3 * c.force[1])) for c in PRESS]
    with pytest.warns(ThicknessWarning, match="default 1 m for a grain of d_eq = 0.00226 m"):
        assert kinds(input_warnings(SQUARE, per_metre, loose)) == ["ThicknessWarning"]
    big = SQUARE * 50                                                    # a 11 cm block: no warning
    assert input_warnings(big, [gb.Contact(np.array(c.point) * 50, np.array(c.force) * 5e4) for c in PRESS],
                          loose, emit=False) == []


def test_forces_far_off_scale_say_the_range_and_why():
    # σ_c = 10 N / (2.26 mm × 1 mm) = 4.4 MPa passes; as impulses of a 2 µs step: 8.9 Pa
    impulses = [gb.Contact(c.point, (2e-6 * c.force[0], 2e-6 * c.force[1])) for c in PRESS]
    with pytest.warns(StressScaleWarning, match=r"8.8\d Pa.*outside \[10, 1e\+11\] Pa: impulses passed as forces"):
        ws = input_warnings(SQUARE, impulses, MAT, eps=1e7)
    assert "eps = 1e+07 Pa" in str(ws[0]) and "theoretical strength" in str(ws[0])
    kilo = [gb.Contact(c.point, (1e8 * c.force[0], 1e8 * c.force[1])) for c in PRESS]
    assert "wrong unit" in str(input_warnings(SQUARE, kilo, MAT, emit=False)[0])


def test_fixed_supports_are_not_judged():
    cs = [gb.Contact((0, 1e-3), (0.0, -10.0)), gb.Contact((0, -1e-3), (0.0, -99.0), fixed=True)]
    assert input_warnings(SQUARE, cs, MAT, emit=False) == []


def test_repeated_vertices_do_not_hide_a_pull():
    """A fragment with a repeated vertex (zero-length edge, as cuts leave them): still judged."""
    doubled = np.insert(SQUARE, 1, SQUARE[1], axis=0)
    flipped = [gb.Contact(c.point, (-c.force[0], -c.force[1])) for c in PRESS]
    assert kinds(input_warnings(doubled, flipped, MAT, emit=False)) == ["PullingContactWarning"]
    assert input_warnings(doubled, PRESS, MAT, emit=False) == []
