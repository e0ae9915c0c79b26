"""Why a run's fragments stop breaking: `granbreak diagnose DIR`.

From a run directory (events.csv and the last checkpoint, checkpoint.npz) it measures, by size and
generation, what sets the grading (docs/comminution.md "Why fragments stop breaking"):

- re-breakage P_g, the share of generation g's fragments that broke again, pooled, and the D that
  hierarchical fragmentation gives for it (D = 2 + log2 P);
- the survival of the initial grains and the re-breakage of fragments, per size class;
- the load factor of each grain's last check against its coordination, and the mean stress it
  would carry at breakage over its tensile strength, p_b / σ_t (1 for a disc between two
  diametral loads: the Brazilian test; cushioning, a grain whose load is spread over many
  neighbours, shows as p_b / σ_t well above 1);
- chips: final fragments smaller than CHIP of their parent's area, and their share of the fines.

Writes DIR/diagnostics.md (the tables) and DIR/diagnostics.png (four panels), returns the text.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from granbreak.psi import brazilian_psi
from granbreak.dem import analysis

CHIP = 0.1                       # a fragment below this share of its parent's area is a chip
FINES = 0.25                     # fines: grains below this × d_small
SIZE_EDGES = (0.0, 0.05, 0.1, 0.2, 0.4, 0.7, 1.0, 1.25, 1.5, 1.75, 2.01)   # × d_small
CONTACT_EDGES = (2, 3, 4, 5, 6, 8, 11, 16, 10 ** 6)                         # coordination classes
P_FRACTAL = 0.71                 # D = 1.5 needs P = 2^-0.5


@dataclass(frozen=True)
class Diagnostics:
    """What `diagnose` measured on one run (d in units of d_small)."""

    sigma_v: float                   # Pa, the state's stress
    rebreakage: analysis.Rebreakage
    survival: analysis.SizeClasses   # initial grains unbroken, per class of d
    fragments: analysis.SizeClasses  # fragments that broke again, per class of d
    d: np.ndarray                    # the final grains: d / d_small,
    generation: np.ndarray           # generation,
    n_contacts: np.ndarray           # contacts now,
    load_factor: np.ndarray          # the last check's load factor (nan: never checked),
    cushion: np.ndarray              # p_b / σ_t: load factor × mean stress now / tensile strength,
    breakable: np.ndarray            # finite strength
    chip: np.ndarray                 # a fragment below CHIP of its parent's area
    d_small: float                   # m


def _events(path: Path) -> dict:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    cols = ("parent", "generation", "d", "n_fragments", "load_factor")
    return {c: np.array([float(r[c]) for r in rows]) for c in cols}


def diagnose(run_dir) -> Diagnostics:
    """The measurements of `Diagnostics` on the run in run_dir (its last checkpoint)."""
    from granbreak.dem.protocol.oedometer import Oedometer
    run_dir = Path(run_dir)
    if not (run_dir / "events.csv").is_file():
        raise ValueError(f"{run_dir}: no events.csv (not a granbreak run directory?)")
    oed, state = Oedometer.from_checkpoint(run_dir)
    ev = _events(run_dir / "events.csv")
    d_small = oed.sc.packing.d_small
    grains = list(oed.world.grains.values())
    contacts = oed.crusher.averaged_contacts(oed.world, state["sigma_prev"] / oed.units.stress) \
        if oed.crusher is not None else {}
    d = np.array([g.d for g in grains]) * oed.units.length / d_small
    lf = _fresh_load_factors(oed, grains, contacts)
    m = oed.material
    sigma_t = np.array([g.eps for g in grains]) / brazilian_psi(m.nu, m.plane)
    p = np.array([_mean_stress(contacts.get(g.gid, ()), g.area * oed.units.length ** 2 * m.thickness)
                  for g in grains])
    gen = np.array([g.generation for g in grains])
    parent_d = dict(zip(ev["parent"].astype(int), ev["d"] / d_small))
    chip = np.array([g.generation > 0 and g.parent in parent_d
                     and (g.d * oed.units.length / d_small / parent_d[g.parent]) ** 2 < CHIP
                     for g in grains], dtype=bool)
    initial = np.concatenate([d[gen == 0], ev["d"][ev["generation"] == 0] / d_small])
    alive = np.concatenate([np.ones((gen == 0).sum(), bool), np.zeros((ev["generation"] == 0).sum(), bool)])
    return Diagnostics(
        sigma_v=float(state["sigma_prev"]),
        rebreakage=analysis.rebreakage(ev["generation"].astype(int), ev["n_fragments"].astype(int)),
        survival=analysis.survival_by_size(SIZE_EDGES, initial, alive),
        fragments=analysis.rebreakage_by_size(SIZE_EDGES, ev["d"] / d_small, ev["generation"], d, gen),
        d=d, generation=gen, n_contacts=np.array([len(contacts.get(g.gid, ())) for g in grains]),
        load_factor=lf, cushion=lf * p / sigma_t,
        breakable=np.array([math.isfinite(g.eps) for g in grains]), chip=chip, d_small=d_small)


def _fresh_load_factors(oed, grains, contacts) -> np.ndarray:
    """Each breakable grain's load factor under its contacts now (the run's model and
    [breakage] min_contacts; nan: not checked), checked afresh so that it and the mean stress
    belong to the same loads."""
    from dataclasses import asdict
    from granbreak.dem.protocol.oedometer import default_model_factory
    sc = oed.sc
    model = default_model_factory(oed.material, sc.breakage.criterion, **asdict(sc.model))
    lf = np.full(len(grains), np.nan)
    pick = [k for k, g in enumerate(grains) if math.isfinite(g.eps)
            and len(contacts.get(g.gid, ())) >= sc.breakage.min_contacts]
    items = [(grains[k].vertices * oed.units.length, contacts[grains[k].gid], grains[k].eps) for k in pick]
    try:
        for k, v in zip(pick, model.check_many(items)):
            lf[k] = v.load_factor
    finally:
        getattr(model, "close", lambda: None)()
    return lf


def _mean_stress(contacts, volume: float) -> float:
    """p = −tr(σ̄)/2 of a grain's average stress σ̄ = Σ r ⊗ f / V (r from the centroid, the body
    frame's origin; compression positive) [Pa]; nan without contacts."""
    if not contacts:
        return math.nan
    return -sum(c.point[0] * c.force[0] + c.point[1] * c.force[1] for c in contacts) / (2.0 * volume)


