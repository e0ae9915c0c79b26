"""PSD, void ratio, relative breakage, fractal dimension, NCL slope against closed forms."""
import numpy as np
import pytest

from granbreak.dem import analysis as an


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


def test_fractal_fit_range_and_r2():
    d, area = fractal_grains(1.58, d_min=2e-5, d_max=2e-3)
    fit = an.fractal_fit(d, area, d_fit_max=1e-3, f_min=1.0)
    assert fit.dimension == pytest.approx(1.58, abs=0.02)
    assert fit.r2 > 0.999
    assert fit.d_hi == pytest.approx(1e-3)
    # F(d_lo) >= 1 %: (d/d_max)^0.42 >= 0.01  <=>  d >= d_max * 0.01^(1/0.42)
    assert fit.d_lo >= 2e-3 * 0.01 ** (1 / 0.42) * (1 - 1e-9)
    assert fit.decades == pytest.approx(np.log10(fit.d_hi / fit.d_lo))
    # two populations, not a power law: a poor R²
    d2 = np.concatenate([np.full(50, 1e-4), np.full(50, 1e-3)])
    fit2 = an.fractal_fit(np.concatenate([d2, [2e-3]]), np.ones(101), d_fit_max=1.5e-3, f_min=1.0)
    assert fit2.r2 < 0.9
    assert an.fractal_fit(np.array([1e-3]), np.array([1.0])).n == 0


def test_yield_against_the_control():
    e_ctrl = np.array([0.40, 0.39, 0.38, 0.37, 0.36])
    e = np.array([0.40, 0.385, 0.37, 0.33, 0.30])       # 1.3 %, 2.6 % below at stages 1, 2
    assert an.yield_stage([0, 3, 5, 9, 9], e, e_ctrl) == 2
    assert an.yield_stage([0, 3, 5, 9, 9]) == 1            # without a control: first breakage
    assert an.yield_stage([0, 0, 0], e[:3], e[:3]) == 3


def test_ncl_fit_and_mcdowell():
    s = np.geomspace(1e5, 1e8, 13)                          # 4 stages per decade
    D, b = 1.5, 1.0
    slope = an.mcdowell_slope(D, b)
    assert slope == pytest.approx(-0.5)
    assert an.mcdowell_slope(2.5 - 1.0, 0.5) == pytest.approx(-1.0)   # 3D D = 2.5 ↔ 2D 1.5, b = 0.5
    y = 4                                                   # yield at 1e6 Pa
    e = np.where(s <= s[y], 0.3, 0.3 * (s / s[y]) ** slope)
    fit = an.ncl_fit(s, e, y, D, b)
    assert fit.yield_stress == pytest.approx(1e6)
    assert s[fit.start] == pytest.approx(10 ** 6.5)         # half a decade past yield
    assert fit.n == len(s) - fit.start
    assert fit.slope == pytest.approx(-0.5, rel=1e-9)
    assert fit.agreement == pytest.approx(1.0, rel=1e-9)
    short = an.ncl_fit(s[:8], e[:8], y, D, b)              # only 2 stages past the start
    assert np.isnan(short.slope) and short.n == 2
    assert np.isnan(an.ncl_fit(s, e, len(s), D, b).yield_stress)
    assert np.isnan(an.mcdowell_slope(D, 0.0))


def test_plots_with_fits(tmp_path):
    s = np.geomspace(1e5, 1e8, 7)
    e = 0.3 * (s / 1e5) ** -0.3
    fit = an.ncl_fit(s, e, 1, 1.5, 1.0)
    an.plot_ncl(tmp_path / "ncl.png", {"run": (s, e), "control": (s, 0.32 + 0 * s)}, fit)
    sizes = an.sieve_sizes(2e-5, 2e-3)
    grains = [fractal_grains(1.2 + 0.1 * k) for k in range(len(s))]
    fits = [an.fractal_fit(d, a, 1e-3, f_min=1.0) for d, a in grains]
    an.plot_psd(tmp_path / "psd.png", sizes, [(x, an.percent_finer(d, a, sizes)) for x, (d, a) in zip(s, grains)],
                fits)
    for name in ("ncl.png", "psd.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
