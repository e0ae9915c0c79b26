"""Records of a compression run: PSD, void ratio, relative breakage, fractal dimension, NCL.

Pure numpy, read by every room of granbreak.dem: the engine's World (its void ratio), the protocol
(the stage records) and the outputs (the run summary; the figures are granbreak.dem.outputs.figures).

2D conventions: a grain's size is its area-equivalent diameter d = sqrt(4A/π); the PSD is the
percent by area finer than d; a fractal PSD is F(d) = (d/d_max)^(2−D) in percent/100 (the 2D
analogue of (d/d_max)^(3−D) by mass in 3D).

The yardsticks (docs/comminution.md, "Yardsticks"): Einav's relative breakage with the ultimate
grading cut at d_min (`relative_breakage_of`) and how far a grading passes the ultimate
(`ultimate_overshoot`); D over the self-similar range only (`self_similar_fit`) beside the area
share of the modal half-decade (`hump`); yield against the unbreakable control (`yield_stage`);
re-breakage by generation, by the fragments' age and by size (`rebreakage`, `rebreakage_by_age`,
`rebreakage_by_size`, `dimension_from_rebreakage`) and the survival of the initial grains (`survival_by_size`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ULTIMATE_FRACTAL_DIMENSION = 1.5    # 2D analogue of the 3D ultimate D = 2.5 (3 − 2.5 = 2 − 1.5)
YIELD_DROP = 0.02                   # yield: the first stage whose e is this fraction below the control's
FIT_START_DECADES = 0.5             # the post-yield NCL is fitted from this far past yield (decades of σ)


def void_ratio(box_area: float, solid_area: float) -> float:
    """e = (A_box − A_solid) / A_solid."""
    if not (solid_area > 0) or box_area < solid_area:
        raise ValueError(f"void_ratio needs 0 < A_solid <= A_box, got A_box={box_area}, "
                         f"A_solid={solid_area}.")
    return (box_area - solid_area) / solid_area


def percent_finer(d: np.ndarray, area: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Percent by area of grains with diameter <= each of `sizes` [%].

    d, area: (n,) diameters [m] and areas [m²] of the grains; sizes: (m,) sieve sizes [m].
    """
    d = np.asarray(d, dtype=float)
    area = np.asarray(area, dtype=float)
    if d.shape != area.shape or d.ndim != 1 or len(d) == 0:
        raise ValueError("percent_finer needs two equal-length non-empty 1D arrays d and area.")
    order = np.argsort(d)
    cum = np.concatenate([[0.0], np.cumsum(area[order])])
    k = np.searchsorted(d[order], np.asarray(sizes, dtype=float), side="right")
    return 100.0 * cum[k] / cum[-1]


def sieve_sizes(d_lo: float, d_hi: float, n: int = 40) -> np.ndarray:
    """n log-spaced sizes from d_lo to d_hi [m]."""
    return np.geomspace(d_lo, d_hi, n)


def fractal_psd(sizes: np.ndarray, d_max: float, dimension: float) -> np.ndarray:
    """Percent finer of a fractal PSD, 100 (d/d_max)^(2−D), capped at 100."""
    return 100.0 * np.minimum(1.0, (np.asarray(sizes) / d_max) ** (2.0 - dimension))


def _check_range(d_min: float, d_max: float, dimension: float):
    if not (0 < d_min < d_max):
        raise ValueError(f"relative breakage needs 0 < d_min < d_max, got d_min={d_min!r}, "
                         f"d_max={d_max!r}.")
    if not dimension < 2.0:
        raise ValueError(f"the ultimate fractal dimension must be < 2 (2D, by area), got {dimension!r}.")


def ultimate_psd(sizes, d_min: float, d_max: float,
                 dimension: float = ULTIMATE_FRACTAL_DIMENSION) -> np.ndarray:
    """Percent finer of Einav's ultimate grading cut at d_min [%]: the fractal of dimension D of a
    material whose grains end at d_min, 100 (x^k − x_m^k)/(1 − x_m^k), x = d/d_max, x_m =
    d_min/d_max, k = 2 − D; 0 at and below d_min, 100 at and above d_max."""
    _check_range(d_min, d_max, dimension)
    k = 2.0 - dimension
    x = np.clip(np.asarray(sizes, dtype=float), d_min, d_max) / d_max
    xm = (d_min / d_max) ** k
    return 100.0 * (x ** k - xm) / (1.0 - xm)


def ultimate_log_integral(d_min: float, d_max: float,
                          dimension: float = ULTIMATE_FRACTAL_DIMENSION) -> float:
    """∫ F_u d(ln d) from d_min to d_max of `ultimate_psd` (F_u as a fraction), in closed form:
    [(1 − x_m^k)/k − x_m^k ln(d_max/d_min)] / (1 − x_m^k)."""
    _check_range(d_min, d_max, dimension)
    k = 2.0 - dimension
    xm = (d_min / d_max) ** k
    return float(((1.0 - xm) / k - xm * np.log(d_max / d_min)) / (1.0 - xm))