def _median(x) -> str:
    x = x[np.isfinite(x)]
    return f"{np.median(x):.2f}" if len(x) else "—"


def _by_coordination(dg: Diagnostics, value) -> list:
    """Rows of median `value` per coordination class (CONTACT_EDGES) and four size classes."""
    rows = []
    for lo, hi in zip(CONTACT_EDGES[:-1], CONTACT_EDGES[1:]):
        m = (dg.n_contacts >= lo) & (dg.n_contacts < hi)
        if not m.any():
            continue
        cells = [_median(value[m & (dg.d >= a) & (dg.d < b)])
                 for a, b in ((0, 0.2), (0.2, 0.7), (0.7, 1.25), (1.25, 10))]
        label = f"{lo}" if hi == lo + 1 else (f"{lo}–{hi - 1}" if hi < 10 ** 6 else f"≥ {lo}")
        rows.append(f"| {label} | {m.sum()} | " + " | ".join(cells) + " |")
    return rows


def tables(dg: Diagnostics) -> str:
    """The markdown tables of a Diagnostics."""
    rb = dg.rebreakage
    out = [f"# Diagnostics at {dg.sigma_v / 1e6:.3g} MPa: {len(dg.d)} grains", "",
           f"Re-breakage pooled P = {rb.pooled:.3f} ({rb.mean_fragments:.2f} fragments a breakage): "
           f"hierarchical fragmentation gives D = 2 + log2 P = {rb.dimension():.2f} "
           f"(D = 1.5 needs P = {P_FRACTAL}).", "",
           "| generation | fragments made | broke again | P_g |", "|---|---|---|---|"]
    out += [f"| {g} | {m} | {e} | {s:.3f} |" for g, m, e, s in
            zip(rb.generation, rb.fragments, rb.events, rb.share)]
    out += ["", "| d / d_small | initial grains | unbroken | fragments seen | broke again |",
            "|---|---|---|---|---|"]
    sv, fr = dg.survival, dg.fragments
    for k in range(len(SIZE_EDGES) - 1):
        if sv.total[k] == 0 and fr.total[k] == 0:
            continue
        surv = f"{sv.count[k]} ({100 * sv.share[k]:.0f} %)" if sv.total[k] else "—"
        again = f"{fr.count[k]} ({100 * fr.share[k]:.0f} %)" if fr.total[k] else "—"
        out.append(f"| {SIZE_EDGES[k]:g}–{SIZE_EDGES[k + 1]:g} | {sv.total[k]} | {surv} | "
                   f"{fr.total[k]} | {again} |")
    out += ["", "Last load factor (the factor by which a grain's loads would have to grow for it to "
            "break), median, by coordination and size:", "",
            "| contacts | grains | d < 0.2 | 0.2–0.7 | 0.7–1.25 | ≥ 1.25 |", "|---|---|---|---|---|---|"]
    out += _by_coordination(dg, np.where(dg.breakable, dg.load_factor, np.nan))
    out += ["", "Mean stress at breakage over tensile strength, p_b / σ_t (1: the Brazilian disc; "
            "above: cushioned), median, by coordination and size:", "",
            "| contacts | grains | d < 0.2 | 0.2–0.7 | 0.7–1.25 | ≥ 1.25 |", "|---|---|---|---|---|---|"]
    cu = np.where(dg.breakable, dg.cushion, np.nan)
    out += _by_coordination(dg, cu)
    area = dg.d ** 2
    fines = dg.d < FINES
    out += ["", f"Chips (fragments below {CHIP:g} of their parent's area): {dg.chip.sum()} grains, "
            f"{100 * area[dg.chip].sum() / area.sum():.1f} % of the solid; "
            f"{100 * area[fines & dg.chip].sum() / max(area[fines].sum(), 1e-300):.0f} % of the fines "
            f"(d < {FINES:g} d_small, {100 * area[fines].sum() / area.sum():.1f} % of the solid). "
            f"Unbreakable (below d_min): {100 * area[~dg.breakable].sum() / area.sum():.1f} % of the solid."]
    return "\n".join(out) + "\n"


