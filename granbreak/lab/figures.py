"""`granbreak disc [NAMES...] --out DIR`: the paper's single-particle figures (Fig. 3, 5, 6) as PNG + CSV.

Fig. 3: ψ/ε and the damaged domain {ψ ≥ ε} of the diametric test at 0.8 and 1.0 of its critical force.
Fig. 5: per configuration, the set-up, the ψ = ε contour at breakage, the fragmenting lines and fragments.
Fig. 6: critical force vs number of contacts N, landscape and averaged-stress criteria, each normalised
by its own diametric value. Configuration names are those of `granbreak.lab.disc` ("2", "4-90", ...).
"""
from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from granbreak.lab import disc
from granbreak.criterion import AVERAGED, CRITERIA
from granbreak.geometry import disc_polygon
from granbreak.model import BreakageModel
from granbreak.records import Material

DIAMETRIC = "2"
RADIUS = 1.0            # [m]; the unit disc of the paper's set-ups, thickness 1 m
ELEMENTS, GRID, VERTICES = 256, 48, 2048


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="granbreak disc", description="Single-particle (disc) breakage "
                                "figures of the paper: Fig. 3, 5 and 6 as PNG and CSV.")
    p.add_argument("names", nargs="*", default=list(disc.PAPER),
                   help=f"configuration names (default: {' '.join(disc.PAPER)}); the diametric "
                        f"test '2' is always included, it is the reference of Fig. 3 and 6")
    p.add_argument("--out", default="out/disc", help="output directory (default: out/disc)")
    p.add_argument("--nu", type=float, default=0.25, help="Poisson's ratio (default: 0.25)")
    p.add_argument("--dpi", type=float, default=100, help="PNG resolution (default: 100)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def main(argv=None) -> int:
    """Entry point; argv: list of strings after `granbreak disc` (None: sys.argv[1:])."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--"]:                  # `granbreak disc -- --out DIR` reaches us with the "--"
        argv = argv[1:]
    ns = parser().parse_args(argv)
    names = _names(ns.names)
    out = Path(ns.out)
    out.mkdir(parents=True, exist_ok=True)
    material = Material.from_brazilian(ns.nu, radius=RADIUS, force=1.0)   # F_c("2") ≈ 1 N
    records = study(names, material, progress=not ns.quiet)
    fig3(out, records[0], ns.dpi)
    fig5(out, records, ns.dpi)
    fig6(out, records, ns.dpi)
    print(by_n(records))
    print(f"granbreak disc: {len(records)} configurations, figures and CSV in {out}/")
    return 0


def by_n(records, criterion: str = "landscape") -> str:
    """The Fig. 6 line: F_c / F_c(diametric) per number of contacts N, the mean over the
    configurations of that N (what the figure's lines join and the README quotes)."""
    ns = sorted({r["N"] for r in records})
    means = [float(np.mean([r["normalised"][criterion] for r in records if r["N"] == n])) for n in ns]
    return (f"Fig. 6, {criterion}: F_c/F_c(2) by N (mean over its configurations): "
            + ", ".join(f"N={n} {m:.2f}" for n, m in zip(ns, means)))


def _names(names) -> list[str]:
    """Unique names, diametric first, each checked (ValueError names the bad one)."""
    seen = [DIAMETRIC]
    for n in map(str, names):
        if n not in seen:
            seen.append(n)
    for n in seen:
        disc.support_angles(n)
    return seen


# --- computation ---------------------------------------------------------------------------------
def study(names, material: Material, progress: bool = True) -> list[dict]:
    """Per configuration: verdict at unit force (with landscape), verdict just past breakage, and the
    critical force [N] of every criterion. names[0] must be the diametric test (the normalisation)."""
    from tqdm import tqdm

    polygon = disc_polygon(RADIUS, VERTICES)
    breaker = BreakageModel(material, elements=ELEMENTS, grid=GRID)
    averaged = {c: BreakageModel(material, criterion=c, elements=ELEMENTS, grid=GRID) for c in AVERAGED}
    records = []
    bar = tqdm(names, desc="disc configurations", unit="config", disable=not progress, file=sys.stderr)
    for name in bar:
        bar.set_postfix_str(name)
        vd = disc.analyse(name, material, RADIUS, elements=ELEMENTS, grid=GRID, vertices=VERTICES)
        fc = {"landscape": float(vd.load_factor)}
        broken = None
        if np.isfinite(vd.load_factor):
            broken = breaker.check(polygon, disc.configuration(name, RADIUS, force=1.001 * vd.load_factor))
        for c, model in averaged.items():
            fc[c] = float(model.check(polygon, disc.configuration(name, RADIUS)).load_factor)
        rec = {"name": name, "N": len(disc.support_angles(name)) + 1, "verdict": vd, "broken": broken,
               "critical_force": fc}
        ref = records[0]["critical_force"] if records else fc
        rec["normalised"] = {c: fc[c] / ref[c] for c in CRITERIA}
        records.append(rec)
        tqdm.write(_summary(rec), file=sys.stdout)
    return records


def _summary(rec) -> str:
    fc, nf = rec["critical_force"], rec["normalised"]
    b = rec["broken"]
    parts = "  ".join(f"{c} {nf[c]:.3f}" for c in CRITERIA)
    tail = (f"{len(b.lines)} lines, {len(b.fragments)} fragments" if b is not None else "no breakage")
    return (f"{rec['name']:>8}  N={rec['N']}  F_c = {fc['landscape']:.4f} N;  "
            f"F_c/F_c(2): {parts};  {tail}")


# --- plotting helpers ----------------------------------------------------------------------------
def _figure(w, h):
    from matplotlib.figure import Figure       # no pyplot: no global state, no GUI backend
    return Figure(figsize=(w, h))


def _triangulation(points, spacing):
    """Delaunay triangulation of the samples, triangles with an edge > 2·spacing masked."""
    from matplotlib.tri import Triangulation

    tri = Triangulation(points[:, 0], points[:, 1])
    p = points[tri.triangles]                                   # (T,3,2)
    edges = np.linalg.norm(p - np.roll(p, 1, axis=1), axis=2)   # (T,3)
    tri.set_mask(edges.max(axis=1) > 2.0 * spacing)
    return tri


def _outline(ax):
    t = np.linspace(0, 2 * np.pi, 361)
    ax.plot(RADIUS * np.cos(t), RADIUS * np.sin(t), "k-", lw=0.8)


def _disc_axes(ax, title="", labels=True, pad=0.15):
    ax.set_aspect("equal")
    ax.set_xlim(-RADIUS * (1 + pad), RADIUS * (1 + pad))
    ax.set_ylim(-RADIUS * (1 + pad), RADIUS * (1 + 0.6))
    if title:
        ax.set_title(title, fontsize=9)
    if labels:
        ax.set_xlabel("x [m]", fontsize=8)
        ax.set_ylabel("y [m]", fontsize=8)
    ax.tick_params(labelsize=7)


def _setup(ax, name):
    """Disc outline, the active force arrow at the top, fixed supports as triangles."""
    _outline(ax)
    ax.annotate("", xy=(0.0, RADIUS), xytext=(0.0, 1.55 * RADIUS),
                arrowprops=dict(arrowstyle="-|>", color="C3", lw=1.5))
    ax.text(0.08 * RADIUS, 1.35 * RADIUS, "F", color="C3", fontsize=9)
    for a in disc.support_angles(name):
        n = np.array([np.cos(a), np.sin(a)])
        t = np.array([-n[1], n[0]])
        p = RADIUS * n
        tri = np.array([p, p + 0.22 * RADIUS * n + 0.13 * RADIUS * t, p + 0.22 * RADIUS * n - 0.13 * RADIUS * t])
        ax.fill(tri[:, 0], tri[:, 1], facecolor="0.6", edgecolor="k", lw=0.6)
    ax.set_xlim(-1.3 * RADIUS, 1.3 * RADIUS)
    ax.set_ylim(-1.3 * RADIUS, 1.6 * RADIUS)


def _ratio(rec, k=1.0):
    """Samples (M,2), ψ/ε (M,) at k × the critical force, and the sample spacing."""
    L = rec["verdict"].landscape
    return L.points, k * rec["verdict"].load_factor * L.psi / L.eps, L.spacing


# --- Fig. 3 --------------------------------------------------------------------------------------
def fig3(out: Path, rec: dict, dpi: float = 100):
    """fig3_diametric.png/.csv: ψ/ε (log colour) and {ψ ≥ ε} at 0.8 and 1.0 of F_c of the diametric test."""
    from matplotlib.colors import LogNorm

    pts, r, h = _ratio(rec)
    _write_csv(out / "fig3_diametric.csv", ["x", "y", "psi_over_eps"],
               [(x, y, v) for (x, y), v in zip(pts, r)])
    tri = _triangulation(pts, h)
    lo = 10.0 ** np.floor(np.log10(max(np.percentile(r, 1), 1e-6)))
    hi = 10.0 ** np.ceil(np.log10(np.percentile(r, 99)))
    levels = np.logspace(np.log10(lo), np.log10(hi), 4 * int(round(np.log10(hi / lo))) + 1)
    norm = LogNorm(lo, hi)
    fig = _figure(8.0, 3.9)
    axes = fig.subplots(1, 2)
    fc = rec["verdict"].load_factor
    for ax, k in zip(axes, (0.8, 1.0)):
        v = np.clip(k * r, lo, hi)
        cs = ax.tricontourf(tri, v, levels=levels, norm=norm, cmap="viridis")
        if (k * r).max() >= 1.0:
            ax.tricontourf(tri, k * r, levels=[1.0, np.inf], colors="none", hatches=["////"])
            ax.tricontour(tri, k * r, levels=[1.0], colors="w", linewidths=1.2)
        cp = rec["verdict"].connection_points
        ax.plot(cp[:, 0], cp[:, 1], "*", color="C3", ms=11, mec="k", mew=0.6, label="connection point")
        _outline(ax)
        _disc_axes(ax, f"{k:.1f} F_c = {k * fc:.3f} N", pad=0.08)
        ax.set_ylim(-1.08 * RADIUS, 1.08 * RADIUS)
    axes[1].legend(loc="lower right", fontsize=7, framealpha=0.8)
    fig.suptitle("Diametric test '2': ψ/ε, damaged domain {ψ ≥ ε} hatched, white line ψ = ε", fontsize=9)
    cb = fig.colorbar(cs, ax=list(axes), shrink=0.9, ticks=10.0 ** np.arange(np.log10(lo), np.log10(hi) + 1))
    cb.set_label("ψ/ε [–]")
    fig.savefig(out / "fig3_diametric.png", dpi=dpi)


# --- Fig. 5 --------------------------------------------------------------------------------------
def fig5(out: Path, records: list, dpi: float = 100):
    """fig5_configurations.png and fig5_lines.csv: set-up, ψ = ε at breakage, lines and fragments."""
    n = len(records)
    fig = _figure(1.75 * n + 0.6, 5.8)
    axes = np.asarray(fig.subplots(3, n, squeeze=False))
    rows = []
    for j, rec in enumerate(records):
        name, vd, b = rec["name"], rec["verdict"], rec["broken"]
        ax = axes[0, j]
        _disc_axes(ax, f"{name}  (N={rec['N']})", labels=(j == 0))
        _setup(ax, name)
        ax = axes[1, j]
        if np.isfinite(vd.load_factor):
            pts, r, h = _ratio(rec)
            tri = _triangulation(pts, h)
            ax.tricontourf(tri, r, levels=[1.0, np.inf], colors=["C1"], alpha=0.35)
            ax.tricontour(tri, r, levels=[1.0], colors="C1", linewidths=1.0)
            cp = vd.connection_points
            ax.plot(cp[:, 0], cp[:, 1], "*", color="C3", ms=8, mec="k", mew=0.5)
        _outline(ax)
        _disc_axes(ax, f"F_c = {vd.load_factor:.3f} N", labels=(j == 0), pad=0.1)
        ax.set_ylim(-1.1 * RADIUS, 1.1 * RADIUS)
        ax = axes[2, j]
        if b is not None:
            for i, f in enumerate(b.fragments):
                ax.fill(f[:, 0], f[:, 1], facecolor=f"C{i % 10}", alpha=0.35, edgecolor="k", lw=0.4)
            for i, line in enumerate(b.lines):
                ax.plot(line[:, 0], line[:, 1], "k-", lw=1.0)
                rows += [(name, i, x, y) for x, y in line]
        _outline(ax)
        nf = len(b.fragments) if b is not None else 0
        _disc_axes(ax, f"{len(b.lines) if b is not None else 0} lines, {nf} fragments",
                   labels=(j == 0), pad=0.1)
        ax.set_ylim(-1.1 * RADIUS, 1.1 * RADIUS)
    fig.suptitle("Lab configurations: set-up (top); damaged domain ψ ≥ ε at the critical force F_c, edge ψ = ε, "
                 "connection points ★ (middle); fragmenting lines over the fragments (bottom)", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.savefig(out / "fig5_configurations.png", dpi=dpi)
    _write_csv(out / "fig5_lines.csv", ["config", "line", "x", "y"], rows)


# --- Fig. 6 --------------------------------------------------------------------------------------
def fig6(out: Path, records: list, dpi: float = 100):
    """fig6_critical_force.png/.csv: F_c / F_c(diametric) vs N for every criterion."""
    rows = [(r["name"], r["N"], c, r["critical_force"][c], r["normalised"][c]) for r in records for c in CRITERIA]
    _write_csv(out / "fig6_critical_force.csv", ["config", "N", "criterion", "critical_force", "normalised"], rows)
    fig = _figure(6.0, 4.2)
    ax = fig.subplots()
    style = {"landscape": ("o", "C0", "energy landscape"), "hydrostatic": ("s", "C1", "averaged: hydrostatic"),
             "von_mises": ("^", "C2", "averaged: von Mises"), "max_principal": ("v", "C3", "averaged: max principal")}
    Ns = np.array([r["N"] for r in records])
    for k, c in enumerate(CRITERIA):
        m, col, label = style[c]
        y = np.array([r["normalised"][c] for r in records])
        x = Ns + (k - 1.5) * 0.07
        ax.plot(x, y, m, color=col, label=label, ms=6, mec="k", mew=0.4)
        u = np.unique(Ns)
        ax.plot(u + (k - 1.5) * 0.07, [y[Ns == n].mean() for n in u], "-", color=col, lw=0.8, alpha=0.6)
    for r in records:
        ax.annotate(r["name"], (r["N"] - 0.1, r["normalised"]["landscape"]), fontsize=7,
                    ha="right", va="center", color="C0")
    ax.axhline(1.0, color="0.6", lw=0.6, ls="--")
    ax.set_xticks(np.unique(Ns))
    ax.set_xlim(Ns.min() - 0.6, Ns.max() + 0.4)
    ax.set_xlabel("number of contacts N [–]")
    ax.set_ylabel("F_c / F_c(diametric) [–]")
    ax.set_title("Critical force vs N (lines: mean over configurations of the same N)", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(out / "fig6_critical_force.png", dpi=dpi)


def _write_csv(path: Path, header, rows):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for row in rows:
            w.writerow([f"{v:.6g}" if isinstance(v, (float, np.floating)) else v for v in row])


if __name__ == "__main__":
    sys.exit(main())
