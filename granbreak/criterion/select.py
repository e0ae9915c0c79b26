"""The §2.2 decision: from the joins of the damaged domains to a verdict.

The highest join whose cut is not a chip sets ψ*: the load factor is ε/ψ*, and the grain breaks
when it is ≤ 1. Further joins with ψ ≥ λψ* (λ of the Material) add secondary fragmenting lines.
"""
from __future__ import annotations

import numpy as np

from granbreak.criterion.tree import Join
from granbreak.records import Verdict

SCREEN_MARGIN = 0.05    # refining a saddle moves its level far less than this
UNIFORM = 0.8           # a landscape whose share-quantiles lie within this factor is near-uniform


def screened(joins, eps: float, residual: float, crush: float = 0.0) -> Verdict | None:
    """The verdict of a grain that provably holds — the highest join level (or the crush level) bounds
    ψ* from above, so ε > (1 + SCREEN_MARGIN)·level means unbroken (load_factor: that bound, a lower
    bound of the exact one) — or None when it has to be decided."""
    top = max(max((j.level for j in joins), default=0.0), crush)
    if eps > (1 + SCREEN_MARGIN) * top:
        return Verdict(broken=False, load_factor=eps / top if top > 0 else np.inf, residual=residual,
                       screened=True, reason="holds" if top > 0 else "only_chips")
    return None


def crush_level(psi, share: float) -> float:
    """ψ below which less than `share` of the samples is intact — where a near-uniform landscape (its
    share- and (1 − share)-quantiles within the factor UNIFORM, as under many equal contacts all
    round) is damaged through, without a split of its intact domain ever keeping `share` on both
    sides (51 equal radial forces on a disc: ψ within 0.35 %) — or 0 for any other landscape, whose
    least loaded part (a grain pressed at one corner) is not a level the BEM resolves to a few %."""
    k = min(max(int(share * len(psi)), 0), len(psi) - 1)
    lo, hi = np.partition(psi, (k, len(psi) - 1 - k))[[k, len(psi) - 1 - k]]
    return float(lo) if lo >= UNIFORM * hi else 0.0


def decide(joins, eps: float, lam: float, line_of, residual: float = 0.0, trace_all: bool = False,
           crush: tuple | None = None) -> Verdict:
    """Verdict of the joins (decreasing level): line_of(join, trace) is the fragmenting line (or list of
    lines) of a join, or None when it does not break the grain (`fragments.Cutter`); trace: whether
    the line will cut (a broken grain, or all with trace_all). crush: (level, line(), point) — the
    `crush_level`: where it lies above every join, ψ* is that level, its connection point `point`
    (the centroid) and the first line is line() (a split along the most compressive direction of
    the averaged stress, Eq. 1). Fragments are not cut here."""
    if crush is not None and crush[0] > 0:
        joins = sorted([*joins, Join(-1, np.asarray(crush[2], float), float(crush[0]), [], [])], key=lambda j: -j.level)
    chosen, lines = [], []
    for j in joins:                          # decreasing level
        if chosen and j.level < lam * chosen[0].level:
            break
        trace = trace_all or eps <= (chosen[0] if chosen else j).level
        line = crush[1]() if j.sample < 0 else line_of(j, trace=trace)
        if line is not None:                 # None: a chip at a contact, not breakage
            chosen.append(j)
            lines.extend(line if isinstance(line, list) else [line])
    verdict = Verdict(broken=False, load_factor=np.inf, residual=residual, reason="only_chips")
    if chosen and chosen[0].level > 0:
        verdict.load_factor = eps / chosen[0].level
        verdict.broken = bool(verdict.load_factor <= 1.0)
        verdict.reason = "broken" if verdict.broken else "holds"
        verdict.connection_points = np.array([j.point for j in chosen])
        verdict.join_levels = np.array([j.level for j in chosen])
        verdict.lines = lines
    return verdict
