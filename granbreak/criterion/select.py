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
    """Verdict of the joins (decreasing level): line_of(join, trace) is (fragmenting line(s), weight)
    of a join, or None for a chip (`fragments.Cutter`: the weight of its level from the piece it
    cuts off, `fragments.piece_weight`); trace: whether the line will cut (a broken grain, or all
    with trace_all), None: the weight alone. ψ* is the highest weighted level, the load factor ε/ψ*; joins whose weighted
    level is at least λψ* add their lines. crush: (level, line(), point) — the `crush_level`, a join
    of weight 1 at the centroid whose line is line() (a split along the most compressive direction
    of the averaged stress, Eq. 1). Fragments are not cut here."""
    if crush is not None and crush[0] > 0:
        joins = sorted([*joins, Join(-1, np.asarray(crush[2], float), float(crush[0]), [], [])], key=lambda j: -j.level)
    found = []                                   # (weighted level, join)
    for j in joins:                              # decreasing level: no later join can weigh more
        best = max((w for w, _ in found), default=0.0)
        if j.level < lam * best:
            break
        cut = (None, 1.0) if j.sample < 0 else line_of(j, trace=None)
        if cut is not None:
            found.append((j.level * cut[1], j))
    verdict = Verdict(broken=False, load_factor=np.inf, residual=residual, reason="only_chips")
    if not found or max(w for w, _ in found) <= 0:
        return verdict
    top = max(w for w, _ in found)
    chosen = sorted([(w, j) for w, j in found if w >= lam * top], key=lambda wj: -wj[0])
    verdict.load_factor = eps / top
    verdict.broken = bool(verdict.load_factor <= 1.0)
    verdict.reason = "broken" if verdict.broken else "holds"
    verdict.connection_points = np.array([j.point for _, j in chosen])
    verdict.join_levels = np.array([w for w, _ in chosen])
    verdict.join_weights = np.array([w / j.level for w, j in chosen])
    lines = []
    for _, j in chosen:
        line = crush[1]() if j.sample < 0 else line_of(j, trace=trace_all or verdict.broken)[0]
        lines.extend(line if isinstance(line, list) else [line])
    verdict.lines = lines
    return verdict
