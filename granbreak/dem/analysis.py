"""Records of a compression run: PSD, void ratio, relative breakage, fractal dimension, NCL; plots.

2D conventions: a grain's size is its area-equivalent diameter d = sqrt(4A/π); the PSD is the
percent by area finer than d; a fractal PSD is F(d) = (d/d_max)^(2−D) in percent/100 (the 2D
analogue of (d/d_max)^(3−D) by mass in 3D).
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


def relative_breakage(sizes, initial, current, d_max: float,
                      dimension: float = ULTIMATE_FRACTAL_DIMENSION) -> float:
    """Einav's relative breakage B_r = ∫(F − F0) dlog d / ∫(F_u − F0) dlog d over `sizes`.

    initial, current: percent finer of the initial and present PSD at `sizes` (log-spaced, from
    the smallest size considered, d_m, to d_max); F_u the fractal ultimate PSD of dimension D.
    """
    x = np.log(np.asarray(sizes, dtype=float))
    f0 = np.asarray(initial, dtype=float)
    f = np.asarray(current, dtype=float)
    fu = np.maximum(fractal_psd(sizes, d_max, dimension), f0)
    bp = np.trapezoid(fu - f0, x)
    if not (bp > 0):
        raise ValueError("The ultimate PSD is not coarser-bounded above the initial one on these sizes.")
    return float(np.trapezoid(f - f0, x) / bp)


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


def fractal_dimension(d: np.ndarray, area: np.ndarray, d_fit_max: float | None = None,
                      n_sizes: int = 30, f_min: float = 0.0) -> float:
    """Fractal dimension D of a PSD (`fractal_fit`'s), nan when fewer than 3 sizes qualify."""
    return fractal_fit(d, area, d_fit_max, n_sizes, f_min).dimension


def ncl_slope(sigma: np.ndarray, e: np.ndarray, start: int = 0) -> float:
    """Slope of the NCL in log e – log σ (least squares), over the stages from `start` on."""
    s = np.asarray(sigma, dtype=float)[start:]
    v = np.asarray(e, dtype=float)[start:]
    if len(s) < 2:
        return float("nan")
    return float(np.polyfit(np.log10(s), np.log10(v), 1)[0])


def yield_stage(n_events: np.ndarray, e=None, e_control=None, drop: float = YIELD_DROP) -> int:
    """Stage of yield: the first whose void ratio e is `drop` below the unbreakable control's
    e_control (same stages); without a control, the first stage with breakage.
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


# --- figures ------------------------------------------------------------------------------------
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_ncl(path, curves: dict, fit: NCLFit | None = None):
    """ncl.png: void ratio vs σ_v, on lin–log and on log–log axes; curves: label -> (sigma [Pa], e),
    the first being the run. fit: its post-yield NCLFit, drawn on the log–log panel with McDowell's
    slope from the measured D beside it, and the yield stress marked on both."""
    plt = _plt()
    from matplotlib.ticker import LogLocator, ScalarFormatter
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
    for ax in axes:
        for label, (s, e) in curves.items():
            ax.plot(s, e, "o-", ms=4, label=label)
        ax.set_xscale("log")
        ax.set_xlabel("vertical stress σ_v [Pa]")
        ax.grid(True, which="both", alpha=0.3)
    axes[1].set_yscale("log")
    axes[1].yaxis.set_major_locator(LogLocator(subs=(1.0, 1.5, 2.0, 3.0, 5.0, 7.0)))
    axes[1].yaxis.set_major_formatter(ScalarFormatter())
    axes[1].yaxis.set_minor_formatter(plt.NullFormatter())
    axes[0].set_ylabel("void ratio e [–]")
    axes[1].set_ylabel("void ratio e [–] (log)")
    axes[0].set_title("Normal compression line")
    axes[1].set_title("log e – log σ_v")
    if fit is not None and np.isfinite(fit.yield_stress):
        for ax in axes:
            ax.axvline(fit.yield_stress, color="0.5", ls=":", label=f"yield {fit.yield_stress:.2g} Pa")
        s = np.asarray(next(iter(curves.values()))[0], dtype=float)[fit.start:]
        if np.isfinite(fit.slope) and len(s):
            x = np.log10(s)
            axes[1].plot(s, 10 ** (fit.intercept + fit.slope * x), "k-", lw=1.5,
                         label=f"fit past yield: slope {fit.slope:.3f}")
            if np.isfinite(fit.predicted):     # McDowell's line through the fit's first point
                y0 = fit.intercept + fit.slope * x[0]
                axes[1].plot(s, 10 ** (y0 + fit.predicted * (x - x[0])), "r--", lw=1.5,
                             label=f"McDowell −(2−D)/b: {fit.predicted:.3f}")
    for ax in axes:
        ax.legend(fontsize=7)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_psd(path, sizes, curves: list, fits: list | None = None):
    """psd.png: percent finer vs log d, and on log–log axes with each stage's fractal fit
    (dashed, over its fit range); curves: list of (sigma_v, percent finer), colour by σ_v; fits:
    a FractalFit per curve (or None)."""
    plt = _plt()
    from matplotlib.colors import LogNorm
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
    sig = [c[0] for c in curves]
    norm = LogNorm(vmin=min(sig), vmax=max(sig) * (1 + 1e-9))
    cmap = plt.get_cmap("viridis")
    mm = np.asarray(sizes) * 1e3
    for k, (s, f) in enumerate(curves):
        for ax in axes:
            ax.plot(mm, f, color=cmap(norm(s)))
        fit = fits[k] if fits else None
        if fit is not None and fit.n:
            dd = np.geomspace(fit.d_lo, fit.d_hi, 20)
            axes[1].plot(dd * 1e3, 10 ** (fit.intercept + fit.slope * np.log10(dd)), "--",
                         color=cmap(norm(s)), lw=1)
    last = fits[-1] if fits else None
    if last is not None and last.n:
        axes[1].text(0.03, 0.95, f"last stage: D = {last.dimension:.2f}, R² = {last.r2:.3f}\n"
                     f"fit {last.d_lo * 1e3:.3g}–{last.d_hi * 1e3:.3g} mm ({last.decades:.2f} decades)",
                     transform=axes[1].transAxes, va="top", fontsize=8)
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(sm, ax=axes, label="σ_v [Pa]")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xlabel("area-equivalent diameter d [mm]")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("percent finer by area [%]")
    axes[0].set_ylim(0, 100)
    axes[0].set_title("Particle size distribution")
    axes[1].set_yscale("log")
    axes[1].set_ylim(0.1, 110)
    axes[1].set_ylabel("percent finer by area [%] (log)")
    axes[1].set_title("log–log: fractal fits F ∝ d^(2−D)")
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_packing(path, polygons, generations, width: float, height: float, title: str = ""):
    """A snapshot: grains (world polygons [m]) coloured by generation, box outline."""
    plt = _plt()
    from matplotlib.collections import PolyCollection
    fig, ax = plt.subplots(figsize=(5, 5 * max(0.3, height / width)))
    gens = np.asarray(generations)
    pc = PolyCollection([np.asarray(p) * 1e3 for p in polygons], array=gens, cmap="plasma",
                        edgecolors="k", linewidths=0.2)
    pc.set_clim(0, max(1, int(gens.max()) if len(gens) else 1))
    ax.add_collection(pc)
    fig.colorbar(pc, ax=ax, label="generation")
    ax.plot(np.array([0, 0, width, width]) * 1e3, np.array([height, 0, 0, height]) * 1e3, "k-")
    ax.plot(np.array([0, width]) * 1e3, np.array([height, height]) * 1e3, "k--")
    ax.set_aspect("equal")
    ax.set_xlim(-0.02 * width * 1e3, 1.02 * width * 1e3)
    ax.set_ylim(-0.02 * height * 1e3, 1.05 * height * 1e3)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