def figure(dg: Diagnostics, path) -> None:
    """Four panels: P_g by generation; survival and re-breakage by size; last load factor against
    coordination; the final area grading split into chips and the rest."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 2, figsize=(11, 8.5))
    rb = dg.rebreakage
    a = ax[0, 0]
    a.bar(rb.generation, rb.share, color="C0")
    a.axhline(P_FRACTAL, color="k", ls="--", lw=1, label=f"P = {P_FRACTAL} (D = 1.5)")
    a.axhline(rb.pooled, color="C3", lw=1, label=f"pooled P = {rb.pooled:.2f} (D = {rb.dimension():.2f})")
    a.set(xlabel="generation g", ylabel="P_g: share of its fragments that broke again", ylim=(0, 1),
          title="Re-breakage by generation")
    a.legend(fontsize=8)
    a = ax[0, 1]
    mid = np.sqrt(np.maximum(np.array(SIZE_EDGES[:-1]), 0.02) * np.array(SIZE_EDGES[1:]))
    for sc, label, mark in ((dg.survival, "initial grains unbroken", "o-"),
                            (dg.fragments, "fragments that broke again", "s-")):
        keep = sc.total > 0
        a.plot(mid[keep], sc.share[keep], mark, label=label)
    a.set(xscale="log", xlabel="d / d_small", ylabel="share", ylim=(-0.02, 1.02),
          title="Survival and re-breakage by size")
    a.legend(fontsize=8)
    a = ax[1, 0]
    ok = dg.breakable & np.isfinite(dg.cushion) & (dg.cushion > 0)
    jitter = np.random.default_rng(0).uniform(-0.3, 0.3, ok.sum())
    s = a.scatter(dg.n_contacts[ok] + jitter, dg.cushion[ok], c=np.log10(dg.d[ok]), s=6, cmap="viridis")
    a.axhline(1.0, color="k", lw=1, label="Brazilian disc")
    a.set(yscale="log", xlabel="contacts", ylabel="p_b / σ_t: mean stress at breakage / tensile strength",
          title="Cushioning: stress to break against coordination")
    a.legend(fontsize=8)
    fig.colorbar(s, ax=a, label="log10 d / d_small")
    a = ax[1, 1]
    sizes = np.geomspace(max(dg.d.min(), 1e-3), dg.d.max() * 1.01, 60)
    area = dg.d ** 2
    for m, label in ((np.ones_like(dg.chip), "all grains"), (dg.chip, "chips"), (~dg.chip, "without chips")):
        if m.any():
            cum = np.array([area[m & (dg.d <= x)].sum() for x in sizes]) / area.sum()
            a.loglog(sizes, np.maximum(100 * cum, 1e-3), label=label)
    a.loglog(sizes, analysis.fractal_psd(sizes, dg.d.max(), 1.5), "k--", lw=1, label="D = 1.5")
    a.set(xlabel="d / d_small", ylabel="% finer by area", ylim=(1e-2, 110), title="Final grading and its chips")
    a.legend(fontsize=8)
    fig.suptitle(f"granbreak diagnose: {len(dg.d)} grains at {dg.sigma_v / 1e6:.3g} MPa")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_diagnostics(run_dir) -> str:
    """diagnose(run_dir), written to run_dir/diagnostics.md and diagnostics.png; returns the text."""
    dg = diagnose(run_dir)
    text = tables(dg)
    Path(run_dir, "diagnostics.md").write_text(text, encoding="utf-8")
    figure(dg, Path(run_dir, "diagnostics.png"))
    return text
