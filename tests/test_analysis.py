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


def test_the_world_void_ratio_is_the_one_function():
    """World.void_ratio is analysis.void_ratio of the box below the piston and the grains' area:
    a 0.5 x 0.5 grain under a piston at 0.5 in a box 1 wide, e = (0.5 − 0.25) / 0.25 = 1; a piston
    below the solid (more overlap than void) is the function's error, not a negative e."""
    from granbreak.dem.engine import World
    square = np.array([[-0.25, -0.25], [0.25, -0.25], [0.25, 0.25], [-0.25, 0.25]])
    worlds = []
    for top in (0.5, 0.2):
        w = World(1.0, 2.0)
        w.add_grain(square, (0.5, 0.25))
        w.add_piston(top, 1.0)
        worlds.append(w)
    assert worlds[0].void_ratio() == an.void_ratio(0.5, 0.25) == 1.0
    with pytest.raises(ValueError, match=r"needs 0 < A_solid <= A_box, got A_box=0\.19"):
        worlds[1].void_ratio()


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


D_MIN, D_MAX = 5e-5, 2e-3          # the comminution scenario's d_min and d_large


def initial_grains(n=180, seed=0):
    """The scenario's initial grading: d uniform in 1–2 mm."""
    d = np.random.default_rng(seed).uniform(1e-3, 2e-3, n)
    return d, d ** 2


def ultimate_grains(n=4000, d_min=D_MIN, d_max=D_MAX, dimension=1.5):
    """Grains whose area grading is the cut ultimate one at n log-spaced sizes from d_min."""
    d = np.geomspace(d_min, d_max, n)
    return d, np.diff(np.concatenate([[0.0], an.ultimate_psd(d, d_min, d_max, dimension)]))


def test_ultimate_psd_is_cut_at_d_min_and_its_integral_closed_form():
    sizes = np.geomspace(D_MIN / 3, 3 * D_MAX, 50)
    fu = an.ultimate_psd(sizes, D_MIN, D_MAX)
    assert np.all(fu[sizes <= D_MIN] == 0) and np.all(fu[sizes >= D_MAX] == 100)
    # between, the fractal (d/d_max)^0.5 renormalised: 100 (x^0.5 − x_m^0.5)/(1 − x_m^0.5)
    assert an.ultimate_psd(1e-3, D_MIN, D_MAX) == pytest.approx(
        100 * (0.5 ** 0.5 - 40 ** -0.5) / (1 - 40 ** -0.5), rel=1e-12)
    x = np.geomspace(D_MIN, D_MAX, 200001)
    for dim in (0.7, 1.5, 1.9):
        numeric = np.trapezoid(an.ultimate_psd(x, D_MIN, D_MAX, dim) / 100, np.log(x))
        assert an.ultimate_log_integral(D_MIN, D_MAX, dim) == pytest.approx(numeric, rel=1e-8)
    # D = 1.5, d_max/d_min = 40: [2 (1 − 40^−0.5) − 40^−0.5 ln 40] / (1 − 40^−0.5) = 1.30719
    assert an.ultimate_log_integral(D_MIN, D_MAX) == pytest.approx(1.30719, abs=1e-5)
    with pytest.raises(ValueError, match="d_min"):
        an.ultimate_psd(sizes, D_MAX, D_MIN)
    with pytest.raises(ValueError, match="< 2"):
        an.ultimate_log_integral(D_MIN, D_MAX, 2.0)


def test_log_integral_of_grains_exact():
    # two grains of equal area at 1e-4 and 1e-3: ∫F dln d from 5e-5 to 2e-3 = (ln 20 + ln 2)/2
    assert an.log_integral([1e-4, 1e-3], [1.0, 1.0], D_MIN, D_MAX) == pytest.approx(
        0.5 * (np.log(20) + np.log(2)), rel=1e-14)
    # a chip finer than d_min counts as at d_min: the whole range, ln 40
    assert an.log_integral([1e-6], [1.0], D_MIN, D_MAX) == pytest.approx(np.log(40), rel=1e-14)
    assert an.log_integral([D_MAX], [1.0], D_MIN, D_MAX) == 0.0
    with pytest.raises(ValueError, match="equal-length"):
        an.log_integral([1e-4], [1.0, 2.0], D_MIN, D_MAX)


