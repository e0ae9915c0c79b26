"""The summary of a run: one row per stage (what ncl.csv holds) and the numbers derived from the
stages — yield, the NCL past it, the final fractal fit, the final void ratio — as one frozen
record, `RunSummary`, that cli.py, sweep.py, run.json and the figures read by name.

The numbers themselves are granbreak.dem.analysis's yardsticks; this module only says which are
taken over which stages (docs/comminution.md, "Yardsticks").
"""
from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass

import numpy as np

from granbreak.dem import analysis
from granbreak.dem.analysis import FractalFit, NCLFit
from granbreak.dem.protocol.results import RunResult, StageRecord

YIELD_RULES = ("control", "first breakage")


@dataclass(frozen=True)
class StageRow:
    """One stage of a run, a row of ncl.csv (its columns are these fields, in this order)."""

    stage: int
    sigma_v: float              # vertical stress [Pa]
    void_ratio: float           # e = (A_box − A_solid) / A_solid
    n_grains: int
    n_events: int               # breakages during the stage
    relative_breakage: float    # Einav's B_r, the ultimate grading cut at d_min
    fractal_dimension: float    # D over the self-similar range below d_small (nan: none)
    fractal_d_lo: float         # that range [m]
    fractal_d_hi: float
    fractal_r2: float
    balanced: bool              # False: the stage ended at max_cycles with grains still breaking
    fractal_decades: float      # decades of size the fit spans
    hump_share: float           # area share of the modal half-decade below d_small
    ultimate_overshoot: float   # how far the grading is finer than the ultimate (units of B_r)


@dataclass(frozen=True, eq=False)
class RunSummary:
    """What a run's stages add up to.

    rows: a StageRow per stage; sizes: (m,) the sieve sizes of psd.csv [m]; fits: the FractalFit of
    each stage (over its self-similar range below d_small); yield_stage: the first stage whose e is
    2 % below the control's, or without a control the first with breakage (len(rows): none);
    yield_rule: "control" or "first breakage", which of the two; ncl_fit: the NCL fitted on log e –
    log σ from half a decade past yield, with McDowell's −(2 − D)/b from the final D; ncl_slope: the
    log e – log σ slope over all stages."""

    rows: tuple[StageRow, ...]
    sizes: np.ndarray
    fits: tuple[FractalFit, ...]
    yield_stage: int
    yield_rule: str
    ncl_fit: NCLFit
    ncl_slope: float

    @property
    def sigma_v(self) -> np.ndarray:
        """(n,) the stages' vertical stress [Pa]."""
        return np.array([r.sigma_v for r in self.rows])

    @property
    def void_ratio(self) -> np.ndarray:
        """(n,) the stages' void ratio."""
        return np.array([r.void_ratio for r in self.rows])

    @property
    def final_void_ratio(self) -> float:
        return float(self.rows[-1].void_ratio)

    @property
    def ncl_slope_past_yield(self) -> float:
        """The slope of the NCL fit past yield (nan with fewer than its minimum of stages)."""
        return self.ncl_fit.slope

    @property
    def fractal_fit(self) -> FractalFit:
        """The last stage's fractal fit."""
        return self.fits[-1]

    @property
    def fractal_dimension(self) -> float:
        """D of the last stage's PSD."""
        return self.fractal_fit.dimension

    _KEYS = ("rows", "sizes", "fits", "yield_stage", "ncl_fit", "ncl_slope_past_yield", "ncl_slope",
             "fractal_dimension", "fractal_fit", "final_void_ratio")

    def __getitem__(self, key: str):
        """Deprecated: the summary was a dict; summary["final_void_ratio"] is summary.final_void_ratio
        ("rows" gives the rows as dicts, as the dict held them)."""
        if key not in self._KEYS:
            raise KeyError(key)
        warnings.warn(f"RunSummary[{key!r}] is deprecated: the run summary is a "
                      f"granbreak.dem.outputs.summary.RunSummary; read summary.{key}.",
                      DeprecationWarning, stacklevel=2)
        if key == "rows":
            return [asdict(r) for r in self.rows]
        value = getattr(self, key)
        return list(value) if key == "fits" else value


def sizes_of(result: RunResult, scenario) -> np.ndarray:
    """Sieve sizes of psd.csv: log-spaced from the smallest size considered (the unbreakable
    diameter, or a tenth of d_small) to the largest grain."""
    p, m = scenario.packing, scenario.material
    lo = min(m.d_min or 0.1 * p.d_small, min(float(s.d.min()) for s in result.stages))
    return analysis.sieve_sizes(lo, p.d_large, 40)


def fractal_fit_of(stage: StageRecord, scenario) -> FractalFit:
    """The fractal fit of one stage's PSD over its self-similar range below the initial smallest
    grain (d_small, where the fragments are): analysis.self_similar_fit."""
    return analysis.self_similar_fit(stage.d, stage.area, d_hi=scenario.packing.d_small)


def stage_row(s: StageRecord, first: StageRecord, fit: FractalFit, scenario) -> StageRow:
    """The ncl.csv row of stage `s`: its record, B_r and the overshoot against the `first` stage's
    grading (the ultimate cut at d_min), its fractal fit and hump share."""
    d_max = scenario.packing.d_large
    d_min = scenario.material.d_min or 0.1 * scenario.packing.d_small     # B_r's smallest size
    return StageRow(stage=s.stage, sigma_v=s.sigma_v, void_ratio=s.void_ratio, n_grains=s.n_grains,
                    n_events=s.n_events,
                    relative_breakage=analysis.relative_breakage_of(first.d, first.area, s.d, s.area,
                                                                    d_min, d_max),
                    fractal_dimension=fit.dimension, fractal_d_lo=fit.d_lo, fractal_d_hi=fit.d_hi,
                    fractal_r2=fit.r2, balanced=bool(s.balanced), fractal_decades=fit.decades,
                    hump_share=analysis.hump(s.d, s.area, d_hi=scenario.packing.d_small).share,
                    ultimate_overshoot=analysis.ultimate_overshoot(first.d, first.area, s.d, s.area,
                                                                   d_min, d_max))


def summary(result: RunResult, scenario, control: RunSummary | None = None) -> RunSummary:
    """The RunSummary of a run's stages (at least one): a StageRow per stage, yield against
    `control`'s (the unbreakable control run's summary) void ratios, else the first breakage, the
    NCL fit past yield (analysis.ncl_fit, McDowell's slope from the final D and the material's
    b), the final fractal fit."""
    fits = tuple(fractal_fit_of(s, scenario) for s in result.stages)
    rows = tuple(stage_row(s, result.stages[0], fit, scenario) for s, fit in zip(result.stages, fits))
    sig = np.array([r.sigma_v for r in rows])
    e = np.array([r.void_ratio for r in rows])
    ys = analysis.yield_stage([r.n_events for r in rows], e,
                              None if control is None else [r.void_ratio for r in control.rows])
    return RunSummary(rows=rows, sizes=sizes_of(result, scenario), fits=fits, yield_stage=ys,
                      yield_rule=YIELD_RULES[0] if control is not None else YIELD_RULES[1],
                      ncl_fit=analysis.ncl_fit(sig, e, ys, fits[-1].dimension, scenario.material.b),
                      ncl_slope=analysis.ncl_slope(sig, e, 0))
