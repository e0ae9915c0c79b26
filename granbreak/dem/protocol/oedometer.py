"""Oedometric (1D) compression of a crushable packing with particle replacement.

Protocol, per log-spaced stage of vertical stress σ_v: ramp the piston stress, relax to
quasi-static equilibrium, check every loaded breakable grain with the breakage model, replace the
broken ones by their fragments, relax again, repeat until the stage holds with no breakage (or the
cycle limit), then record the void ratio and the PSD.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict, dataclass, replace as _replace

import numpy as np

from granbreak import replacement
from granbreak.geometry import area_diameter
from granbreak.records import Material
from granbreak.dem.protocol import checkpoint, faults
from granbreak.dem.protocol import scenario as scn
from granbreak.dem.protocol.packing import Packing, auto_width, deposit, grain_shapes
from granbreak.dem.protocol.crushing import Crusher
from granbreak.dem.protocol.results import RunResult, StageRecord
from granbreak.dem.engine import Units, World

__all__ = ["Oedometer", "RunResult", "StageRecord", "make_material", "default_model_factory"]


def make_material(sc) -> Material:
    """The breakage Material of a scenario (d_ref 0 → packing d_large; weibull_m 0 → None;
    tensile_strength > 0 → ε calibrated on the Brazilian test of a disc of diameter d_ref)."""
    m, p = sc.material, sc.packing
    seed = p.seed if m.seed < 0 else m.seed
    kw = dict(b=m.b, d_ref=m.d_ref or p.d_large, lam=m.lam, plane=m.plane,
              weibull_m=m.weibull_m or None, seed=seed, min_fragment=m.min_fragment,
              d_min=m.d_min, d_cap=m.d_cap)
    if m.tensile_strength > 0:        # ε such that a disc of diameter d_ref breaks at σ_t
        return Material.from_brazilian(m.nu, kw["d_ref"] / 2, m.thickness,
                                       tensile_strength=m.tensile_strength, **kw)
    return Material(nu=m.nu, eps=m.eps, thickness=m.thickness, **kw)


def fragment_material(material: Material, spec) -> Material:
    """The Material whose strengths fragments draw: the grains' with ε × [material]
    fragment_strength and Weibull modulus fragment_weibull_m (0: the grains'); the grains' own
    Material itself when both are the defaults (the same draws, so the same run)."""
    if spec.fragment_strength == 1.0 and spec.fragment_weibull_m in (0.0, spec.weibull_m):
        return material
    return _replace(material, eps=material.eps * spec.fragment_strength,
                               weibull_m=spec.fragment_weibull_m or material.weibull_m)


def default_model_factory(material, criterion, workers=1, **resolution):
    """granbreak.BreakageModel(material, criterion, **resolution); the landscape criterion with
    workers ≠ 1 runs on a granbreak.CheckPool (workers = 0: one process per core)."""
    from granbreak import BreakageModel, CheckPool
    from granbreak.pool import default_workers
    workers = workers or default_workers()
    # DEM contact forces averaged over steps are never exactly balanced (the equilibrium
    # projection handles that); a warning per grain would drown the run's own messages
    resolution.setdefault("on_residual", "ignore")
    # the adapter's contacts are physical by construction (its own units, frames and thickness); a
    # friction-dominated contact at a corner reads as "pulling" against the outline's normal there
    resolution.setdefault("plausibility", False)
    if criterion == "landscape" and workers > 1:
        return CheckPool(material, workers=workers, criterion=criterion, **resolution)
    return BreakageModel(material, criterion=criterion, **resolution)


class _WatchedModel:
    """The breakage hook as the Crusher sees it, counting the checks that failed for want of
    memory: the Crusher counts every failed check and goes on (run.json check_errors), but a
    MemoryError says the run cannot do what it was asked, and the Oedometer stops it."""

    def __init__(self, model):
        self.model = model
        self.memory_errors = 0
        self.memory_error = ""

    def _watch(self, call, *args, **kwargs):
        try:
            return call(*args, **kwargs)
        except MemoryError as err:
            self.memory_errors += 1
            self.memory_error = self.memory_error or f"MemoryError: {err}"
            raise

    def check(self, *args, **kwargs):
        return self._watch(self.model.check, *args, **kwargs)

    def check_many(self, *args, **kwargs):
        return self._watch(self.model.check_many, *args, **kwargs)

    def close(self):
        return self.model.close()

    def __getattr__(self, name):
        return getattr(self.model, name)


@dataclass
class _Stage:
    """The stage being run: its index, σ_v [Pa] and sigma (σ_v in internal units), the World step
    it began at, its breakages so far, the next breakage cycle, and whether it ended with a cycle
    that broke nothing (balanced; False: max_cycles reached with grains still breaking)."""

    index: int
    sigma_v: float
    sigma: float
    start: int
    n_events: int = 0
    cycle: int = 0
    balanced: bool = True


class Oedometer:
    """One oedometric compression run of a scenario.

    model_factory(material, criterion, **resolution) -> a granbreak.BreakageHook; resolution is
    the scenario's [model] table
    (default: granbreak.BreakageModel). packing: reuse a settled Packing (the control run uses
    the packing of the main run). build_hooks / stage_hooks: callables run once the world is
    built (hook(oedometer)) and at each stage end (hook(oedometer, StageRecord)), e.g. the VTK
    writer of granbreak.dem.outputs.vtk.
    """

    def __init__(self, scenario, model_factory=None, packing: Packing | None = None,
                 progress: bool | None = None, log=None):
        self.sc = scenario
        p, m = scenario.packing, scenario.material
        # internal units: ℓ the largest grain diameter, s the first stage's stress
        self.units = Units(length=p.d_large, stress=scenario.loading.sigma_min, thickness=m.thickness)
        self.material = make_material(scenario)
        self.breakage = scenario.breakage.enabled
        self.progress = scenario.output.progress if progress is None else progress
        self.log = log or (lambda s: print(s, file=sys.stderr))
        self.model = None
        resolution = asdict(scenario.model)
        if resolution["workers"] > scn.cores():             # never more processes than cores
            if self.breakage:
                self.log(f"[model] workers = {resolution['workers']} capped at the {scn.cores()} "
                         f"cores of this machine")
            resolution["workers"] = scn.cores()
        self.workers = resolution["workers"]
        if self.breakage:
            factory = model_factory or default_model_factory
            model = factory(self.material, scenario.breakage.criterion, **resolution)
            self.model = None if model is None else _WatchedModel(model)
        self.rng = np.random.default_rng(self.material.seed)
        self.packing = packing
        self.crusher = None
        self.result = RunResult()
        self.d_floor = max(0.2 * p.d_small, m.d_min) / self.units.length
        self.build_hooks: list = []     # f(oedometer) once the world is built (outputs attach)
        self.stage_hooks: list = []     # f(oedometer, StageRecord) at each stage end (VTK files)
        self.stage = -1                            # the stage being run (fault messages)
        self._ke_watch = faults.KineticWatch(scenario.faults.ke_ratio_max)
        self.n_relaxations = self.n_unrelaxed = 0      # the present stage's (StageRecord)
        self.sigma_prev = 0.0                      # the last stage's σ_v [Pa] (the next ramp's start)
        self.broken_total = 0                      # grains broken so far in the run
        if self.breakage:
            self.crusher = Crusher(self.model, self.material, self.units, scenario.breakage,
                                   scenario.relax.average_steps, self.rng, self.result, self.log,
                                   fragment_material(self.material, m))

    @property
    def result(self) -> RunResult:
        return self._result

    @result.setter
    def result(self, value: RunResult):          # a resumed run's records: the crusher's too
        self._result = value
        if self.crusher is not None:
            self.crusher.result = value

    # --- units --------------------------------------------------------------------------------
    def eps_of(self, d_phys) -> np.ndarray:
        """Damage thresholds of grains of diameter d [m] (inf: the control run's unbreakable grains)."""
        if self.crusher is None:
            return np.full(np.shape(np.atleast_1d(d_phys)), np.inf)
        return self.crusher.strength(d_phys)

    # --- set-up -------------------------------------------------------------------------------
    def _world(self, width, wall_height):
        p, n = self.sc.packing, self.sc.numerics
        return World(width, wall_height, friction=p.friction, wall_friction=p.wall_friction,
                     slop=n.slop * p.d_small / self.units.length, iterations=n.iterations,
                     shape_tolerance=n.shape_tolerance * n.slop * p.d_small / self.units.length,
                     hull_tolerance=n.hull_tolerance, hash_cell=n.hash_cell * p.d_small / self.units.length,
                     d_scale=n.d_scale * p.d_small / self.units.length)

    def _timestep(self, sigma_int, d_min_int):
        """dt with σ dt²/(ρ d_min²) = dt_factor (ρ = 1)."""
        return d_min_int * math.sqrt(self.sc.numerics.dt_factor / sigma_int)

    def build(self):
        p, n = self.sc.packing, self.sc.numerics
        if self.packing is None:
            rng = np.random.default_rng(p.seed)
            polys = grain_shapes(rng, p.n_grains, p.d_small / self.units.length, 1.0,
                                 p.n_vertices_min, p.n_vertices_max, p.aspect_max)
            width = p.width / self.units.length if p.width > 0 else auto_width(polys)
            dt = self._timestep(1.0, p.d_small / self.units.length)
            self.packing = deposit(lambda h: self._world(width, h), polys, width, rng,
                                   p.deposit_steps, dt, n.bias, n.damping)
        pk = self.packing
        self.wall_height = pk.top * 1.5 + 5
        world = self._world(pk.width, self.wall_height)
        d_phys = area_diameter([replacement.polygon_mass_properties(v)[0]
                                                  for v in pk.polygons]) * self.units.length
        eps = self.eps_of(d_phys)
        for v, x, a, e in zip(pk.polygons, pk.positions, pk.angles, eps):
            world.add_grain(v, x, a, eps=e)
        total_mass = world.solid_area()
        world.add_piston(pk.top + 0.02, self.sc.loading.piston_mass_ratio * total_mass)
        self.world = world
        self.initial_area = math.fsum(replacement.polygon_mass_properties(g.vertices)[0]
                                      for g in world.grains.values())
        self.initial_mass = world.solid_area()
        self.result.n_initial = len(world.grains)
        self.result.width = pk.width * self.units.length
        self.result.packing = pk

    # --- relaxation ---------------------------------------------------------------------------
    def _d_min(self):
        """The diameter that sets the time step: the smallest grain's, but not below d_floor nor
        below the density-scaling diameter (finer grains are made heavier to match it)."""
        w = self.world
        return max(min(g.d for g in w.grains.values()), self.d_floor, w.d_scale)

    def set_stage_dt(self, sigma_int):
        n = self.sc.numerics
        self.world.set_timestep(self._timestep(sigma_int, self._d_min()), n.bias, n.damping)

    def imbalance(self, sigma_int) -> float:
        """The relaxation measure of the scenario at the present step.

        kinetic: 2 KE / (M σ/ρ), the mean squared speed over the stress wave-speed scale;
        unbalanced: mean |net contact force| on grains / mean |contact force|.
        """
        if self.sc.relax.criterion == "kinetic":
            return self.world.kinetic_ratio(sigma_int)
        return self.world.unbalanced_ratio()

    def relax(self, sigma_int, after_breakage: bool = False) -> int:
        """Step until the scenario's relaxation measure is below its tolerance; returns steps.

        after_breakage: also track the peak kinetic-energy ratio 2 KE / (M σ/ρ) of the
        relaxation (run.json peak_ke_ratio_after_breakage: no overlap explosion)."""
        rx = self.sc.relax
        w = self.world
        done = 0
        self._ke_watch.reset()
        self.n_relaxations += 1
        while done < rx.max_steps:
            w.step(rx.check_every, sigma_int)
            done += rx.check_every
            self.watch(sigma_int, held=True)
            if after_breakage:
                ratio = w.kinetic_ratio(sigma_int)
                self.result.peak_ke_ratio = max(self.result.peak_ke_ratio, ratio)
            if done >= rx.min_steps and self.imbalance(sigma_int) < rx.tolerance:
                break
        else:                                   # max_steps, the tolerance not met (StageRecord)
            self.n_unrelaxed += 1
        return done

    # --- faults -------------------------------------------------------------------------------
    def watch(self, sigma_int, held: bool = False):
        """Raise faults.DEMFault if the present state is unphysical: NaN anywhere, a grain outside
        the box, or (held: the piston stress is being held) kinetic energy growing."""
        w = self.world
        grains, pos, ang, vel, om = w.grain_state()
        what = faults.nonfinite(pos, ang, vel, om, w.piston_y)
        if what is None:
            what = faults.outside_box([g.gid for g in grains], pos, w.width, w.piston_y,
                                      w.space.collision_slop)
        if what is None and held:
            what = self._ke_watch(w.kinetic_ratio(sigma_int))
        if what is not None:
            raise faults.DEMFault(self.stage, w.steps, what)

    def watch_overlap(self):
        """Raise faults.DEMFault when the grains overlap each other or the walls over more than
        [faults] overlap_max of the solid area (a Shapely union: once per cycle, not per step)."""
        w = self.world
        polys, _ = w.world_polygons()
        what = faults.overlap(polys, w.width, w.piston_y, self.sc.faults.overlap_max)
        if what is not None:
            raise faults.DEMFault(self.stage, w.steps, what)

    # --- records ------------------------------------------------------------------------------
    def count_escaped(self) -> int:
        _, pos, _, _, _ = self.world.grain_state()
        top = self.world.piston_y
        out = (pos[:, 0] < 0) | (pos[:, 0] > self.world.width) | (pos[:, 1] < 0) | (pos[:, 1] > top)
        return int(out.sum())

    def record(self, stage, sigma_v, n_events, steps, balanced: bool = True) -> StageRecord:
        w = self.world
        area = np.array([g.area for g in w.grains.values()]) * self.units.length ** 2
        d = area_diameter(area)
        e = w.void_ratio()
        # grains the step is too long for: finer than its floor, unless density scaling covers them
        floor = self.d_floor if w.d_scale < self.d_floor * (1 - 1e-12) else 0.0
        below = int(np.count_nonzero(d / self.units.length < floor))
        return StageRecord(stage=stage, sigma_v=sigma_v, void_ratio=float(e),
                           n_grains=len(w.grains), n_events=n_events, d=d, area=area, steps=steps,
                           balanced=balanced, n_below_dt_floor=below,
                           n_relaxations=self.n_relaxations, n_unrelaxed=self.n_unrelaxed)

    def snapshot(self, stage, sigma_v):
        polys, gens = self.world.world_polygons()
        self.result.snapshots.append((stage, sigma_v, [p * self.units.length for p in polys], gens,
                                      self.world.width * self.units.length,
                                      self.world.piston_y * self.units.length))

    # --- the protocol -------------------------------------------------------------------------
    def stresses(self) -> np.ndarray:
        ld = self.sc.loading
        return np.geomspace(ld.sigma_min, ld.sigma_max, ld.n_stages)

    def run(self, on_stage=None, resume: dict | None = None, on_cycle=None) -> RunResult:
        """Run the stages; returns the RunResult.

        Each stage: `_ramp` (the piston stress raised to the stage's and relaxed), `_cycles`
        (breakage cycles until one breaks nothing), `_close` (watch, record, hooks, snapshot,
        the checkpoint state). Wherever a checkpoint may be written — at each stage end, and after
        each breakage cycle that is not a stage's last — the state is captured
        (granbreak.dem.protocol.checkpoint.capture) and the World rebuilt from it, so that a run
        resumed from that state steps what this one steps. Then on_stage(self, state) (at a stage
        end) or on_cycle(self, state) (between two cycles) is called with that state: the caller
        writes the records and, when it chooses, the checkpoint. resume: a checkpoint state to
        continue from instead of building a new packing. A DEM fault raises faults.DEMFault,
        failed breakage checks past faults.CHECK_ERROR_SHARE_MAX (or any for want of memory)
        faults.CheckFailure; the model's worker processes are closed however the run ends.
        """
        try:
            return self._run(on_stage, resume, on_cycle)
        finally:
            if self.model is not None:                   # a pool's workers are done
                self.model.close()

    def _run(self, on_stage, resume, on_cycle) -> RunResult:
        first, partial = self._begin(resume)
        sigmas = self.stresses()
        bar = self._progress_bar(first, len(sigmas))
        n_snap = self.sc.output.snapshots
        snap_at = set(np.unique(np.linspace(0, len(sigmas) - 1, n_snap).round().astype(int))) \
            if n_snap else set()
        try:
            for index in range(first, len(sigmas)):
                stage = self._ramp(index, sigmas[index]) if partial is None else \
                    self._continue(index, sigmas[index], partial)
                partial = None
                self._cycles(stage, on_cycle)
                self._close(stage, on_stage, bar, snapshot=index in snap_at)
        finally:
            bar.close()
        self.stage = len(sigmas)
        self._clock()
        self._conservation()
        return self.result

    def _begin(self, resume: dict | None):
        """A new packing built, or the checkpoint state `resume` restored; the build hooks run.
        Returns (the first stage to run, the partial stage record of a stage stopped between two
        cycles or None)."""
        self._t0 = time.perf_counter()
        if resume is None:
            self.build()
            first, self.sigma_prev, self.broken_total, partial = 0, 0.0, 0, None
        else:
            checkpoint.restore(self, resume)
            first, self.sigma_prev, self.broken_total = (resume["next_stage"], resume["sigma_prev"],
                                                         resume["broken_total"])
            partial = resume.get("partial")              # a stage stopped between two cycles
            self.result.resumed_at.append(first)
        self._wall0 = self.result.wall_time
        for hook in self.build_hooks:
            hook(self)
        return first, partial

    def _progress_bar(self, first: int, n_stages: int):
        from tqdm import tqdm
        label = self.sc.name + ("" if self.breakage else " (unbreakable)")
        return tqdm(total=n_stages, initial=first, desc=label, disable=not self.progress,
                    file=sys.stderr, leave=True)

    def _clock(self):
        """The run's wall time so far into the RunResult (a resumed run's own time added to it)."""
        self.result.wall_time = self._wall0 + time.perf_counter() - self._t0

    def _ramp(self, index: int, sigma_v) -> _Stage:
        """Stage `index` begins: the piston stress raised linearly from the last stage's to σ_v
        [Pa] over [loading] ramp_steps (the state watched every [relax] check_every steps), then
        relaxed at σ_v."""
        self.stage = index
        st = _Stage(index, sigma_v, sigma_v / self.units.stress, start=self.world.steps)
        self.n_relaxations = self.n_unrelaxed = 0
        self.set_stage_dt(st.sigma)
        nr, every = self.sc.loading.ramp_steps, self.sc.relax.check_every
        s0 = self.sigma_prev / self.units.stress
        for k in range(1, nr + 1):
            self.world.step(1, s0 + (st.sigma - s0) * k / nr)
            if k % every == 0 or k == nr:
                self.watch(st.sigma)
        self.relax(st.sigma)
        return st

    def _continue(self, index: int, sigma_v, partial: dict) -> _Stage:
        """Stage `index` as a checkpoint between two of its cycles left it: ramped, relaxed and
        partly crushed already."""
        self.stage = index
        self.n_relaxations, self.n_unrelaxed = partial["n_relaxations"], partial["n_unrelaxed"]
        return _Stage(index, sigma_v, sigma_v / self.units.stress, start=partial["start"],
                      n_events=partial["n_events"], cycle=partial["cycle"])

    def _cycles(self, st: _Stage, on_cycle):
        """Breakage cycles of stage `st` until one breaks nothing (balanced) or [breakage]
        max_cycles have all broken grains (not balanced); the control run has none. Between two
        cycles the run goes on from the captured state, as a run resumed from it would (the state
        is captured whether it is written or not), and on_cycle(self, state) is called."""
        cycles = self.sc.breakage.max_cycles if self.breakage else 0
        for cycle in range(st.cycle, cycles):
            if self._crush(st, cycle) == 0:
                return
            if cycle + 1 < cycles:
                st.cycle = cycle + 1
                state = self._rebuild(st.index, dict(cycle=st.cycle, start=st.start, n_events=st.n_events,
                                                     n_relaxations=self.n_relaxations,
                                                     n_unrelaxed=self.n_unrelaxed))
                if on_cycle is not None:
                    on_cycle(self, state)
        st.balanced = cycles == 0           # every cycle broke grains: the stage ends still breaking

    def _crush(self, st: _Stage, cycle: int) -> int:
        """One breakage cycle of stage `st` (cycle 0 checks every loaded grain, later ones screen
        by the last load factor): the broken grains replaced, the packing relaxed and watched.
        Returns the number of grains broken."""
        nb = self.crusher.cycle(self.world, st.index, st.sigma, screen=cycle > 0)
        self._check_failures(st.index, memory_only=True)
        if nb == 0:
            return 0
        st.n_events += nb
        self.broken_total += nb
        self.set_stage_dt(st.sigma)
        self.relax(st.sigma, after_breakage=True)
        self.watch_overlap()
        e = self.world.void_ratio()
        self._say(f"step {self.world.steps:8d}  stage {st.index}  sigma_v {st.sigma_v:.3e} Pa  "
                  f"cycle {cycle}  broken {nb:4d}  grains {len(self.world.grains):5d}  e {e:.4f}")
        return nb

    def _close(self, st: _Stage, on_stage, bar, snapshot: bool):
        """Stage `st` ends: watched (overlap, failed checks), recorded (StageRecord, the stage
        hooks, escaped grains, the snapshot, the progress bar and its messages), then the run goes
        on from the captured state of the next stage and on_stage(self, state) is called."""
        self.watch_overlap()
        self._check_failures(st.index)
        rec = self.record(st.index, float(st.sigma_v), st.n_events, self.world.steps - st.start,
                          st.balanced)
        self.result.stages.append(rec)
        for hook in self.stage_hooks:
            hook(self, rec)
        self.result.escaped = max(self.result.escaped, self.count_escaped())
        if snapshot:
            self.snapshot(st.index, float(st.sigma_v))
        self._report(st, rec, bar)
        self.sigma_prev = st.sigma_v
        self._conservation()
        state = self._rebuild(st.index + 1)
        if on_stage is not None:
            on_stage(self, state)

    def _report(self, st: _Stage, rec: StageRecord, bar):
        """The progress bar one stage on; a line for a stage that ended still breaking or with
        relaxations that did not settle."""
        bar.set_postfix_str(f"stage={st.index} σ_v={st.sigma_v:.2e} Pa e={rec.void_ratio:.4f} "
                            f"broken={self.broken_total}" + ("" if st.balanced else " UNBALANCED"))
        bar.update(1)
        if not st.balanced:
            self._say(f"stage {st.index} (sigma_v {st.sigma_v:.3e} Pa) ended at max_cycles = "
                      f"{self.sc.breakage.max_cycles} with grains still breaking: recorded as not balanced")
        if rec.n_unrelaxed:
            self._say(f"stage {st.index} (sigma_v {st.sigma_v:.3e} Pa): {rec.n_unrelaxed} of "
                      f"{rec.n_relaxations} relaxations ended at [relax] max_steps = "
                      f"{self.sc.relax.max_steps} above the tolerance")

    def _rebuild(self, next_stage: int, partial: dict | None = None) -> dict:
        """The state where a checkpoint may be written, captured (a stage end: `next_stage` the
        stage to run next; between two cycles: `partial`, the stage's progress), and the World
        rebuilt from it. Returns the state."""
        self._clock()
        state = checkpoint.capture(self, next_stage, float(self.sigma_prev), self.broken_total, partial)
        self.world = checkpoint.rebuild(self, state)
        return state

    def _say(self, msg: str):
        from tqdm import tqdm
        (tqdm.write(msg, file=sys.stderr) if self.progress else self.log(msg))

    def _check_failures(self, stage: int, memory_only: bool = False):
        """Raise faults.CheckFailure when a check failed for want of memory, or (memory_only
        False: at a stage end) when more than CHECK_ERROR_SHARE_MAX of the run's checks failed."""
        if self.model is None:
            return
        res = self.result
        what = faults.failed_checks(res.check_errors, res.n_checks,
                                    self.model.memory_error if self.model.memory_errors else None,
                                    memory_only=memory_only)
        if what is not None:
            raise faults.CheckFailure(stage, res.check_errors, res.n_checks, what)

    @classmethod
    def from_checkpoint(cls, directory, name: str = checkpoint.NAME, **sections):
        """(Oedometer, state): the world a run left in `directory` (its checkpoint, or with
        name = checkpoint.FAULT_NAME the failing state of a fault), without a breakage model,
        to look at or step (sections: scenario tables to change first, as Scenario.replace
        takes them). ValueError when there is none, or it is not sound."""
        state = checkpoint.read(directory, name)
        if state is None:
            raise ValueError(f"{directory}: no {name} (has the run completed a stage?)")
        sc = scn.validate(state["scenario"], state["source"])
        oed = cls(sc.replace(**sections) if sections else sc, progress=False,
                  model_factory=lambda *a, **k: None)
        checkpoint.restore(oed, state)
        return oed, state

    def _conservation(self):
        area_now = math.fsum(replacement.polygon_mass_properties(g.vertices)[0]
                             for g in self.world.grains.values())
        cons = self.result.conservation
        cons["area_rel_error"] = abs(area_now - self.initial_area) / self.initial_area
        cons["mass_rel_error"] = abs(self.world.solid_area() - self.initial_mass) / self.initial_mass
        cons.setdefault("momentum_rel_change", 0.0)
        cons.setdefault("max_ke_increase", 0.0)
