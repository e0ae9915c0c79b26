"""Why the fines of a run do not break: its last checkpoint, size class by size class.

    python docs/comminution_fines.py [out/comminution]

Per class of d / d_small: the grains and their share of the solid area, the share below d_min
(unbreakable), the share with fewer than [breakage] min_contacts contacts now (not checked: no
load), the median number of contacts, the median load factor of each grain's last check (the
factor by which its loads would have to grow for it to break; inf: only chips, or no join), and the
grains' shapes: the median elongation (`granbreak.geometry.elongation`, the aspect of the rectangle of
the same second moments) and the share more elongated than 5.
"""
from __future__ import annotations

import math
import sys

import numpy as np

from granbreak.dem import Oedometer
from granbreak.geometry import elongation

EDGES = (0.0, 0.05, 0.1, 0.2, 0.4, 0.7, 1.0, 2.1)


def size_classes(out) -> str:
    oed, state = Oedometer.from_checkpoint(out)
    sc = oed.sc
    contacts = oed.crusher.averaged_contacts(oed.world, state["sigma_prev"] / oed.units.stress)
    grains = list(oed.world.grains.values())
    d = np.array([math.sqrt(4 * g.area / math.pi) for g in grains]) * oed.units.length / sc.packing.d_small
    breakable = np.array([math.isfinite(g.eps) for g in grains])
    n_contacts = np.array([len(contacts.get(g.gid, ())) for g in grains])
    lf = np.array([np.nan if g.last_lf is None else g.last_lf for g in grains])
    area = d ** 2
    elong = np.array([elongation(g.vertices) for g in grains])
    lines = [f"{len(grains)} grains at {state['sigma_prev'] / 1e6:.3g} MPa (stage {state['next_stage'] - 1})", "",
             "| d / d_small | grains | area % | unbreakable % | < min_contacts % | median contacts | "
             "median last load factor | median elongation | elongation > 5 % |", "|---|---|---|---|---|---|---|---|---|"]
    for lo, hi in zip(EDGES[:-1], EDGES[1:]):
        m = (d >= lo) & (d < hi)
        if not m.any():
            continue
        checked = lf[m][~np.isnan(lf[m])]
        median = f"{np.median(checked):.2f}" if len(checked) else "—"
        lines.append(f"| {lo:g}–{hi:g} | {m.sum()} | {100 * area[m].sum() / area.sum():.1f} | "
                     f"{100 * np.mean(~breakable[m]):.0f} | {100 * np.mean(n_contacts[m] < sc.breakage.min_contacts):.0f} | "
                     f"{np.median(n_contacts[m]):.0f} | {median} | {np.median(elong[m]):.2f} | "
                     f"{100 * np.mean(elong[m] > 5):.0f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(size_classes(sys.argv[1] if len(sys.argv) > 1 else "out/comminution"))