def log_integral(d, area, d_min: float, d_max: float) -> float:
    """∫ F d(ln d) from d_min to d_max of the area grading of grains (F as a fraction), exactly:
    Σ a_i ln(d_max / clip(d_i, d_min, d_max)) / Σ a_i. A grain finer than d_min is in F over the
    whole range, as one at d_min; one coarser than d_max nowhere in it."""
    d = np.asarray(d, dtype=float)
    area = np.asarray(area, dtype=float)
    if d.shape != area.shape or d.ndim != 1 or len(d) == 0 or not (area.sum() > 0):
        raise ValueError("log_integral needs two equal-length non-empty 1D arrays d and area "
                         "with a positive total area.")
    return float(np.sum(area * np.log(d_max / np.clip(d, d_min, d_max))) / area.sum())


def _ultimate_antiderivative(y, xm: float, k: float):
    """∫ F_u dy of `ultimate_psd` (as a fraction) at y = ln(d/d_max) ≤ 0, above d_min:
    (e^(ky)/k − x_m y) / (1 − x_m)."""
    return (np.exp(k * y) / k - xm * y) / (1.0 - xm)


def _log_integral_below_ultimate(d, area, d_min: float, d_max: float, dimension: float) -> float:
    """∫ min(F, F_u) d(ln d) from d_min to d_max, exactly: F (the area grading, grains finer than
    d_min at d_min) is constant between two grain sizes, F_u increasing, so on each such interval
    the integral is F_u's up to where F_u reaches F (closed form, `_ultimate_antiderivative`),
    F's after."""
    k = 2.0 - dimension
    xm = (d_min / d_max) ** k
    d = np.clip(np.asarray(d, dtype=float), d_min, None)
    area = np.asarray(area, dtype=float)
    inside = d < d_max
    order = np.argsort(d[inside])
    y_grains = np.log(d[inside][order] / d_max)
    # F on [y_j, y_{j+1}): the area at sizes ≤ y_j; the ends y(d_min) and 0 (d_max)
    y = np.concatenate([[np.log(d_min / d_max)], y_grains, [0.0]])
    level = np.concatenate([[0.0], np.cumsum(area[inside][order])]) / area.sum()
    lo, hi = y[:-1], y[1:]
    # where F_u = level: x^k = x_m + level (1 − x_m)
    cross = np.log(np.clip(xm + level * (1.0 - xm), xm, 1.0)) / k
    t = np.clip(cross, lo, hi)
    return float(np.sum(_ultimate_antiderivative(t, xm, k) - _ultimate_antiderivative(lo, xm, k)
                        + level * (hi - t)))


def _breakage_potential(d0, area0, d_min: float, d_max: float, dimension: float):
    """(∫ F_0, B_p = ∫ (F_u − F_0)) in d(ln d) from d_min to d_max; B_p must be positive."""
    i0 = log_integral(d0, area0, d_min, d_max)
    bp = ultimate_log_integral(d_min, d_max, dimension) - i0
    if not (bp > 0):
        raise ValueError(f"the initial grading is not coarser than the ultimate one between "
                         f"d_min={d_min!r} and d_max={d_max!r} (B_p = {bp!r}).")
    return i0, bp


def relative_breakage_of(d0, area0, d, area, d_min: float, d_max: float,
                         dimension: float = ULTIMATE_FRACTAL_DIMENSION) -> float:
    """Einav's (2007) relative breakage of a grading of grains, B_r = B_t / B_p, in [0, 1]:

        B_t = ∫ (min(F, F_u) − F_0) d(ln d),   B_p = ∫ (F_u − F_0) d(ln d),   from d_min to d_max,

    F, F_0 the current and initial area gradings (fractions), F_u the ultimate one cut at d_min
    (`ultimate_psd`, D = 1.5 in 2D by area; Einav's by mass in 3D is (d/d_M)^(3−α), α ≈ 2.5–2.6).
    d_min: the smallest size considered (the material's unbreakable diameter); grains finer than
    it count as at d_min (they are in F(d_min)): the chips a run makes below d_min are crushed
    material, not outside the measure. Exact (no sieves: `log_integral`, closed forms of F_u).

    0 for the initial grading, 1 for the ultimate one, linear in between for F_0 ≤ F ≤ F_u. The
    ultimate grading is the end of crushing in Einav's measure, so a grading finer than it at some
    size counts there as the ultimate (the min): B_r is bounded by construction, as DESIGN.md
    defines it, and how far a grading passes the ultimate is measured on its own by
    `ultimate_overshoot` (a run that breaks nearly every initial grain keeps almost no area above
    d_max/2, where the ultimate keeps 29 %: it has B_r near 1 and an overshoot, not B_r > 1).
    Clipped to [0, 1] against rounding (and an initial grading finer than F_u somewhere).
    d0, area0: (n0,), d, area: (n,) diameters [m] and areas [m²]; d_min, d_max [m]."""
    i0, bp = _breakage_potential(d0, area0, d_min, d_max, dimension)
    log_integral(d, area, d_min, d_max)                          # the same checks of d and area
    bt = _log_integral_below_ultimate(d, area, d_min, d_max, dimension) - i0
    return float(np.clip(bt / bp, 0.0, 1.0))


