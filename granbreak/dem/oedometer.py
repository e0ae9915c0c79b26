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
from dataclasses import asdict, dataclass, field

import numpy as np

from granbreak import replacement
from granbreak.geometry import as_polygon
from granbreak.records import Contact, Material
from granbreak.dem import checkpoint, faults
from granbreak.dem.contacts import sanitize
from granbreak.dem.packing import Packing, auto_width, deposit, grain_shapes
from granbreak.dem.world import World


def make_material(sc) -> Material:
    """The breakage Material of a scenario (d_ref 0 → packing d_large; weibull_m 0 → None;
    tensile_strength > 0 → ε calibrated on the Brazilian test of a disc of diameter d_ref)."""
    m, p = sc.material, sc.packing
    seed = p.seed if m.seed < 0 else m.seed
    kw = dict(b=m.b, d_ref=m.d_ref or p.d_large, lam=m.lam, plane=m.plane,
              weibull_m=m.weibull_m or None, seed=seed, min_fragment=m.min_fragment,
              d_min=m.d_min)
    if m.tensile_strength > 0:        # ε such that a disc of diameter d_ref breaks at σ_t
        return Material.from_brazilian(m.nu, kw["d_ref"] / 2, m.thickness,
                                       tensile_strength=m.tensile_strength, **kw)
    return Material(nu=m.nu, eps=m.eps, thickness=m.thickness, **kw)


def default_model_factory(material, criterion, workers=1, **resolution):
    """granbreak.BreakageModel(material, criterion, **resolution); the landscape criterion with
    workers ≠ 1 runs on a granbreak.CheckPool (workers = 0: one process per core)."""
    from granbreak import BreakageModel, CheckPool
    from granbreak.pool import default_workers
    workers = workers or default_workers()
    # DEM contact forces averaged over steps are never exactly balanced (the equilibrium
    # projection handles that); a warning per grain would drown the run's own messages
    resolution.setdefault("on_residual", "ignore")
    if criterion == "landscape" and workers > 1:
        return CheckPool(material, workers=workers, criterion=criterion, **resolution)
    return BreakageModel(material, criterion=criterion, **resolution)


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
    n_checks: int = 0           # grains handed to the model
    n_screened: int = 0         # grains skipped by the screen
    model_time: float = 0.0     # wall time inside the breakage model [s]
    peak_ke_ratio: float = 0.0  # largest 2 KE / (M σ/ρ) while relaxing after replacements
    width: float = 0.0          # m
    packing: Packing | None = None
    wall_time: float = 0.0
    resumed_at: list = field(default_factory=list)    # stages a resumed run started from


