"""A run's figures: ncl.png (void ratio against log σ_v, with the unbreakable control and the NCL
fit past yield), psd.png (percent finer against log d per stage, with the fractal fits),
packing_stageNN.png (snapshots coloured by generation), fault.png (the failing state). matplotlib
with the Agg backend, labelled axes with units, log scales where the field uses them.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from granbreak.dem import analysis
from granbreak.dem.analysis import NCLFit
from granbreak.dem.outputs.summary import RunSummary
from granbreak.dem.protocol.results import RunResult


def pyplot():
    """matplotlib.pyplot on the Agg backend (no display needed)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_ncl(path, curves: dict, fit: NCLFit | None = None):
    """ncl.png: void ratio vs σ_v, on lin–log and on log–log axes; curves: label -> (sigma [Pa], e),
    the first being the run. fit: its post-yield NCLFit, drawn on the log–log panel with McDowell's
    slope from the measured D beside it, and the yield stress marked on both."""
    plt = pyplot()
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
    plt = pyplot()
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
    plt = pyplot()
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


def write_figures(result: RunResult, scenario, out: Path, sm: RunSummary, control: RunSummary | None = None):
    """ncl.png, psd.png and the packing snapshots of a run into directory `out`."""
    out = Path(out)
    curves = {scenario.name + ("" if scenario.breakage.enabled else " (unbreakable)"): (sm.sigma_v, sm.void_ratio)}
    if control is not None:
        curves["unbreakable control"] = (control.sigma_v, control.void_ratio)
    plot_ncl(out / "ncl.png", curves, sm.ncl_fit if scenario.breakage.enabled else None)
    plot_psd(out / "psd.png", sm.sizes,
             [(s.sigma_v, analysis.percent_finer(s.d, s.area, sm.sizes)) for s in result.stages], list(sm.fits))
    for stage, sigma, polys, gens, w, h in result.snapshots:
        plot_packing(out / f"packing_stage{stage:02d}.png", polys, gens, w, h,
                     title=f"stage {stage}, σ_v = {sigma:.2e} Pa")