def ultimate_overshoot(d0, area0, d, area, d_min: float, d_max: float,
                       dimension: float = ULTIMATE_FRACTAL_DIMENSION) -> float:
    """How far a grading is finer than Einav's ultimate one: ∫ max(F − F_u, 0) d(ln d) / B_p from
    d_min to d_max, exactly, in the units of B_r: what `relative_breakage_of` leaves out when it
    counts F as at most F_u. 0 when F ≤ F_u at every size; the unbounded ratio ∫ (F − F_0) / B_p
    is B_r + this (for an initial grading coarser than the ultimate at every size)."""
    i0, bp = _breakage_potential(d0, area0, d_min, d_max, dimension)
    over = log_integral(d, area, d_min, d_max) - _log_integral_below_ultimate(d, area, d_min, d_max,
                                                                               dimension)
    return float(max(over, 0.0) / bp)


def relative_breakage(sizes, initial, current, d_max: float,
                      dimension: float = ULTIMATE_FRACTAL_DIMENSION, d_min: float | None = None) -> float:
    """Einav's B_r (`relative_breakage_of`, bounded: F counts as at most F_u) of gradings given as
    percent finer at sieve sizes, as psd.csv holds them: trapezoid on log d from d_min (default sizes[0]) to d_max, F and F_0
    interpolated on log d at d_min and d_max, the ultimate cut at d_min.

    sizes: (m,) increasing [m], spanning [d_min, d_max]; initial, current: (m,) percent finer.
    The trapezoid of a step-function grading differs from the exact grain sum by the sieve
    spacing: on psd.csv's 40 sieves (tests: a few 1e-3 of B_r)."""
    s = np.asarray(sizes, dtype=float)
    lo = float(s[0]) if d_min is None else float(d_min)
    if s.ndim != 1 or len(s) < 2 or np.any(np.diff(s) <= 0) or s[0] > lo * (1 + 1e-12) \
            or s[-1] < d_max * (1 - 1e-12):
        raise ValueError(f"relative_breakage needs increasing sieve sizes spanning d_min={lo!r} "
                         f"to d_max={d_max!r}, got {s[0]!r} to {s[-1]!r}.")
    x = np.log(s)
    xs = np.concatenate([[np.log(lo)], x[(x > np.log(lo)) & (x < np.log(d_max))], [np.log(d_max)]])
    f0 = np.interp(xs, x, np.asarray(initial, dtype=float))
    f = np.interp(xs, x, np.asarray(current, dtype=float))
    fu = ultimate_psd(np.exp(xs), lo, d_max, dimension)
    bp = np.trapezoid(fu - f0, xs)
    if not (bp > 0):
        raise ValueError(f"the initial grading is not coarser than the ultimate one between "
                         f"d_min={lo!r} and d_max={d_max!r} (B_p = {bp!r}).")
    return float(np.clip(np.trapezoid(np.minimum(f, fu) - f0, xs) / bp, 0.0, 1.0))


@dataclass(frozen=True)
class FractalFit:
    """Least-squares fit of log F = (2 − D) log d + c to a PSD (2D, by area).

    dimension: D; d_lo, d_hi: the sizes [m] the fit spans; r2: coefficient of determination of the
    fit in log–log; n: sieve sizes used; slope, intercept: of log10 F [%] vs log10 d [m]."""

    dimension: float
    d_lo: float
    d_hi: float
    r2: float
    n: int
    slope: float
    intercept: float

    @property
    def decades(self) -> float:
        """How many decades of size the fit spans."""
        return float(np.log10(self.d_hi / self.d_lo)) if self.n else 0.0

    @property
    def self_similar(self) -> bool:
        """Straight over at least SELF_SIMILAR_DECADES (1) of size: a power law, not a flank."""
        return self.decades >= SELF_SIMILAR_DECADES - 1e-9


NO_FIT = FractalFit(float("nan"), float("nan"), float("nan"), float("nan"), 0, float("nan"), float("nan"))


def fractal_fit(d: np.ndarray, area: np.ndarray, d_fit_max: float | None = None,
                n_sizes: int = 30, f_min: float = 0.0) -> FractalFit:
    """Fractal fit F ∝ d^(2−D) of a PSD on log-spaced sizes from the smallest grain up to
    d_fit_max (default: the largest grain), where f_min ≤ F < 100 % (f_min in percent: leave out a
    sparse tail of chips). NO_FIT (nan) when fewer than 3 sizes qualify."""
    d = np.asarray(d, dtype=float)
    hi = float(d.max()) if d_fit_max is None else float(d_fit_max)
    if not (hi > d.min()):
        return NO_FIT
    sizes = np.geomspace(float(d.min()), hi, n_sizes)
    f = percent_finer(d, area, sizes)
    ok = (f >= max(f_min, 0.0)) & (f > 0) & (f < 100)
    if ok.sum() < 3:
        return NO_FIT
    x, y = np.log10(sizes[ok]), np.log10(f[ok])
    slope, intercept = np.polyfit(x, y, 1)
    res = y - (slope * x + intercept)
    ss = np.sum((y - y.mean()) ** 2)
    r2 = 1.0 - float(np.sum(res ** 2) / ss) if ss > 0 else 1.0
    return FractalFit(float(2.0 - slope), float(sizes[ok][0]), float(sizes[ok][-1]), r2, int(ok.sum()),
                      float(slope), float(intercept))


