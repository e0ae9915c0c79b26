"""The §2.2 decision: from the joins of the damaged domains to a verdict.

The highest join whose cut is not a chip sets ψ*: the load factor is ε/ψ*, and the grain breaks
when it is ≤ 1. Further joins with ψ ≥ λψ* (λ of the Material) add secondary fragmenting lines.
"""
from __future__ import annotations

import numpy as np

from granbreak.records import Verdict

SCREEN_MARGIN = 0.05    # refining a saddle moves its level far less than this


def screened(joins, eps: float, residual: float) -> Verdict | None:
    """The verdict of a grain that provably holds — the highest join level bounds ψ* from above, so
    ε > (1 + SCREEN_MARGIN)·level means unbroken (load_factor: that bound, a lower bound of the
    exact one) — or None when it has to be decided."""
    top = max((j.level for j in joins), default=0.0)
    if eps > (1 + SCREEN_MARGIN) * top:
        return Verdict(broken=False, load_factor=eps / top if top > 0 else np.inf, residual=residual,
                       screened=True, reason="holds" if top > 0 else "only_chips")
    return None


def decide(joins, eps: float, lam: float, line_of, residual: float = 0.0, trace_all: bool = False) -> Verdict:
    """Verdict of the joins (decreasing level): line_of(join, trace) is the fragmenting line of a
    join, or None when its cut only chips (`fragments.Cutter`); trace: follow the ridge (only for
    the lines a broken grain is cut along, or all with trace_all). Fragments are not cut here."""
    chosen, lines = [], []
    for j in joins:                          # decreasing level
        if chosen and j.level < lam * chosen[0].level:
            break
        line = line_of(j, trace=trace_all or eps <= (chosen[0] if chosen else j).level)
        if line is not None:                 # None: a chip at a contact, not breakage
            chosen.append(j)
            lines.append(line)
    verdict = Verdict(broken=False, load_factor=np.inf, residual=residual, reason="only_chips")
    if chosen and chosen[0].level > 0:
        verdict.load_factor = eps / chosen[0].level
        verdict.broken = bool(verdict.load_factor <= 1.0)
        verdict.reason = "broken" if verdict.broken else "holds"
        verdict.connection_points = np.array([j.point for j in chosen])
        verdict.join_levels = np.array([j.level for j in chosen])
        verdict.lines = lines
    return verdict