def test_relative_breakage_zero_initial_one_ultimate_linear_between():
    d0, a0 = initial_grains()
    du, au = ultimate_grains()
    assert an.relative_breakage_of(d0, a0, d0, a0, D_MIN, D_MAX) == 0.0
    # the ultimate grading as 4000 grains: 1 to the step of the sampling (F a step function)
    assert an.relative_breakage_of(d0, a0, du, au, D_MIN, D_MAX) == pytest.approx(1.0, abs=2e-3)
    # B_t is linear in the area where F <= F_u: a mixture (1 − λ) initial + λ ultimate has
    # B_r = λ B_r(ultimate), to where the sampled ultimate's steps pass F_u (a few 1e-6)
    bu = an.relative_breakage_of(d0, a0, du, au, D_MIN, D_MAX)
    for lam in (0.1, 0.5, 0.9):
        d = np.concatenate([d0, du])
        a = np.concatenate([(1 - lam) * a0 / a0.sum(), lam * au / au.sum()])
        assert an.relative_breakage_of(d0, a0, d, a, D_MIN, D_MAX) == pytest.approx(lam * bu, rel=2e-5)


def test_relative_breakage_grows_as_grains_are_crushed():
    """Progressive crushing: each round breaks the coarsest breakable grains into four of half the
    size (pieces below d_min go on as chips): B_r grows with every round until it reaches its
    bound 1, and stays there."""
    rng = np.random.default_rng(3)
    d0, a0 = initial_grains()
    d = d0.copy()
    br = [an.relative_breakage_of(d0, a0, d, d ** 2, D_MIN, D_MAX)]
    for _ in range(12):
        breakable = np.flatnonzero(d >= D_MIN)
        pick = breakable[np.argsort(d[breakable])[::-1][:max(1, len(breakable) // 3)]]
        pick = pick[rng.random(len(pick)) < 0.8]
        d = np.concatenate([np.delete(d, pick), np.repeat(d[pick] / 2, 4)])
        br.append(an.relative_breakage_of(d0, a0, d, d ** 2, D_MIN, D_MAX))
    below = np.array(br) < 1
    assert br[0] == 0 and np.all(np.diff(br)[below[:-1]] > 0) and np.all(np.diff(br) >= 0), br
    assert br[-1] == 1.0 and below.sum() >= 8
    # how fine the chips below d_min are does not move it: only their area counts
    chips = np.where(d < D_MIN, d / 10, d)
    assert an.relative_breakage_of(d0, a0, chips, d ** 2, D_MIN, D_MAX) == pytest.approx(br[-1], rel=1e-12)


def test_relative_breakage_within_bounds_between_initial_and_ultimate():
    """Any grading with F_0 <= F <= F_u at every size: F = clip(G, F_0, F_u) of a random grading
    G (a clip of nondecreasing functions is one) gives B_r in [0, 1] and no overshoot."""
    rng = np.random.default_rng(7)
    d0, a0 = initial_grains()
    sizes = np.geomspace(D_MIN, D_MAX, 400)
    f0 = an.percent_finer(d0, a0, sizes)
    fu = an.ultimate_psd(sizes, D_MIN, D_MAX)
    values = []
    for _ in range(200):
        dg = np.exp(rng.uniform(np.log(D_MIN / 2), np.log(D_MAX), rng.integers(2, 60)))
        g = an.percent_finer(dg, rng.random(len(dg)), sizes)
        values.append(an.relative_breakage(sizes, f0, np.clip(g, f0, fu), D_MAX))
    assert 0 <= min(values) and max(values) <= 1 + 1e-12 and max(values) > 0.5
    assert an.relative_breakage(sizes, f0, f0, D_MAX) == 0.0
    assert an.relative_breakage(sizes, f0, fu, D_MAX) == pytest.approx(1.0, rel=1e-12)
    du, au = ultimate_grains()
    assert an.ultimate_overshoot(d0, a0, du, au, D_MIN, D_MAX) < 2e-3


def test_relative_breakage_bounded_finer_than_ultimate_reported_as_overshoot():
    """All the area at d_min, the finest grading there is: B_r = 1 (finer than the ultimate counts
    as the ultimate), and the overshoot is what the unbounded ratio (ln 40 − I_0) / (I_u − I_0)
    adds past 1, exactly."""
    d0, a0 = initial_grains()
    i0 = an.log_integral(d0, a0, D_MIN, D_MAX)
    unbounded = (np.log(40) - i0) / (an.ultimate_log_integral(D_MIN, D_MAX) - i0)
    assert an.relative_breakage_of(d0, a0, [D_MIN], [1.0], D_MIN, D_MAX) == 1.0
    assert an.ultimate_overshoot(d0, a0, [D_MIN], [1.0], D_MIN, D_MAX) == pytest.approx(unbounded - 1,
                                                                                         rel=1e-12)
    assert unbounded == pytest.approx(3.16, abs=0.01)
    # the comminution run's old shape: 60 % of the area at 0.1–0.4 d_small, almost nothing above
    # d_small: finer than the ultimate at every size, so B_r = 1 and the overshoot is all that
    # the unbounded ratio adds past 1
    rng = np.random.default_rng(1)
    shares = {(0.01, 0.05): 2.8, (0.05, 0.1): 9.8, (0.1, 0.2): 24.1, (0.2, 0.4): 35.4,
              (0.4, 0.7): 21.7, (0.7, 1.0): 5.9, (1.0, 2.0): 0.3}
    d = np.concatenate([np.exp(rng.uniform(np.log(lo * 1e-3), np.log(hi * 1e-3), 3000))
                        for lo, hi in shares])
    a = np.concatenate([np.full(3000, s / 3000) for s in shares.values()])
    br = an.relative_breakage_of(d0, a0, d, a, D_MIN, D_MAX)
    over = an.ultimate_overshoot(d0, a0, d, a, D_MIN, D_MAX)
    unbounded = (an.log_integral(d, a, D_MIN, D_MAX) - i0) / (an.ultimate_log_integral(D_MIN, D_MAX) - i0)
    assert br == pytest.approx(1.0, abs=1e-12) and over == pytest.approx(0.72, abs=0.01)
    assert br + over == pytest.approx(unbounded, rel=1e-12)


def test_relative_breakage_matches_a_fine_sieve_integral_of_min_f_fu():
    """The exact grain form of ∫ min(F, F_u) against a trapezoid on 200 001 sieves, on random
    gradings reaching below d_min and past the ultimate: agreement to 1e-5."""
    d0, a0 = initial_grains()
    rng = np.random.default_rng(5)
    s = np.geomspace(D_MIN, D_MAX, 200_001)
    x, fu, f0 = np.log(s), an.ultimate_psd(s, D_MIN, D_MAX), an.percent_finer(d0, a0, s)
    for _ in range(5):
        d = np.exp(rng.uniform(np.log(D_MIN / 5), np.log(D_MAX), 300))
        a = d ** rng.uniform(0.0, 2.5)
        f = an.percent_finer(d, a, s)
        fine = np.trapezoid(np.minimum(f, fu) - f0, x) / np.trapezoid(fu - f0, x)
        over = np.trapezoid(np.maximum(f - fu, 0), x) / np.trapezoid(fu - f0, x)
        assert an.relative_breakage_of(d0, a0, d, a, D_MIN, D_MAX) == pytest.approx(fine, abs=1e-5)
        assert an.ultimate_overshoot(d0, a0, d, a, D_MIN, D_MAX) == pytest.approx(over, abs=1e-5)


def test_relative_breakage_on_sieves_matches_the_grains():
    """psd.csv's 40 sieves, from below d_min: the sieve form (F interpolated at d_min) agrees with
    the exact sum over grains to a few 1e-3, converging with the sieves."""
    d0, a0 = initial_grains()
    rng = np.random.default_rng(5)
    d = np.exp(rng.uniform(np.log(D_MIN / 5), np.log(D_MAX), 5000))
    a = d ** 1.5
    exact = an.relative_breakage_of(d0, a0, d, a, D_MIN, D_MAX)
    errors = []
    for n in (40, 400):
        sizes = an.sieve_sizes(D_MIN / 5, D_MAX, n)
        br = an.relative_breakage(sizes, an.percent_finer(d0, a0, sizes), an.percent_finer(d, a, sizes),
                                  D_MAX, d_min=D_MIN)
        errors.append(abs(br - exact))
    assert errors[0] < 5e-3 and errors[1] < errors[0] / 5, (exact, errors)
    with pytest.raises(ValueError, match="spanning"):
        an.relative_breakage(an.sieve_sizes(1e-4, D_MAX), np.zeros(40), np.zeros(40), D_MAX, d_min=D_MIN)


def test_ncl_slope_of_power_law():
    s = np.geomspace(1e5, 1e7, 7)
    e = 0.8 * (s / 1e5) ** -0.12
    assert an.ncl_slope(s, e) == pytest.approx(-0.12, rel=1e-10)
    e2 = np.where(s < 1e6, 0.8, 0.8 * (s / 1e6) ** -0.3)
    assert an.ncl_slope(s, e2, start=3) == pytest.approx(-0.3, rel=1e-10)
    assert an.yield_stage([0, 0, 3, 1]) == 2 and an.yield_stage([0, 0]) == 2


def test_plots_write_labelled_figures(tmp_path):
    from granbreak.dem.outputs import figures
    s = np.geomspace(1e5, 1e7, 4)
    figures.plot_ncl(tmp_path / "ncl.png", {"a": (s, 0.5 - 0.01 * np.arange(4)), "b": (s, 0.5 + 0 * s)})
    sizes = an.sieve_sizes(1e-4, 2e-3)
    figures.plot_psd(tmp_path / "psd.png", sizes, [(x, an.fractal_psd(sizes, 2e-3, 1.2 + 0.1 * k))
                                                   for k, x in enumerate(s)])
    sq = np.array([[0, 0], [1e-3, 0], [1e-3, 1e-3], [0, 1e-3]])
    figures.plot_packing(tmp_path / "p.png", [sq, sq + 1e-3], [0, 2], 3e-3, 3e-3, "t")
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
    from granbreak.dem.outputs import figures
    s = np.geomspace(1e5, 1e8, 7)
    e = 0.3 * (s / 1e5) ** -0.3
    fit = an.ncl_fit(s, e, 1, 1.5, 1.0)
    figures.plot_ncl(tmp_path / "ncl.png", {"run": (s, e), "control": (s, 0.32 + 0 * s)}, fit)
    sizes = an.sieve_sizes(2e-5, 2e-3)
    grains = [fractal_grains(1.2 + 0.1 * k) for k in range(len(s))]
    fits = [an.fractal_fit(d, a, 1e-3, f_min=1.0) for d, a in grains]
    figures.plot_psd(tmp_path / "psd.png", sizes,
                     [(x, an.percent_finer(d, a, sizes)) for x, (d, a) in zip(s, grains)], fits)
    for name in ("ncl.png", "psd.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --- D over the self-similar range, the hump ------------------------------------------------------
def sampled_fractal(dimension, n, d_lo, d_hi, rng):
    """n grains drawn from N(>d) ∝ d^−D on [d_lo, d_hi] (inverse CDF), and the area finer than
    d_lo that a power law down to d → 0 holds, d_lo^k / (d_hi^k − d_lo^k) of the drawn area
    (k = 2 − D), as one lump at d_lo/2: F = (d/d_hi)^k at every d >= d_lo in expectation. (Without
    it the drawn grading is the cut (d^k − d_lo^k)/(d_hi^k − d_lo^k), curved over its bottom
    decade: a fit's range rightly ends above it.)"""
    a, b = d_lo ** -dimension, d_hi ** -dimension
    d = (a - rng.random(n) * (a - b)) ** (-1 / dimension)
    k = 2 - dimension
    lump = np.sum(d ** 2) * d_lo ** k / (d_hi ** k - d_lo ** k)
    return np.append(d, d_lo / 2), np.append(d ** 2, lump)


@pytest.mark.parametrize("dimension", [0.7, 1.2, 1.5, 1.8])
def test_self_similar_fit_of_sampled_fractal(dimension):
    """20 000 grains over two decades: D within 0.04 (measured over 20 seeds: within 0.026), the
    range from d_lo to the last sieve below the coarsest grains (1.8–1.9 of the 2 decades)."""
    for seed in range(3):
        d, a = sampled_fractal(dimension, 20000, 1e-5, 1e-3, np.random.default_rng(seed))
        fit = an.self_similar_fit(d, a, d_lo=1e-5)
        assert fit.dimension == pytest.approx(dimension, abs=0.04)
        assert fit.d_lo == pytest.approx(1e-5) and fit.d_hi >= 6e-4 and fit.decades >= 1.7
        assert fit.r2 >= an.SELF_SIMILAR_R2 and fit.self_similar


def test_self_similar_fit_of_exact_fractal_spans_it():
    d, area = fractal_grains(1.5, d_min=2e-5, d_max=2e-3, n=400)
    fit = an.self_similar_fit(d, area, d_hi=1e-3)
    assert fit.dimension == pytest.approx(1.5, abs=0.01) and fit.r2 > 0.999
    assert fit.d_lo == pytest.approx(2e-5) and fit.d_hi == pytest.approx(1e-3, rel=0.03)


def test_lognormal_hump_is_not_self_similar():
    """A log-normal grading (σ = 0.5 in ln d): 75 % of its area in one half-decade, straight on
    log F – log d over 0.3 decades only."""
    d = np.exp(np.random.default_rng(1).normal(np.log(3e-4), 0.5, 20000))
    fit = an.self_similar_fit(d, d ** 2)
    assert fit.decades < 0.5 and not fit.self_similar
    h = an.hump(d, d ** 2)
    assert h.share == pytest.approx(0.75, abs=0.02) and h.share > an.power_law_hump_share(1.5) + 0.3
    # the window holds the area median, e^(2σ²) above the number median
    assert h.d_hi == pytest.approx(10 ** 0.5 * h.d_lo) and h.d_lo < 3e-4 * np.exp(2 * 0.5 ** 2) < h.d_hi


def test_fractal_below_a_cap_and_a_hump_above_it():
    """30 % of the area a D = 1.5 fractal from 10 µm to 1 mm, 70 % grains of 1–2 mm: the fit
    finds the fractal's D over the fractal's range with or without the cap; the hump of all the
    grains is the coarse 70 %+, that of the grains below the cap the power law's top half-decade."""
    rng = np.random.default_rng(2)
    d, a = sampled_fractal(1.5, 20000, 1e-5, 1e-3, rng)
    dc = rng.uniform(1e-3, 2e-3, 180)
    d_all = np.concatenate([d, dc])
    a_all = np.concatenate([0.3 * a / a.sum(), 0.7 * dc ** 2 / np.sum(dc ** 2)])
    for cap in (1e-3, None):
        fit = an.self_similar_fit(d_all, a_all, d_hi=cap, d_lo=1e-5)
        assert fit.dimension == pytest.approx(1.5, abs=0.04)
        assert fit.d_lo == pytest.approx(1e-5) and 7e-4 <= fit.d_hi <= 1.1e-3
    assert an.hump(d_all, a_all).share > 0.7
    below = an.hump(d_all, a_all, d_hi=1e-3)
    assert below.share == pytest.approx(an.power_law_hump_share(1.5), abs=0.03)
    assert below.d_hi == pytest.approx(1e-3, rel=0.02)


def test_self_similar_fit_picks_the_longer_power_law():
    """A grading of D = 1.5 from 1 mm down to 30 µm (1.5 decades) and D = 0.5 below (0.5 decades
    to 10 µm): the fit is the D = 1.5 stretch and ends at the bend, where one fit over the whole
    range finds neither."""
    d = np.geomspace(1e-5, 1e-3, 2001)
    f = np.where(d >= 3e-5, (d / 1e-3) ** 0.5, (3e-5 / 1e-3) ** 0.5 * (d / 3e-5) ** 1.5)
    area = np.diff(np.concatenate([[0.0], f]))
    fit = an.self_similar_fit(d, area)
    assert fit.dimension == pytest.approx(1.5, abs=0.01)
    assert 2.5e-5 <= fit.d_lo <= 4.5e-5 and fit.decades >= 1.3
    whole = an.fractal_fit(d, area)
    assert abs(whole.dimension - 1.5) > 0.1
    assert an.self_similar_fit(np.array([1e-3]), np.array([1.0])).n == 0
    # a few fragments a decade apart: F is flat between them, and a flat stretch is no power law
    # (it would read as D = 2 with R² = 1)
    assert an.self_similar_fit(np.array([1e-5, 1e-4, 1e-3]), np.ones(3), d_hi=2e-3).n == 0


def test_power_law_hump_share():
    assert an.power_law_hump_share(1.5) == pytest.approx(1 - 10 ** -0.25)
    assert an.power_law_hump_share(1.0) == pytest.approx(0.684, abs=1e-3)
    # exact windows: three grains, the modal half-decade holds two of them
    h = an.hump([1e-4, 2e-4, 1e-3], [1.0, 2.0, 1.0])
    assert h.share == pytest.approx(0.75) and h.d_lo == pytest.approx(1e-4)
    assert np.isnan(an.hump([1e-3], [1.0], d_hi=1e-4).share)


# --- yield ------------------------------------------------------------------------------------------
def test_yield_is_the_first_stage_two_percent_below_the_control():
    e_ctrl = np.array([0.40, 0.39, 0.38, 0.37, 0.36])
    e = e_ctrl * np.array([1.0, 0.99, 0.9801, 0.98, 0.95])     # 1 %, 1.99 %, 2 %, 5 % below
    assert an.yield_stage([0, 3, 5, 9, 9], e, e_ctrl) == 3
    e[1] = 0.97 * e_ctrl[1]                                     # a dip at stage 1 is yield
    assert an.yield_stage([0, 3, 5, 9, 9], e, e_ctrl) == 1
    assert an.yield_stage([0, 3, 5, 9, 9], e_ctrl * 1.01, e_ctrl) == 5     # never below: none
    assert an.yield_stage([0, 3, 5, 9], e[:4], e_ctrl[:2]) == 1             # shorter control


def _stages(sigma, e, crush=True):
    """StageRecords of a run: with crush, stage k has its 10 coarsest grains split in 4 halves."""
    from granbreak.dem.protocol.results import StageRecord
    d0, _ = initial_grains(60)
    out, d = [], d0.copy()
    for k, (s, v) in enumerate(zip(sigma, e)):
        if k and crush:
            pick = np.argsort(d)[::-1][:10]
            d = np.concatenate([np.delete(d, pick), np.repeat(d[pick] / 2, 4)])
        out.append(StageRecord(stage=k, sigma_v=s, void_ratio=v, n_grains=len(d),
                               n_events=10 * (k > 0 and crush), d=d.copy(), area=d ** 2, steps=100))
    return out


def test_summary_yield_against_control_and_yardsticks_in_ncl_csv(tmp_path):
    """summary: yield by the control (not the first breakage), B_r with the ultimate cut at
    d_min, D over the self-similar range, the hump; write_result passes its control on."""
    import csv
    import json
    from granbreak.dem import scenario, summary, write_result
    from granbreak.dem.protocol.results import RunResult
    sc = scenario.load("oedometer_small")
    sigma = np.geomspace(3e5, 3e7, 5)
    result = RunResult(stages=_stages(sigma, [0.40, 0.395, 0.385, 0.36, 0.34]))
    csc = sc.replace(breakage={"enabled": False, "control": False})
    control = summary(RunResult(stages=_stages(sigma, [0.40, 0.399, 0.398, 0.397, 0.396], False)), csc)
    sm = summary(result, sc, control)
    assert sm.yield_stage == 2 and sm.yield_rule == "control"
    assert summary(result, sc).yield_stage == 1 and summary(result, sc).yield_rule == "first breakage"
    rows = sm.rows
    d_min = sc.material.d_min or 0.1 * sc.packing.d_small
    for r, st in zip(rows, result.stages):
        assert r.relative_breakage == pytest.approx(an.relative_breakage_of(
            result.stages[0].d, result.stages[0].area, st.d, st.area, d_min, sc.packing.d_large))
        fit = an.self_similar_fit(st.d, st.area, d_hi=sc.packing.d_small)
        assert r.fractal_dimension == fit.dimension or np.isnan(fit.dimension)
        assert r.fractal_decades == fit.decades
        h = an.hump(st.d, st.area, d_hi=sc.packing.d_small).share
        assert r.hump_share == h or np.isnan(h)
    assert rows[0].relative_breakage == 0 and np.all(np.diff([r.relative_breakage for r in rows]) > 0)
    write_result(result, sc, tmp_path, control=control)
    info = json.loads((tmp_path / "run.json").read_text())
    assert info["yield_rule"] == "control" and info["yield_stage"] == 2
    assert info["relative_breakage_final"] == pytest.approx(rows[-1].relative_breakage)
    with open(tmp_path / "ncl.csv") as fh:
        header, *table = list(csv.reader(fh))
    assert [float(r[header.index("relative_breakage")]) for r in table] == \
        [r.relative_breakage for r in rows]                      # plain floats, read back exactly
    assert header[:11] == ["stage", "sigma_v", "void_ratio", "n_grains", "n_events", "relative_breakage",
                           "fractal_dimension", "fractal_d_lo", "fractal_d_hi", "fractal_r2", "balanced"]
    assert header[11:] == ["fractal_decades", "hump_share", "ultimate_overshoot"]


# --- re-breakage, survival ----------------------------------------------------------------------------
def fragment_tree(p, n, generations, n_initial, rng, d0=1e-3):
    """Hierarchical fragmentation: n_initial grains of size d0 break; each breaking grain makes n
    equal pieces (d / n^0.5), each of which breaks again with probability p, up to a last
    generation that cannot break. Returns the events (generation, n_fragments, d) and the final
    grains (d, generation)."""
    ev_g, ev_d, sv_d, sv_g = [np.zeros(n_initial, int)], [np.full(n_initial, d0)], [], []
    breaking = n_initial
    for g in range(1, generations + 1):
        made = n * breaking
        breaking = rng.binomial(made, p) if g < generations else 0
        dg = d0 * n ** (-g / 2)
        ev_g.append(np.full(breaking, g))
        ev_d.append(np.full(breaking, dg))
        sv_d.append(np.full(made - breaking, dg))
        sv_g.append(np.full(made - breaking, g))
    ev_g = np.concatenate(ev_g)
    return ev_g, np.full(len(ev_g), n), np.concatenate(ev_d), np.concatenate(sv_d), np.concatenate(sv_g)


def test_dimension_from_rebreakage():
    assert an.dimension_from_rebreakage(2 ** -0.5) == pytest.approx(1.5)          # Sammis, n = 4
    assert an.dimension_from_rebreakage(0.5, 4) == pytest.approx(1.0)
    assert an.dimension_from_rebreakage(0.5, 2) == pytest.approx(0.0)             # n p = 1
    assert an.dimension_from_rebreakage(1.0, 3) == pytest.approx(2.0)
    np.testing.assert_allclose(an.dimension_from_rebreakage(np.array([0.25, 1.0])), [0.0, 2.0])
    with pytest.raises(ValueError, match="n_children"):
        an.dimension_from_rebreakage(0.5, 1)


@pytest.mark.parametrize("p, n, generations", [(0.7, 4, 7), (0.5, 4, 7), (0.84, 2, 14)])
def test_rebreakage_of_a_fragmentation_tree(p, n, generations):
    """P per generation and pooled from the events, and the grading the tree leaves: its D (on the
    generation sizes, and by the self-similar fit with each size spread over its class) is
    D = 2 + 2 ln P / ln n of the measured P (n = 4: 2 + log2 P) within 0.02."""
    rng = np.random.default_rng(0)
    eg, en, ed, sd, sg = fragment_tree(p, n, generations, 100, rng)
    r = an.rebreakage(eg, en)
    np.testing.assert_array_equal(r.generation, np.arange(1, generations + 1))
    np.testing.assert_array_equal(r.fragments[1:], n * r.events[:-1])
    assert r.fragments[0] == 100 * n and r.events[-1] == 0 and r.mean_fragments == n
    sigma = np.sqrt(p * (1 - p) / r.fragments[:-1])                # binomial spread
    assert np.all(np.abs(r.share[:-1] - p) < 4 * sigma)
    assert r.pooled == pytest.approx(p, abs=0.01)
    sizes = 1e-3 * n ** (-np.arange(1, generations + 1) / 2)
    slope = np.polyfit(np.log10(sizes), np.log10(an.percent_finer(sd, sd ** 2, sizes)), 1)[0]
    assert 2 - slope == pytest.approx(r.dimension(n), abs=0.02)
    spread = sd * n ** rng.uniform(-0.25, 0.25, len(sd))
    fit = an.self_similar_fit(spread, spread ** 2)
    assert fit.dimension == pytest.approx(r.dimension(n), abs=0.02) and fit.decades >= 1.7


def test_rebreakage_pool_and_edge_cases():
    # two initial grains make 4 + 4; three of those break into 2 each; one of those into 3
    r = an.rebreakage([0, 0, 1, 1, 1, 2], [4, 4, 2, 2, 2, 3])
    np.testing.assert_array_equal(r.events, [3, 1, 0])
    np.testing.assert_array_equal(r.fragments, [8, 6, 3])
    np.testing.assert_allclose(r.share, [3 / 8, 1 / 6, 0])
    assert r.pooled == pytest.approx(4 / 14) and r.mean_fragments == pytest.approx(17 / 6)
    only = an.rebreakage([0, 0], [3, 2])                       # nothing broke again: P = 0
    assert only.pooled == 0 and np.isneginf(only.dimension())
    assert np.isnan(an.rebreakage([], []).pooled)
    with pytest.raises(ValueError, match="equal-length"):
        an.rebreakage([0, 1], [2])


def test_rebreakage_and_breakage_by_size():
    rng = np.random.default_rng(4)
    eg, en, ed, sd, sg = fragment_tree(0.7, 4, 5, 50, rng)
    edges = 1e-3 * 2.0 ** -np.arange(5.5, -1, -1)             # one class per generation size
    by = an.rebreakage_by_size(edges, ed, eg, sd, sg)
    r = an.rebreakage(eg, en)
    # class k holds generation 5 − k: its fragments and their share broken, as by generation
    np.testing.assert_array_equal(by.total[:-1][::-1], r.fragments)
    np.testing.assert_array_equal(by.count[:-1][::-1], r.events)
    assert by.total[-1] == 0 and np.isnan(by.share[-1])        # the initial size: no fragments
    np.testing.assert_array_equal(an.breakage_by_size(edges, ed)[::-1], np.bincount(eg, minlength=6))
    with pytest.raises(ValueError, match="increasing"):
        an.breakage_by_size([1e-3, 1e-4], ed)


def test_survival_of_the_largest_grains():
    d = np.array([1.0, 1.2, 1.4, 1.6, 1.8, 1.9, 1.95]) * 1e-3
    alive = np.array([False, False, False, True, False, True, True])
    s = an.survival_by_size([1e-3, 1.5e-3, 2e-3], d, alive)
    np.testing.assert_array_equal(s.total, [3, 4])
    np.testing.assert_array_equal(s.count, [0, 3])
    np.testing.assert_allclose(s.share, [0, 0.75])
    # outside the edges: not counted
    assert an.survival_by_size([1.1e-3, 1.5e-3], d, alive).total.tolist() == [2]
    with pytest.raises(ValueError, match="equal-length"):
        an.survival_by_size([1e-3, 2e-3], d, alive[:3])


def censored_run(hazard, n_fragments, n_stages, n_initial, rng):
    """Events of a run in which every breakable grain breaks in each stage with probability hazard
    (the initial grains too) into n_fragments pieces, which may break again from the next stage on
    (ids: initial 0..n_initial − 1, then each event's fragments in turn); the run ends after
    n_stages with its grains still breaking. Returns events (parent, stage, generation, n)."""
    alive = [(i, 0) for i in range(n_initial)]
    next_id, events = n_initial, []
    for s in range(n_stages):
        keep, made = [], []
        for gid, gen in alive:
            if rng.random() < hazard:
                events.append((gid, s, gen, n_fragments))
                made += [(next_id + j, gen + 1) for j in range(n_fragments)]
                next_id += n_fragments
            else:
                keep.append((gid, gen))
        alive = keep + made
    return [np.array(c) for c in zip(*events)]


def test_rebreakage_by_age_of_a_censored_run():
    """Fragments that break with a constant chance h per stage: the share broken again within a
    stages of the one that made them is 1 − (1 − h)^a (none in their own stage), by every birth
    stage old enough; the pool by generation, weighed toward the censored young, is not h-like."""
    rng = np.random.default_rng(3)
    h, n, S = 0.5, 2, 8
    par, st, gen, nf = censored_run(h, n, S, 200, rng)
    a = an.rebreakage_by_age(par, st, gen, nf, 200, S)
    assert a.made.sum() == nf.sum() and a.made[0] == n * np.sum(st == 0)
    for age in range(1, 5):
        expect = 1 - (1 - h) ** age
        spread = np.sqrt(expect * (1 - expect) / a.made[:S - age].sum())
        assert a.within(age) == pytest.approx(expect, abs=4 * spread)
    assert a.within(0) == 0 and np.all(np.isnan(a.broke[S - 1, 1:]))
    # by hand: of stage s's fragments, those that broke by stage s + age, over those made in s
    made_in = {}
    k = 200
    for s_, n_ in zip(st, nf):
        for j in range(n_):
            made_in[k + j] = s_
        k += n_
    s0 = 2
    born = np.array([made_in.get(p, -1) for p in par])
    for age in range(S - s0):
        assert a.broke[s0, age] == pytest.approx(np.sum((born == s0) & (st <= s0 + age)) / a.made[s0])
    pooled = an.rebreakage(gen, nf).pooled
    assert pooled < 0.8 * a.within(3)                 # the generation pool lags the aged share
    assert pooled == pytest.approx(1 / n, abs=0.05)   # near 1/n̄, as in the lever runs


def test_rebreakage_by_age_refuses_another_numbering():
    par, st, gen, nf = censored_run(0.5, 2, 4, 20, np.random.default_rng(0))
    with pytest.raises(ValueError, match="ids do not follow"):
        an.rebreakage_by_age(par, st, gen, nf, 19, 4)          # the wrong initial count
    early = st.copy()
    early[-1] = 0                                             # a fragment broken before it was made
    with pytest.raises(ValueError, match="order they happened"):
        an.rebreakage_by_age(par, early, gen, nf, 20, 4)
    with pytest.raises(ValueError, match="below the stages"):
        an.rebreakage_by_age(par, st, gen, nf, 20, 2)
    with pytest.raises(ValueError, match="equal-length"):
        an.rebreakage_by_age(par, st[:-1], gen, nf, 20)
    a = an.rebreakage_by_age([], [], [], [], 5, 3)
    assert a.made.tolist() == [0, 0, 0] and np.isnan(a.within(1))
    with pytest.raises(ValueError, match="age must be"):
        a.within(3)


def test_largest_piece_of_splits_and_chips():
    """Grains that lose a chip of 10 % (largest piece 0.9) or split in three (0.5, 0.3, 0.2): the
    largest piece of every event, from its pieces' own events or the final grains; an escaped
    piece leaves its event nan."""
    rng = np.random.default_rng(5)
    n0, alive, next_id = 6, {i: 1e-3 for i in range(6)}, 6
    par, gen_of, gens, nf, d, expect = [], {i: 0 for i in range(6)}, [], [], [], []
    for _ in range(40):
        gid = int(rng.choice(list(alive)))
        shares = [0.9, 0.1] if rng.random() < 0.5 else [0.5, 0.3, 0.2]
        dd = alive.pop(gid)
        par.append(gid), gens.append(gen_of[gid]), nf.append(len(shares)), d.append(dd), expect.append(max(shares))
        for w in shares:
            alive[next_id], gen_of[next_id] = dd * np.sqrt(w), gen_of[gid] + 1
            next_id += 1
    fid, fd = np.array(list(alive)), np.array(list(alive.values()))
    lp = an.largest_piece(par, gens, nf, d, n0, fid, fd)
    np.testing.assert_allclose(lp, expect, rtol=1e-12)
    lost = fid >= n0
    gone = fid[lost][0]
    keep = fid != gone
    lp = an.largest_piece(par, gens, nf, d, n0, fid[keep], fd[keep])
    maker = np.searchsorted(n0 + np.cumsum(nf) - np.array(nf), gone, side="right") - 1
    assert np.isnan(lp[maker]) and np.isfinite(np.delete(lp, maker)).all()
    with pytest.raises(ValueError, match="not one the events made"):
        an.largest_piece(par, gens, nf, d, n0, np.append(fid, next_id), np.append(fd, 1e-4))
    with pytest.raises(ValueError, match="ids do not follow"):
        an.largest_piece(par, gens, nf, d, n0 + 1, fid, fd)
    assert an.largest_piece([], [], [], [], 3, [], []).shape == (0,)