SELF_SIMILAR_R2 = 0.98        # a straight stretch of log F – log d: R² at least this ...
SELF_SIMILAR_SLOPE_TOL = 0.15  # ... and every local slope within this of the fit's (in D)
SELF_SIMILAR_DECADES = 1.0     # a grading is self-similar over at least this many decades


def self_similar_fit(d, area, d_hi: float | None = None, d_lo: float | None = None,
                     per_decade: int = 10, r2_min: float = SELF_SIMILAR_R2,
                     slope_tol: float = SELF_SIMILAR_SLOPE_TOL, local_decades: float = 0.3) -> FractalFit:
    """D fitted over the self-similar range only: the longest stretch of sizes, between d_lo
    (default: the smallest grain) and d_hi (default: the largest), over which log F vs log d is
    straight; NO_FIT when no stretch of `local_decades` is.

    On sizes from d_lo to d_hi log-spaced at least `per_decade` a decade (F > 0 and below 100 %
    there), every window of at least `local_decades` is fitted by least squares; it is straight
    when R² ≥ r2_min and every local slope (least squares over `local_decades` inside it) lies
    within slope_tol of the window's slope. A flat window (no grains in it) is not straight: a
    power law has grains at every size. The longest straight window wins (the higher R² between
    equals). One fit over a fixed range says little: a hump's flank or a grading bending under a
    pile of unbreakable chips fits a line with R² 0.92–0.95 (the comminution run at 50–90 MPa).
    Returns a FractalFit:
    D = 2 − slope, its range d_lo to d_hi [m] and `decades`, R², the sizes used."""
    d = np.asarray(d, dtype=float)
    area = np.asarray(area, dtype=float)
    if d.shape != area.shape or d.ndim != 1 or len(d) == 0:
        raise ValueError("self_similar_fit needs two equal-length non-empty 1D arrays d and area.")
    lo = float(d.min()) if d_lo is None else max(float(d_lo), float(d.min()))
    hi = float(d.max()) if d_hi is None else float(d_hi)
    m = max(2, int(round(local_decades * per_decade))) + 1          # points of a local fit
    n_sizes = int(np.ceil(np.log10(hi / lo) * per_decade - 1e-9)) + 1 if hi > lo else 0
    if n_sizes < m:
        return NO_FIT
    sizes = np.geomspace(lo, hi, n_sizes)                   # at most 1/per_decade apart
    f = percent_finer(d, area, sizes)
    ok = (f > 0) & (f < 100)
    x_all, y_all = np.log10(sizes), np.log10(np.where(ok, f, 1.0))
    best = None
    # runs of consecutive usable sizes; windows never straddle a gap
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2]):
        x, y = x_all[a:b], y_all[a:b]
        if len(x) < m:
            continue
        # local slopes of every m-point window, least squares
        xs = np.lib.stride_tricks.sliding_window_view(x, m)
        ys = np.lib.stride_tricks.sliding_window_view(y, m)
        xc = xs - xs.mean(axis=1, keepdims=True)
        local = np.sum(xc * (ys - ys.mean(axis=1, keepdims=True)), axis=1) / np.sum(xc ** 2, axis=1)
        for i in range(len(x) - m + 1):
            for j in range(len(x), i + m - 1, -1):              # longest first
                if best is not None and x[j - 1] - x[i] < best[0] - 1e-12:
                    break
                xw, yw = x[i:j], y[i:j]
                slope, intercept = np.polyfit(xw, yw, 1)
                if np.ptp(yw) < 1e-9:                              # flat: no grains in it
                    continue
                r2 = 1.0 - float(np.sum((yw - slope * xw - intercept) ** 2) / np.sum((yw - yw.mean()) ** 2))
                if r2 < r2_min or np.max(np.abs(local[i:j - m + 1] - slope)) > slope_tol:
                    continue
                cand = (x[j - 1] - x[i], r2, a + i, a + j, float(slope), float(intercept))
                if best is None or cand[0] > best[0] + 1e-12 or (abs(cand[0] - best[0]) <= 1e-12
                                                                  and r2 > best[1]):
                    best = cand
                break
    if best is None:
        return NO_FIT
    _, r2, i, j, slope, intercept = best
    return FractalFit(2.0 - slope, float(sizes[i]), float(sizes[j - 1]), float(r2), int(j - i), slope,
                      intercept)


@dataclass(frozen=True)
class Hump:
    """The modal window of a grading: share, the area fraction of the grains in [d_lo, d_hi]
    (d_hi = d_lo 10^width) of those considered; d_lo, d_hi [m]."""

    share: float
    d_lo: float
    d_hi: float


NO_HUMP = Hump(float("nan"), float("nan"), float("nan"))


