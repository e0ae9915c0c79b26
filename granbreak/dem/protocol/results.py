"""The records of an oedometer run: one StageRecord per completed stage, and the RunResult.

Plain data, in their own module so that the checkpoint format (granbreak.dem.protocol.checkpoint) can
build them back without importing the Oedometer that fills them.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from granbreak.dem.protocol.packing import Packing

# the keys of a RunResult event (what the crusher records per breakage): events.csv's columns
EVENT_COLUMNS = ("step", "stage", "parent", "generation", "d", "load_factor", "n_fragments")


@dataclass
class StageRecord:
    stage: int
    sigma_v: float              # Pa
    void_ratio: float
    n_grains: int
    n_events: int               # breakages during this stage
    d: np.ndarray               # grain diameters [m]
    area: np.ndarray            # grain areas [m²]
    steps: int
    balanced: bool = True       # False: the stage hit max_cycles with grains still breaking
    n_below_dt_floor: int = 0   # grains smaller than the diameter the time step is set for,
                                # not made as heavy as that diameter by density scaling
    n_relaxations: int = 0      # relaxations of the stage (after the ramp, after each breakage)
    n_unrelaxed: int = 0        # of those, the ones that ended at [relax] max_steps with the
                                # imbalance still above the tolerance


@dataclass
class RunResult:
    """What a run produced: stages, events, conservation figures, snapshots, packing used."""

    stages: list = field(default_factory=list)
    events: list = field(default_factory=list)        # dicts with the events.csv columns
    conservation: dict = field(default_factory=dict)
    snapshots: list = field(default_factory=list)     # (stage, sigma, polygons [m], gens, W, H)
    n_initial: int = 0
    n_fragments: int = 0
    n_parents: int = 0
    escaped: int = 0
    check_errors: int = 0       # breakage checks the model could not complete
    rejected_fragments: int = 0  # breakages whose fragments were invalid (not replaced)
    cases: list = field(default_factory=list)        # reproducers of rejected breakages and failed checks
    n_checks: int = 0           # grains handed to the model
    n_screened: int = 0         # grains skipped by the screen
    model_time: float = 0.0     # wall time inside the breakage model [s]
    peak_ke_ratio: float = 0.0  # largest 2 KE / (M σ/ρ) while relaxing after replacements
    width: float = 0.0          # m
    packing: Packing | None = None
    wall_time: float = 0.0
    resumed_at: list = field(default_factory=list)    # stages a resumed run started from