class Oedometer:
    """One oedometric compression run of a scenario.

    model_factory(material, criterion, **resolution) -> a granbreak.BreakageHook; resolution is
    the scenario's [model] table
    (default: granbreak.BreakageModel). packing: reuse a settled Packing (the control run uses
    the packing of the main run). build_hooks / stage_hooks: callables run once the world is
    built (hook(oedometer)) and at each stage end (hook(oedometer, StageRecord)), e.g. the VTK
    writer of granbreak.dem.vtk.
    """

    def __init__(self, scenario, model_factory=None, packing: Packing | None = None,
                 progress: bool | None = None, log=None):
        self.sc = scenario
        p, m = scenario.packing, scenario.material
        self.length = p.d_large                   # ℓ: internal length unit [m]
        self.stress = scenario.loading.sigma_min   # s: internal stress unit [Pa]
        self.thickness = m.thickness
        self.material = make_material(scenario)
        self.breakage = scenario.breakage.enabled
        self.model = None
        if self.breakage:
            factory = model_factory or default_model_factory
            self.model = factory(self.material, scenario.breakage.criterion,
                                 **asdict(scenario.model))
        self.rng = np.random.default_rng(self.material.seed)
        self.packing = packing
        self.progress = scenario.output.progress if progress is None else progress
        self.log = log or (lambda s: print(s, file=sys.stderr))
        self.result = RunResult()
        self.d_floor = max(0.2 * p.d_small, m.d_min) / self.length
        self.build_hooks: list = []     # f(oedometer) once the world is built (outputs attach)
        self.stage_hooks: list = []     # f(oedometer, StageRecord) at each stage end (VTK files)
        self.stage = -1                            # the stage being run (fault messages)
        self._ke_watch = faults.KineticWatch(scenario.faults.ke_ratio_max)

    # --- units --------------------------------------------------------------------------------
    def to_force(self, f_int):
        """Internal force (per unit thickness) → N for the grain thickness."""
        return f_int * self.stress * self.length * self.thickness

    def eps_of(self, d_phys) -> np.ndarray:
        """Damage thresholds of grains of diameter d (size law, Weibull scatter, d_min)."""
        if not self.breakage:
            return np.full(np.shape(np.atleast_1d(d_phys)), np.inf)
        return self.material.strength(np.atleast_1d(d_phys), self.rng)

    # --- set-up -------------------------------------------------------------------------------
    def _world(self, width, wall_height):
        p, n = self.sc.packing, self.sc.numerics
        return World(width, wall_height, friction=p.friction, wall_friction=p.wall_friction,
                     slop=n.slop * p.d_small / self.length, iterations=n.iterations,
                     shape_tolerance=n.shape_tolerance * n.slop * p.d_small / self.length,
                     hull_tolerance=n.hull_tolerance, hash_cell=n.hash_cell * p.d_small / self.length,
                     d_scale=n.d_scale * p.d_small / self.length)

    def _timestep(self, sigma_int, d_min_int):
        """dt with σ dt²/(ρ d_min²) = dt_factor (ρ = 1)."""
        return d_min_int * math.sqrt(self.sc.numerics.dt_factor / sigma_int)

    def build(self):
        p, n = self.sc.packing, self.sc.numerics
        if self.packing is None:
            rng = np.random.default_rng(p.seed)
            polys = grain_shapes(rng, p.n_grains, p.d_small / self.length, 1.0,
                                 p.n_vertices_min, p.n_vertices_max, p.aspect_max)
            width = p.width / self.length if p.width > 0 else auto_width(polys)
            dt = self._timestep(1.0, p.d_small / self.length)
            self.packing = deposit(lambda h: self._world(width, h), polys, width, rng,
                                   p.deposit_steps, dt, n.bias, n.damping)
        pk = self.packing
        self.wall_height = pk.top * 1.5 + 5
        world = self._world(pk.width, self.wall_height)
        d_phys = replacement.area_diameter([replacement.polygon_mass_properties(v)[0]
                                                  for v in pk.polygons]) * self.length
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
        self.result.width = pk.width * self.length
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
        w = self.world
        if self.sc.relax.criterion == "kinetic":
            return w.kinetic_ratio(sigma_int)
        arb = w.arbiters()
        if len(arb.ids) == 0:
            return math.inf
        ids = np.concatenate([arb.ids[:, 0], arb.ids[:, 1]])
        f = np.concatenate([arb.impulse, -arb.impulse]) / w.dt
        order = np.lexsort((f[:, 1], f[:, 0], ids))       # address-independent summation order
        ids, f = ids[order], f[order]
        uniq, inv = np.unique(ids, return_inverse=True)
        net = np.zeros((len(uniq), 2))
        np.add.at(net, inv, f)
        grain_ids = np.array(list(w.grains.keys()), dtype=np.uintp)
        is_grain = np.isin(uniq, grain_ids)
        mean_contact = np.mean(np.sort(np.hypot(arb.impulse[:, 0], arb.impulse[:, 1]))) / w.dt
        if mean_contact <= 0:
            return math.inf
        # grains with no contact at all are unbalanced by definition only if they move; ignore
        return float(np.mean(np.hypot(net[is_grain, 0], net[is_grain, 1])) / mean_contact)

    def relax(self, sigma_int, after_breakage: bool = False) -> int:
        """Step until the scenario's relaxation measure is below its tolerance; returns steps.

        after_breakage: also track the peak kinetic-energy ratio 2 KE / (M σ/ρ) of the
        relaxation (run.json peak_ke_ratio_after_breakage: no overlap explosion)."""
        rx = self.sc.relax
        w = self.world
        done = 0
        self._ke_watch.reset()
        while done < rx.max_steps:
            w.step(rx.check_every, sigma_int)
            done += rx.check_every
            self.watch(sigma_int, held=True)
            if after_breakage:
                ratio = w.kinetic_ratio(sigma_int)
                self.result.peak_ke_ratio = max(self.result.peak_ke_ratio, ratio)
            if done >= rx.min_steps and self.imbalance(sigma_int) < rx.tolerance:
                break
        return done

    # --- contacts -----------------------------------------------------------------------------
    def averaged_contacts(self, sigma_int):
        """Contacts of every grain, forces averaged over `average_steps` steps, in body frames
        and physical units: dict gid -> list[Contact]. Widths narrower than the material's contact
        width (Material.contact_width × d) are left to the model (None), which spreads them over that:
        a pymunk point span is not a contact patch, and the load must not depend on the resolution."""
        raw = self.world.averaged_contacts(self.sc.relax.average_steps, sigma_int)
        by_gid = {g.gid: g for g in self.world.grains.values()}
        out = {}
        for gid, (pt, f, wd) in raw.items():
            v = by_gid[gid].vertices
            pt, f, wd = sanitize(v, pt, f, wd)
            wd = np.where(wd >= self.material.contact_width * by_gid[gid].d, wd, 0.0)
            pt, f, wd = pt * self.length, self.to_force(f), wd * self.length
            out[gid] = [Contact(point=p, force=ff, width=float(w) if w > 0 else None)
                        for p, ff, w in zip(pt, f, wd)]
        return out

    # --- breakage -----------------------------------------------------------------------------
    def check_and_replace(self, stage, sigma_v, sigma_int, screen: bool = False):
        """One breakage check of all loaded breakable grains; replaces the broken ones.

        screen: skip grains whose load factor, extrapolated from their last check by the
        homogeneity of ψ in the loads (λ_now ≈ λ_last · F_last / F_now, F the largest contact
        force), exceeds the scenario's `screen` factor. Returns the number of broken grains.
        """
        contacts = self.averaged_contacts(sigma_int)
        by_gid = {g.gid: g for g in self.world.grains.values()}
        min_c = self.sc.breakage.min_contacts
        factor = self.sc.breakage.screen
        cand = []
        for gid, cs in contacts.items():
            g = by_gid[gid]
            if len(cs) < min_c or not math.isfinite(g.eps):
                continue
            load = max(math.hypot(*c.force) for c in cs)
            if (screen and factor > 0 and g.last_lf is not None and load > 0
                    and g.last_lf * g.last_load / load > factor):
                self.result.n_screened += 1
                continue
            cand.append((g, cs, load))
        if not cand:
            return 0
        self.result.n_checks += len(cand)
        for g, _, _ in cand:
            if g.model_vertices is None:
                g.model_vertices = g.vertices * self.length
        items = [(g.model_vertices, cs, g.eps) for g, cs, _ in cand]
        t0 = time.perf_counter()
        try:
            verdicts = self.model.check_many(items)
        except Exception:                        # find the grain(s) the model fails on
            verdicts = [self._check_one(item) for item in items]
        self.result.model_time += time.perf_counter() - t0
        for (g, _, load), v in zip(cand, verdicts):
            if v is not None:
                g.last_lf, g.last_load = float(v.load_factor), load
        broken = [(g, v) for (g, _, _), v in zip(cand, verdicts)
                  if v is not None and v.broken and len(v.fragments) > 1 and self._valid(g, v)]
        for g, v in broken:
            self.replace(g, v, stage)
        return len(broken)

    def _valid(self, g, verdict) -> bool:
        """Fragments are simple polygons whose areas sum to the parent's (1e-9 relative); they are
        kept cleaned (repeated vertices dropped, counter-clockwise), whatever model made them.
        Otherwise the breakage is rejected, counted (run.json rejected_fragments) and logged."""
        parent = abs(replacement.polygon_area(g.model_vertices))
        try:                                     # as_polygon: simple, nonzero area, counter-clockwise
            frags = [as_polygon(f, "fragment") for f in verdict.fragments]
            ok = abs(math.fsum(replacement.polygon_area(f) for f in frags) - parent) <= 1e-9 * parent
        except (ValueError, TypeError):
            ok = False
        if ok:
            verdict.fragments = frags
        else:
            res = self.result
            res.rejected_fragments += 1
            if res.rejected_fragments <= 5:
                self.log(f"rejected the fragments of grain {g.gid}: not simple polygons tiling it")
        return ok

    def _check_one(self, item):
        """One check; a model error on a grain is counted and reported (run.json check_errors),
        and the grain survives this check, instead of aborting the run."""
        try:
            return self.model.check(*item)
        except Exception as err:                 # noqa: BLE001 — reported, not hidden
            res = self.result
            res.check_errors += 1
            if res.check_errors <= 5:
                self.log(f"breakage check failed on a grain ({len(item[1])} contacts): "
                         f"{type(err).__name__}: {err}")
            return None

    def replace(self, g, verdict, stage):
        w, res = self.world, self.result
        b = g.body
        pos, ang = np.array(b.position), float(b.angle)
        vel, om = np.array(b.velocity), float(b.angular_velocity)
        ke0 = replacement.kinetic_energy([b])
        p0 = b.mass * vel
        frags = [np.asarray(f, dtype=float) / self.length for f in verdict.fragments]
        bodies = replacement.fragment_bodies(frags, 1.0, pos, ang, vel, om)
        total = math.fsum(fb.mass for fb in bodies)
        scale = g.area / total                               # mass exactly conserved
        d_phys = replacement.area_diameter([fb.area for fb in bodies]) * self.length
        eps = self.eps_of(d_phys)
        rho_parent = b.mass / g.area                         # 1 unless density-scaled
        w.remove_grain(g)
        new = []
        for fb, e in zip(bodies, eps):
            # a density-scaled fragment keeps the momentum its area had in the parent (so total
            # momentum is kept, and kinetic energy can only drop): velocities × ρ_parent / ρ
            k = rho_parent / w.inertia_density(fb.mass * scale)
            new.append(w.add_grain(fb.vertices, fb.position, fb.angle, fb.velocity * k,
                                   fb.angular_velocity * k, mass=fb.mass * scale,
                                   moment=fb.moment * scale, generation=g.generation + 1,
                                   eps=e, parent=g.gid))
        ke1 = replacement.kinetic_energy([n.body for n in new])
        p1 = sum((n.body.mass * np.array(n.body.velocity) for n in new), np.zeros(2))
        scale_p = b.mass * (np.hypot(*vel) + abs(om) * g.d)
        cons = res.conservation
        cons["max_ke_increase"] = max(cons.get("max_ke_increase", 0.0),
                                      (ke1 - ke0) * self.stress * self.length ** 2 * self.thickness)
        dp = float(np.hypot(*(p1 - p0)))
        cons["momentum_rel_change"] = max(cons.get("momentum_rel_change", 0.0),
                                          dp / scale_p if scale_p > 0 else (0.0 if dp == 0 else math.inf))
        res.events.append(dict(step=w.steps, stage=stage, parent=g.gid, generation=g.generation,
                               d=g.d * self.length, load_factor=float(verdict.load_factor),
                               n_fragments=len(new)))
        res.n_fragments += len(new)
        res.n_parents += 1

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
        area = np.array([g.area for g in w.grains.values()]) * self.length ** 2
        d = replacement.area_diameter(area)
        e = w.void_ratio()
        # grains the step is too long for: finer than its floor, unless density scaling covers them
        floor = self.d_floor if w.d_scale < self.d_floor * (1 - 1e-12) else 0.0
        below = int(np.count_nonzero(d / self.length < floor))
        return StageRecord(stage=stage, sigma_v=sigma_v, void_ratio=float(e),
                           n_grains=len(w.grains), n_events=n_events, d=d, area=area, steps=steps,
                           balanced=balanced, n_below_dt_floor=below)

    def snapshot(self, stage, sigma_v):
        polys, gens = self.world.world_polygons()
        self.result.snapshots.append((stage, sigma_v, [p * self.length for p in polys], gens,
                                      self.world.width * self.length,
                                      self.world.piston_y * self.length))

    # --- the protocol -------------------------------------------------------------------------
    def stresses(self) -> np.ndarray:
        ld = self.sc.loading
        return np.geomspace(ld.sigma_min, ld.sigma_max, ld.n_stages)

    def run(self, on_stage=None, resume: dict | None = None) -> RunResult:
        """Run the stages; returns the RunResult.

        At each stage end the World is rebuilt from its checkpoint state (see
        granbreak.dem.checkpoint) and on_stage(self, state) is called with that state (the
        caller writes the records and the checkpoint). resume: a checkpoint state to continue
        from instead of building a new packing. A fault raises faults.DEMFault; the model's
        worker processes are closed however the run ends.
        """
        try:
            return self._run(on_stage, resume)
        finally:
            if self.model is not None:                   # a pool's workers are done
                self.model.close()

    def _run(self, on_stage, resume) -> RunResult:
        from tqdm import tqdm
        t0 = time.perf_counter()
        if resume is None:
            self.build()
            first, sigma_prev, broken_total = 0, 0.0, 0
        else:
            checkpoint.restore(self, resume)
            first, sigma_prev, broken_total = resume["next_stage"], resume["sigma_prev"], resume["broken_total"]
            self.result.resumed_at.append(first)
        wall0 = self.result.wall_time
        for hook in self.build_hooks:
            hook(self)
        ld, bk = self.sc.loading, self.sc.breakage
        sigmas = self.stresses()
        n_snap = self.sc.output.snapshots
        snap_at = set(np.unique(np.linspace(0, len(sigmas) - 1, n_snap).round().astype(int))) \
            if n_snap else set()
        label = self.sc.name + ("" if self.breakage else " (unbreakable)")
        bar = tqdm(total=len(sigmas), initial=first, desc=label, disable=not self.progress,
                   file=sys.stderr, leave=True)
        every = self.sc.relax.check_every
        try:
            for stage in range(first, len(sigmas)):
                sigma_v = sigmas[stage]
                self.stage = stage
                sigma_int = sigma_v / self.stress
                start = self.world.steps
                self.set_stage_dt(sigma_int)
                nr = ld.ramp_steps
                for k in range(1, nr + 1):
                    self.world.step(1, sigma_prev / self.stress + (sigma_int - sigma_prev / self.stress) * k / nr)
                    if k % every == 0 or k == nr:
                        self.watch(sigma_int)
                self.relax(sigma_int)
                n_events = 0
                balanced = True
                cycles = bk.max_cycles if self.breakage else 0
                for cycle in range(cycles):
                    nb = self.check_and_replace(stage, sigma_v, sigma_int, screen=cycle > 0)
                    if nb == 0:
                        break
                    n_events += nb
                    broken_total += nb
                    self.set_stage_dt(sigma_int)
                    self.relax(sigma_int, after_breakage=True)
                    self.watch_overlap()
                    e = self.world.void_ratio()
                    msg = (f"step {self.world.steps:8d}  stage {stage}  sigma_v {sigma_v:.3e} Pa  "
                           f"cycle {cycle}  broken {nb:4d}  grains {len(self.world.grains):5d}  "
                           f"e {e:.4f}")
                    (tqdm.write(msg, file=sys.stderr) if self.progress else self.log(msg))
                else:
                    # every cycle broke grains: the stage ends with grains still breaking
                    balanced = cycles == 0
                self.watch_overlap()
                rec = self.record(stage, float(sigma_v), n_events, self.world.steps - start, balanced)
                self.result.stages.append(rec)
                for hook in self.stage_hooks:
                    hook(self, rec)
                self.result.escaped = max(self.result.escaped, self.count_escaped())
                if stage in snap_at:
                    self.snapshot(stage, float(sigma_v))
                bar.set_postfix_str(f"stage={stage} σ_v={sigma_v:.2e} Pa e={rec.void_ratio:.4f} "
                                    f"broken={broken_total}" + ("" if balanced else " UNBALANCED"))
                bar.update(1)
                if not balanced:
                    msg = (f"stage {stage} (sigma_v {sigma_v:.3e} Pa) ended at max_cycles = "
                           f"{cycles} with grains still breaking: recorded as not balanced")
                    (tqdm.write(msg, file=sys.stderr) if self.progress else self.log(msg))
                sigma_prev = sigma_v
                self.result.wall_time = wall0 + time.perf_counter() - t0
                self._conservation()
                # the stage boundary: the run continues from its checkpoint state, as a resumed run would
                state = checkpoint.capture(self, stage + 1, float(sigma_prev), broken_total)
                self.world = checkpoint.rebuild(self, state)
                if on_stage is not None:
                    on_stage(self, state)
        finally:
            bar.close()
        self.stage = len(sigmas)
        self.result.wall_time = wall0 + time.perf_counter() - t0
        self._conservation()
        return self.result

    def _conservation(self):
        area_now = math.fsum(replacement.polygon_mass_properties(g.vertices)[0]
                             for g in self.world.grains.values())
        cons = self.result.conservation
        cons["area_rel_error"] = abs(area_now - self.initial_area) / self.initial_area
        cons["mass_rel_error"] = abs(self.world.solid_area() - self.initial_mass) / self.initial_mass
        cons.setdefault("momentum_rel_change", 0.0)
        cons.setdefault("max_ke_increase", 0.0)