def power_law_hump_share(dimension: float, width: float = 0.5) -> float:
    """The modal share a power law F ∝ d^(2−D) spanning more than `width` decades below its cap
    gives: its top window, 1 − 10^(−(2−D) width) (0.44 at D = 1.5, 0.68 at 1, 0.78 at 0.7)."""
    return float(1.0 - 10.0 ** (-(2.0 - dimension) * width))


def hump(d, area, d_hi: float | None = None, width: float = 0.5) -> Hump:
    """The area share of the modal half-decade (`width` decades) of d: the largest fraction of
    the area of the grains with d ≤ d_hi (default: all) that lies in one window [x, x 10^width],
    found exactly over the windows starting at each grain. NO_HUMP without grains.

    By area a power law puts much of its area high: its modal window is its top one, with
    `power_law_hump_share` of the area (0.44 at D = 1.5). A share above that of the D a fit
    reports, or a modal window well inside the range, is a hump, not a power law."""
    d = np.asarray(d, dtype=float)
    area = np.asarray(area, dtype=float)
    if d.shape != area.shape or d.ndim != 1:
        raise ValueError("hump needs two equal-length 1D arrays d and area.")
    keep = d <= (np.inf if d_hi is None else d_hi)
    d, area = d[keep], area[keep]
    if len(d) == 0 or not (area.sum() > 0):
        return NO_HUMP
    order = np.argsort(d)
    x, a = np.log10(d[order]), area[order]
    cum = np.concatenate([[0.0], np.cumsum(a)])
    end = np.searchsorted(x, x + width * (1 + 1e-12), side="right")
    inside = cum[end] - cum[:-1]
    k = int(np.argmax(inside))
    return Hump(float(inside[k] / cum[-1]), float(10 ** x[k]), float(10 ** (x[k] + width)))


def fractal_dimension(d: np.ndarray, area: np.ndarray, d_fit_max: float | None = None,
                      n_sizes: int = 30, f_min: float = 0.0) -> float:
    """Fractal dimension D of a PSD (`fractal_fit`'s), nan when fewer than 3 sizes qualify."""
    return fractal_fit(d, area, d_fit_max, n_sizes, f_min).dimension


# --- re-breakage and survival -----------------------------------------------------------------
def dimension_from_rebreakage(p, n_children: int = 4):
    """D of the grading hierarchical fragmentation leaves when every breaking grain splits into
    n_children equal pieces and each piece breaks again with probability p, in 2D by area:

        D = 2 + 2 ln p / ln n      (n = 4, Sammis' square into four halves: D = 2 + log2 p).

    Derivation: a piece of generation k holds 1/n^k of its initial grain's area, so its size is
    d_k = d_0 n^(−k/2). Of the n pieces of a breaking grain n p break again: generation k has
    n (n p)^(k−1) pieces per initial grain, a share 1 − p of them unbroken, holding (1 − p) p^(k−1)
    of its area. The area finer than d_k is Σ_{j≥k} (1 − p) p^(j−1) = p^(k−1), exactly so also in
    a tree that ends at a last generation K whose pieces cannot break (they hold p^(K−1)). So
    F(d_k) ∝ p^k = (d_k/d_0)^(−2 ln p/ln n), and F ∝ d^(2−D) gives D (by number,
    N(>d_k) ∝ (n p)^k = (d_k/d_0)^(−D): the same D). D = 1.5 needs p = 0.71 at n = 4 (0.84 at
    n = 2); n p = 1, one piece breaking again per breakage, gives D = 0.
    p: a share or an array of them; n_children: pieces per breakage (≥ 2)."""
    p = np.asarray(p, dtype=float)
    if n_children < 2:
        raise ValueError(f"n_children must be an integer >= 2, got {n_children!r}.")
    with np.errstate(divide="ignore", invalid="ignore"):
        out = 2.0 + 2.0 * np.log(p) / np.log(n_children)
    return float(out) if out.ndim == 0 else out


@dataclass(frozen=True)
class Rebreakage:
    """Re-breakage by generation from a run's breakage events (events.csv).

    generation: (G,) g = 1..G, G one above the highest generation that broke; events: (G,)
    breakages of grains of generation g; fragments: (G,) fragments of generation g made (by the
    events of generation g − 1); share: (G,) P_g = events / fragments (nan where none were made);
    pooled: Σ events / Σ fragments over g = 1..max(G − 1, 1) — in a run that ends while grains still
    break, weighed toward young fragments that had no stages left to break in (`rebreakage_by_age`
    counts by age instead); mean_fragments: fragments per breakage, over all events."""

    generation: np.ndarray
    events: np.ndarray
    fragments: np.ndarray
    share: np.ndarray
    pooled: float
    mean_fragments: float

    def dimension(self, n_children: int = 4) -> float:
        """D = 2 + 2 ln P / ln n of the pooled P (`dimension_from_rebreakage`; n = 4: 2 + log2 P)."""
        return dimension_from_rebreakage(self.pooled, n_children)


