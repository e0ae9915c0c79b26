"""PSD, void ratio, relative breakage, fractal dimension, NCL slope against closed forms."""
import numpy as np
import pytest

from granbreak import analysis as an


def fractal_grains(dimension, d_max=2e-3, d_min=2e-5, n=400):
    """Grains whose area PSD is exactly F(d) = (d/d_max)^(2−D) at each grain size."""
    d = np.geomspace(d_min, d_max, n)
    f = (d / d_max) ** (2 - dimension)
    area = np.diff(np.concatenate([[0.0], f]))
    return d, area


def test_void_ratio():
    assert an.void_ratio(1.3, 1.0) == pytest.approx(0.3)
    with pytest.raises(ValueError, match="A_solid"):
        an.void_ratio(0.5, 1.0)


def test_percent_finer_by_area():
    d = np.array([1.0, 2.0, 3.0])
    area = np.array([1.0, 1.0, 2.0])
    np.testing.assert_allclose(an.percent_finer(d, area, [0.5, 1.0, 2.5, 3.0, 9.0]),
                               [0, 25, 50, 100, 100])
    with pytest.raises(ValueError, match="equal-length"):
        an.percent_finer(d, area[:2], [1.0])


@pytest.mark.parametrize("dimension", [1.2, 1.5, 1.8])
def test_fractal_dimension_of_fractal_psd(dimension):
    d, area = fractal_grains(dimension)
    assert an.fractal_dimension(d, area, n_sizes=25) == pytest.approx(dimension, abs=0.02)


def test_fractal_dimension_needs_points():
    assert np.isnan(an.fractal_dimension(np.array([1.0]), np.array([1.0])))


def test_relative_breakage_bounds():
    sizes = an.sieve_sizes(1e-4, 2e-3, 60)
    d0 = np.linspace(1e-3, 2e-3, 200)
    f0 = an.percent_finer(d0, d0 ** 2, sizes)
    assert an.relative_breakage(sizes, f0, f0, 2e-3) == 0.0
    fu = an.fractal_psd(sizes, 2e-3, an.ULTIMATE_FRACTAL_DIMENSION)
    assert an.relative_breakage(sizes, f0, np.maximum(fu, f0), 2e-3) == pytest.approx(1.0)
    half = 0.5 * (f0 + np.maximum(fu, f0))
    assert an.relative_breakage(sizes, f0, half, 2e-3) == pytest.approx(0.5)


def test_ncl_slope_of_power_law():
    s = np.geomspace(1e5, 1e7, 7)
    e = 0.8 * (s / 1e5) ** -0.12
    assert an.ncl_slope(s, e) == pytest.approx(-0.12, rel=1e-10)
    e2 = np.where(s < 1e6, 0.8, 0.8 * (s / 1e6) ** -0.3)
    assert an.ncl_slope(s, e2, start=3) == pytest.approx(-0.3, rel=1e-10)
    assert an.yield_stage([0, 0, 3, 1]) == 2 and an.yield_stage([0, 0]) == 2


def test_plots_write_labelled_figures(tmp_path):
    s = np.geomspace(1e5, 1e7, 4)
    an.plot_ncl(tmp_path / "ncl.png", {"a": (s, 0.5 - 0.01 * np.arange(4)), "b": (s, 0.5 + 0 * s)})
    sizes = an.sieve_sizes(1e-4, 2e-3)
    an.plot_psd(tmp_path / "psd.png", sizes, [(x, an.fractal_psd(sizes, 2e-3, 1.2 + 0.1 * k))
                                              for k, x in enumerate(s)])
    sq = np.array([[0, 0], [1e-3, 0], [1e-3, 1e-3], [0, 1e-3]])
    an.plot_packing(tmp_path / "p.png", [sq, sq + 1e-3], [0, 2], 3e-3, 3e-3, "t")
    for name in ("ncl.png", "psd.png", "p.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_fractal_dimension_ignores_sparse_tail_with_f_min():
    d, area = fractal_grains(1.5)
    d = np.concatenate([[1e-7], d])                       # one tiny chip far below the rest
    area = np.concatenate([[1e-9], area])
    assert an.fractal_dimension(d, area, n_sizes=40, f_min=1.0) == pytest.approx(1.5, abs=0.03)
