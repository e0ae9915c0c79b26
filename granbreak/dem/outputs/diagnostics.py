"""Why a run's fragments stop breaking: `granbreak diagnose DIR`.

From a run directory (events.csv and the last checkpoint, checkpoint.npz) it measures, by size and
generation, what sets the grading (docs/comminution.md "Why fragments stop breaking"):

- re-breakage P_g, the share of generation g's fragments that broke again, pooled, and the D that
  hierarchical fragmentation gives for it (D = 2 + log2 P); and by age, the share of the fragments
  made in a stage that broke again within one, two, ... stages (the pool by generation leans toward
  the young fragments a run ends with, which had no stages left to break in);
- the survival of the initial grains and the re-breakage of fragments, per size class;
- the load factor of each grain's last check against its coordination, and the mean stress it
  would carry at breakage over its tensile strength, p_b / σ_t (1 for a disc between two
  diametral loads: the Brazilian test; cushioning, a grain whose load is spread over many
  neighbours, shows as p_b / σ_t well above 1);
- the pieces of a breakage: the largest piece's share of the broken grain's area (near 1/n for a
  split into n similar pieces, near 1 for a chip off a grain that stays almost whole);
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
AGES = 4                         # re-breakage within 0..3 stages of being made
CHIPPED, SPLIT = 0.8, 0.6        # a breakage whose largest piece holds more / less of the area


@dataclass(frozen=True)
class Diagnostics:
    """What `diagnose` measured on one run (d in units of d_small)."""

    sigma_v: float                   # Pa, the state's stress
    rebreakage: analysis.Rebreakage
    by_age: analysis.RebreakageByAge  # re-breakage by the stages a fragment had to break again in
    largest_piece: np.ndarray        # per event: its largest piece's share of the broken grain's area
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
    cols = ("parent", "stage", "generation", "d", "n_fragments", "load_factor")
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
        by_age=analysis.rebreakage_by_age(ev["parent"], ev["stage"], ev["generation"], ev["n_fragments"],
                                          oed.result.n_initial, len(oed.result.stages)),
        largest_piece=analysis.largest_piece(ev["parent"], ev["generation"], ev["n_fragments"], ev["d"],
                                             oed.result.n_initial, [g.gid for g in grains],
                                             d * d_small),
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


def _by_age(ba: analysis.RebreakageByAge, ages: int = AGES) -> list:
    """Rows of the share of each stage's fragments broken again within 0..ages − 1 stages."""
    n = min(ages, len(ba.stage))
    pooled = ", ".join(f"{ba.within(a):.2f}" for a in range(n))
    out = ["", f"Re-breakage by age: the share of the fragments made in a stage that broke again in "
           f"that stage, within 1, 2, ... stages; pooled over the stages old enough: {pooled}.", "",
           "| made in stage | fragments | " + " | ".join(f"+{a}" for a in range(n)) + " |",
           "|---|---|" + "---|" * n]
    for s in np.flatnonzero(ba.made):
        cells = ["—" if np.isnan(x) else f"{x:.2f}" for x in ba.broke[s, :n]]
        out.append(f"| {s} | {ba.made[s]} | " + " | ".join(cells) + " |")
    return out


def _pieces(largest) -> list:
    """The line on the pieces of a breakage: the largest piece's share, split against chip."""
    x = largest[np.isfinite(largest)]
    if not len(x):
        return []
    q1, q2, q3 = np.percentile(x, [25, 50, 75])
    return ["", f"Pieces of a breakage ({len(x)} events whose pieces are all known): the largest "
            f"piece holds a median {q2:.2f} of the broken grain's area (quartiles {q1:.2f}–{q3:.2f}); "
            f"{100 * np.mean(x > CHIPPED):.0f} % of the breakages leave a piece above {CHIPPED:g} "
            f"(a chip off a grain that stays almost whole), {100 * np.mean(x < SPLIT):.0f} % none "
            f"above {SPLIT:g} (a split)."]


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
           f"Re-breakage by generation, pooled: P = {rb.pooled:.3f} with {rb.mean_fragments:.2f} fragments "
           f"a breakage. A run that ends while grains still break pools near 1/n̄ = "
           f"{1 / rb.mean_fragments:.3f}: its young generations had no stages left to break in, so the "
           f"shares by age below compare like with like (hierarchical fragmentation, D = 2 + log2 P, "
           f"needs P = {P_FRACTAL} for D = 1.5).", "",
           "| generation | fragments made | broke again | P_g |", "|---|---|---|---|"]
    out += [f"| {g} | {m} | {e} | {s:.3f} |" for g, m, e, s in
            zip(rb.generation, rb.fragments, rb.events, rb.share)]
    out += _by_age(dg.by_age)
    out += _pieces(dg.largest_piece)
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
    a.axhline(rb.pooled, color="C3", lw=1, label=f"pooled P = {rb.pooled:.2f} (1/n̄ = {1 / rb.mean_fragments:.2f})")
    ba = dg.by_age
    ages = [a_ for a_ in range(min(AGES, len(ba.stage))) if np.isfinite(ba.within(a_))]
    for a_ in ages:
        a.axhline(ba.within(a_), color=f"C{a_ + 1}", ls=":", lw=1.2,
                  label=("broke again in the stage that made it" if a_ == 0 else
                         f"broke again within {a_} stage{'' if a_ == 1 else 's'} after it") + f": {ba.within(a_):.2f}")
    a.set(xlabel="generation g", ylabel="P_g: share of its fragments that broke again", ylim=(0, 1),
          title="Re-breakage by generation and by age")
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