def rebreakage(generation, n_fragments) -> Rebreakage:
    """P_g, the share of generation g's fragments that break again, per generation and pooled.

    generation, n_fragments: (n,) per breakage event, the generation of the grain that broke (0:
    an initial grain) and the fragments it made (events.csv columns). The youngest generation G,
    made by the breakages of the highest generation that broke, has by construction not broken:
    the pool leaves it out (unless it is generation 1), since in a growing tree it is the most
    numerous and would pull P to 0 (a tree with P = 0.7 of seven generations pools 0.25 with
    it). Fragments of the last generations pooled had less time to break, some escaped the
    box, and chips below d_min cannot: P is a lower bound of the share that would break."""
    g = np.asarray(generation)
    nf = np.asarray(n_fragments)
    if g.shape != nf.shape or g.ndim != 1:
        raise ValueError("rebreakage needs two equal-length 1D arrays generation and n_fragments.")
    if len(g) and (np.any(g < 0) or np.any(nf < 0)):
        raise ValueError("rebreakage needs generations and fragment counts >= 0.")
    top = int(g.max()) + 1 if len(g) else 0                 # G
    gi = g.astype(int)
    events = np.bincount(gi, minlength=top + 1)[1:top + 1]
    made = np.bincount(gi, weights=nf, minlength=top)[:top]  # made[k]: of generation k + 1
    with np.errstate(divide="ignore", invalid="ignore"):
        share = np.where(made > 0, events / np.where(made > 0, made, 1), np.nan)
    pool = slice(0, max(top - 1, 1))
    total = made[pool].sum()
    return Rebreakage(np.arange(1, top + 1), events.astype(int), made.astype(int), share,
                      float(events[pool].sum() / total) if total > 0 else float("nan"),
                      float(nf.mean()) if len(nf) else float("nan"))


@dataclass(frozen=True)
class RebreakageByAge:
    """Re-breakage of fragments by the stage they were made in, from a run's events.

    stage: (S,) the stages 0..S − 1 of the run; made: (S,) fragments made in stage s; broke: (S, S)
    broke[s, a], the share of stage s's fragments that had broken again by the end of stage s + a
    (nan where s + a lies past the run's last stage, or nothing was made in s)."""

    stage: np.ndarray
    made: np.ndarray
    broke: np.ndarray

    def within(self, age: int) -> float:
        """The share of fragments broken again by the end of the age-th stage after the one that
        made them (0: in the same stage), pooled over the stages old enough to tell; nan if none."""
        if not (isinstance(age, (int, np.integer)) and 0 <= age < len(self.stage)):
            raise ValueError(f"age must be a whole number of stages in [0, {len(self.stage) - 1}], "
                             f"got {age!r}.")
        s = np.arange(len(self.stage) - age)
        made = self.made[s]
        total = made.sum()
        return float(np.nansum(made * self.broke[s, age]) / total) if total > 0 else float("nan")


def _makers(parent, generation, n_fragments, n_initial: int):
    """(frag, maker, start): which events broke a fragment (parent ≥ n_initial), for those the event
    that made it, and each event's first fragment id — the ids of the initial grains are
    0..n_initial − 1 and each event's fragments are numbered in turn after them (a granbreak World's
    order). ValueError if they are not."""
    par, gen, nf = (np.asarray(a).astype(int) for a in (parent, generation, n_fragments))
    start = n_initial + np.cumsum(nf) - nf                 # the id of event k's first fragment
    frag = par >= n_initial
    maker = np.searchsorted(start, par[frag], side="right") - 1
    if np.any(maker < 0) or np.any(maker >= np.flatnonzero(frag)) \
            or np.any(par[frag] >= start[maker] + nf[maker]) or np.any(gen[maker] + 1 != gen[frag]):
        raise ValueError("the events' grain ids do not follow the order their fragments were made "
                         "in (initial grains 0..n_initial − 1, then each event's fragments in turn).")
    return frag, maker, start


def largest_piece(parent, generation, n_fragments, d, n_initial: int, final_id, final_d) -> np.ndarray:
    """Per breakage event, the largest of its pieces' areas over the broken grain's: near 1/n for a
    split into n similar pieces, near 1 for a chip off a grain that stays almost whole.

    parent, generation, n_fragments, d: (n,) per event (events.csv, d the broken grain's
    area-equivalent diameter); n_initial: as in `rebreakage_by_age` (the ids' order); final_id,
    final_d: the grains at the end (ids and d). A piece's area is that of its own event if it broke
    again, else that of the final grain; nan for an event with a piece in neither (it escaped).
    Returns (n,)."""
    par = np.asarray(parent).astype(int)
    nf = np.asarray(n_fragments).astype(int)
    d = np.asarray(d, dtype=float)
    fid, fd = np.asarray(final_id).astype(int), np.asarray(final_d, dtype=float)
    if not (par.shape == nf.shape == d.shape) or fid.shape != fd.shape:
        raise ValueError("largest_piece needs equal-length event arrays and equal-length final ids and d.")
    if len(par) == 0:
        return np.zeros(0)
    if np.any(nf < 1):
        raise ValueError("largest_piece needs events with at least one fragment each.")
    frag, _, start = _makers(par, generation, nf, n_initial)
    if len(fid) and (fid.max() >= n_initial + nf.sum() or fid.min() < 0):
        raise ValueError("largest_piece: a final grain's id is not one the events made.")
    area = np.full(int(nf.sum()), np.nan)                  # of the fragments, by id − n_initial
    late = fid >= n_initial
    area[fid[late] - n_initial] = fd[late] ** 2
    area[par[frag] - n_initial] = d[frag] ** 2
    return np.maximum.reduceat(area, start - n_initial) / d ** 2


