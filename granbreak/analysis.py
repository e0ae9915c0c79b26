"""Records of a compression run: PSD, void ratio, relative breakage, fractal dimension, NCL; plots.

2D conventions: a grain's size is its area-equivalent diameter d = sqrt(4A/π); the PSD is the
percent by area finer than d; a fractal PSD is F(d) = (d/d_max)^(2−D) in percent/100 (the 2D
analogue of (d/d_max)^(3−D) by mass in 3D).
"""
from __future__ import annotations

import numpy as np

ULTIMATE_FRACTAL_DIMENSION = 1.5    # 2D analogue of the 3D ultimate D = 2.5 (3 − 2.5 = 2 − 1.5)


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


def fractal_dimension(d: np.ndarray, area: np.ndarray, d_fit_max: float | None = None,
                      n_sizes: int = 30, f_min: float = 0.0) -> float:
    """Fractal dimension D of a PSD from the slope of log F vs log d: F ∝ d^(2−D) (2D, by area).

    Fitted on log-spaced sizes from the smallest grain up to d_fit_max (default: the largest
    grain), where f_min < F < 100 % (f_min in percent: leave out a sparse tail of chips).
    Returns nan when fewer than 3 sizes qualify.
    """
    d = np.asarray(d, dtype=float)
    hi = float(d.max()) if d_fit_max is None else float(d_fit_max)
    sizes = np.geomspace(float(d.min()), hi, n_sizes)
    f = percent_finer(d, area, sizes)
    ok = (f > max(f_min, 0.0)) & (f < 100)
    if ok.sum() < 3:
        return float("nan")
    slope = np.polyfit(np.log(sizes[ok]), np.log(f[ok]), 1)[0]
    return float(2.0 - slope)


def ncl_slope(sigma: np.ndarray, e: np.ndarray, start: int = 0) -> float:
    """Slope of the NCL in log e – log σ (least squares), over the stages from `start` on."""
    s = np.asarray(sigma, dtype=float)[start:]
    v = np.asarray(e, dtype=float)[start:]
    if len(s) < 2:
        return float("nan")
    return float(np.polyfit(np.log10(s), np.log10(v), 1)[0])


def yield_stage(n_events: np.ndarray) -> int:
    """First stage with breakage (the onset of yield on the NCL); len(n_events) when none."""
    n = np.asarray(n_events)
    idx = np.flatnonzero(n > 0)
    return int(idx[0]) if len(idx) else len(n)


# --- figures ------------------------------------------------------------------------------------
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_ncl(path, curves: dict):
    """ncl.png: void ratio vs σ_v on a log axis; curves: label -> (sigma (Pa), e)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 4))
    for label, (s, e) in curves.items():
        ax.plot(s, e, "o-", label=label)
    ax.set_xscale("log")
    ax.set_xlabel("vertical stress σ_v [Pa]")
    ax.set_ylabel("void ratio e [–]")
    ax.set_title("Normal compression line")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_psd(path, sizes, curves: list):
    """psd.png: percent finer vs log d; curves: list of (sigma_v, percent finer), colour by σ_v."""
    plt = _plt()
    from matplotlib.colors import LogNorm
    fig, ax = plt.subplots(figsize=(5, 4))
    sig = [c[0] for c in curves]
    norm = LogNorm(vmin=min(sig), vmax=max(sig))
    cmap = plt.get_cmap("viridis")
    for s, f in curves:
        ax.plot(np.asarray(sizes) * 1e3, f, color=cmap(norm(s)))
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(sm, ax=ax, label="σ_v [Pa]")
    ax.set_xscale("log")
    ax.set_xlabel("area-equivalent diameter d [mm]")
    ax.set_ylabel("percent finer by area [%]")
    ax.set_ylim(0, 100)
    ax.set_title("Particle size distribution")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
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