def rebreakage_by_age(parent, stage, generation, n_fragments, n_initial: int,
                      n_stages: int | None = None) -> RebreakageByAge:
    """The share of fragments that break again within a number of stages of being made.

    A run's P_g and its pool (`rebreakage`) mix old generations, which had the stress rise of many
    stages to break again, with young ones made in the last stages, which had none; since a growing
    tree is mostly young, the pool of a run that ends while grains still break is weighed toward the
    censored ones (in the lever runs of docs/comminution.md it lies within 0.02 of 1/n̄, n̄ the
    fragments a breakage). Counted by age instead, each share compares fragments that had the same
    stages to break in.

    parent, stage, generation, n_fragments: (n,) per breakage event in the order of events.csv
    (the broken grain's id, the stage, its generation, the fragments it made); n_initial: the initial
    grains, ids 0..n_initial − 1, the fragments then numbered in the order they were made (as a
    granbreak World does); n_stages: the stages the run completed (None: up to the last event's).
    Raises ValueError if the ids do not follow that order (events from another numbering)."""
    par, st, gen, nf = (np.asarray(a) for a in (parent, stage, generation, n_fragments))
    if not (par.shape == st.shape == gen.shape == nf.shape) or par.ndim != 1:
        raise ValueError("rebreakage_by_age needs four equal-length 1D arrays parent, stage, "
                         "generation and n_fragments.")
    if len(st) and (np.any(st < 0) or np.any(nf < 0) or np.any(par < 0)):
        raise ValueError("rebreakage_by_age needs ids, stages and fragment counts >= 0.")
    last = int(st.max()) + 1 if len(st) else 0
    S = last if n_stages is None else int(n_stages)
    if S < last:
        raise ValueError(f"n_stages = {n_stages} is below the stages the events reach ({last}).")
    st, nf = st.astype(int), nf.astype(int)
    frag, maker, _ = _makers(par, gen, nf, n_initial)
    made = np.bincount(st, weights=nf, minlength=S)[:S]
    born = st[maker]
    if np.any(st[frag] < born):
        raise ValueError("rebreakage_by_age needs the events in the order they happened (a fragment "
                         "broke in a stage before the one that made it).")
    hits = np.zeros((S, S))
    np.add.at(hits, (born, st[frag] - born), 1.0)
    broke = np.full((S, S), np.nan)
    for s in range(S):
        if made[s] > 0:
            broke[s, :S - s] = np.cumsum(hits[s, :S - s]) / made[s]
    return RebreakageByAge(np.arange(S), made.astype(int), broke)


@dataclass(frozen=True)
class SizeClasses:
    """Counts per size class [edges[i], edges[i+1]) of d [m]: edges (m + 1,), and per class the
    counts and share named by the function that made it."""

    edges: np.ndarray
    total: np.ndarray
    count: np.ndarray
    share: np.ndarray


def _classes(edges, d):
    e = np.asarray(edges, dtype=float)
    if e.ndim != 1 or len(e) < 2 or np.any(np.diff(e) <= 0):
        raise ValueError("size-class edges must be an increasing 1D array of at least 2 sizes [m].")
    k = np.searchsorted(e, np.asarray(d, dtype=float), side="right") - 1
    return e, np.where((k >= 0) & (k < len(e) - 1), k, -1)


def _per_class(edges, d, hit) -> SizeClasses:
    e, k = _classes(edges, d)
    m = len(e) - 1
    inside = k >= 0
    total = np.bincount(k[inside], minlength=m)
    count = np.bincount(k[inside], weights=np.asarray(hit, dtype=float)[inside], minlength=m)
    with np.errstate(divide="ignore", invalid="ignore"):
        share = np.where(total > 0, count / np.where(total > 0, total, 1), np.nan)
    return SizeClasses(e, total.astype(int), count.astype(int), share)


def breakage_by_size(edges, event_d) -> np.ndarray:
    """Breakages per size class: events by the diameter of the grain that broke [m]; (m,)."""
    e, k = _classes(edges, event_d)
    return np.bincount(k[k >= 0], minlength=len(e) - 1).astype(int)


def rebreakage_by_size(edges, event_d, event_generation, survivor_d, survivor_generation) -> SizeClasses:
    """The share of fragments of each size class that broke again.

    Every fragment (generation ≥ 1) the run made either broke again — an event of generation ≥ 1,
    with its diameter event_d — or is still there at the end (survivor_d, survivor_generation:
    the final grains). Per class: total, the fragments seen; count, those that broke; share.
    (Fragments that escaped the box are in neither.)"""
    ed, eg = np.asarray(event_d, dtype=float), np.asarray(event_generation)
    sd, sg = np.asarray(survivor_d, dtype=float), np.asarray(survivor_generation)
    if ed.shape != eg.shape or sd.shape != sg.shape:
        raise ValueError("rebreakage_by_size needs equal-length d and generation arrays for the "
                         "events and for the survivors.")
    broke, alive = ed[eg >= 1], sd[sg >= 1]
    return _per_class(edges, np.concatenate([broke, alive]),
                      np.concatenate([np.ones(len(broke)), np.zeros(len(alive))]))


def survival_by_size(edges, d_initial, alive) -> SizeClasses:
    """Survival of the initial grains per size class: total, the initial grains of the class;
    count, those still unbroken at the end; share = count / total.

    d_initial: (n,) the initial grains' diameters [m]; alive: (n,) bool, unbroken at the end.
    From a run: the final grains of generation 0 (alive) and the events of generation 0 (their
    d is the initial grain's: a grain changes only by breaking)."""
    d = np.asarray(d_initial, dtype=float)
    a = np.asarray(alive, dtype=bool)
    if d.shape != a.shape or d.ndim != 1:
        raise ValueError("survival_by_size needs equal-length 1D arrays d_initial and alive.")
    return _per_class(edges, d, a)


def ncl_slope(sigma: np.ndarray, e: np.ndarray, start: int = 0) -> float:
    """Slope of the NCL in log e – log σ (least squares), over the stages from `start` on."""
    s = np.asarray(sigma, dtype=float)[start:]
    v = np.asarray(e, dtype=float)[start:]
    if len(s) < 2:
        return float("nan")
    return float(np.polyfit(np.log10(s), np.log10(v), 1)[0])


def yield_stage(n_events: np.ndarray, e=None, e_control=None, drop: float = YIELD_DROP) -> int:
    """Stage of yield: the first whose void ratio e is `drop` (2 %) below the unbreakable
    control's e_control at the same stage, e ≤ (1 − drop) e_control (stages beyond the shorter of
    the two are not compared); without a control, the first stage with breakage.
    len(n_events) when there is none."""
    n = np.asarray(n_events)
    if e is not None and e_control is not None:
        e, ec = np.asarray(e, dtype=float), np.asarray(e_control, dtype=float)
        k = min(len(e), len(ec))
        idx = np.flatnonzero(e[:k] <= (1.0 - drop) * ec[:k])
        return int(idx[0]) if len(idx) else len(n)
    idx = np.flatnonzero(n > 0)
    return int(idx[0]) if len(idx) else len(n)


@dataclass(frozen=True)
class NCLFit:
    """The normal compression line past yield, on log e – log σ.

    yield_stage (len(stages) when none) and yield_stress [Pa]; start: first stage of the fit
    (FIT_START_DECADES past yield); slope, intercept: of log10 e vs log10 σ [Pa] (nan with fewer
    than `min_stages`); predicted: McDowell's slope −(2 − D)/b in 2D, from the measured D."""

    yield_stage: int
    yield_stress: float
    start: int
    n: int
    slope: float
    intercept: float
    predicted: float

    @property
    def agreement(self) -> float:
        """slope / predicted (1: McDowell's law holds); nan where either is undefined."""
        ok = np.isfinite(self.slope) and np.isfinite(self.predicted) and self.predicted != 0
        return float(self.slope / self.predicted) if ok else float("nan")


def mcdowell_slope(dimension: float, b: float) -> float:
    """McDowell's NCL slope d log e / d log σ past yield in 2D: −(2 − D)/b (3D: −(3 − D)/b), for
    a fractal PSD of dimension D and strengths σ_f ∝ d^−b; nan for b = 0."""
    return -(2.0 - dimension) / b if b > 0 and np.isfinite(dimension) else float("nan")


def ncl_fit(sigma, e, yield_at: int, dimension: float, b: float, min_stages: int = 3,
            start_decades: float = FIT_START_DECADES) -> NCLFit:
    """Least-squares NCL slope on log e – log σ from `start_decades` past the yield stage to the end."""
    s, v = np.asarray(sigma, dtype=float), np.asarray(e, dtype=float)
    pred = mcdowell_slope(dimension, b)
    if yield_at >= len(s):
        return NCLFit(yield_at, float("nan"), len(s), 0, float("nan"), float("nan"), pred)
    sy = float(s[yield_at])
    start = int(np.searchsorted(s, sy * 10 ** start_decades * (1 - 1e-9)))
    n = len(s) - start
    if n < min_stages:
        return NCLFit(yield_at, sy, start, n, float("nan"), float("nan"), pred)
    slope, intercept = np.polyfit(np.log10(s[start:]), np.log10(v[start:]), 1)
    return NCLFit(yield_at, sy, start, n, float(slope), float(intercept), pred)


_MOVED = {"plot_ncl": "granbreak.dem.outputs.figures", "plot_psd": "granbreak.dem.outputs.figures",
          "plot_packing": "granbreak.dem.outputs.figures"}


def __getattr__(name):
    """The figures moved to granbreak.dem.outputs.figures: the old names warn, naming it."""
    if name in _MOVED:
        import importlib
        import warnings
        warnings.warn(f"granbreak.dem.analysis.{name} is deprecated: import it from {_MOVED[name]} "
                      f"({_MOVED[name]}.{name}).", DeprecationWarning, stacklevel=2)
        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
