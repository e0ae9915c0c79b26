"""One breakage cycle of an oedometer stage, and the replacement of a broken grain.

A cycle reads every grain's contacts (forces averaged over a few steps, in physical units),
hands the loaded breakable grains to the breakage hook (granbreak.BreakageHook: a
BreakageModel or a CheckPool), checks that the fragments it returns tile their parent, and
replaces each broken grain by its fragments in the World, keeping mass exactly and momentum and
kinetic energy within round-off (the figures go to the RunResult's conservation record).
"""
from __future__ import annotations

import math
import time

import numpy as np

from granbreak import replacement
from granbreak.geometry import area_diameter, signed_area
from granbreak.geometry import as_polygon
from granbreak.items import raise_interrupt
from granbreak.records import Contact, Material
from granbreak.dem.protocol.scenario import BreakageSpec
from granbreak.dem.engine import Units, fragment_states, sanitize


MAX_CASES = 20          # reproducers kept per run (cases.json)


class Crusher:
    """Checks and replaces grains of a World for one oedometer run.

    model: the breakage hook; material: the run's Material (contact width, strengths of new
    fragments); units: the World's units; spec: the scenario's [breakage] table; average_steps:
    steps the contact forces are averaged over; rng: the strength scatter's generator; result:
    the RunResult the counts and conservation figures go to; log: one-line messages;
    fragment_material: the Material fragments draw their strengths from (None: material).
    """

    def __init__(self, model, material: Material, units: Units, spec: BreakageSpec, average_steps: int,
                 rng: np.random.Generator, result, log, fragment_material: Material | None = None):
        self.model, self.material, self.units, self.spec = model, material, units, spec
        self.average_steps, self.rng, self.result, self.log = average_steps, rng, result, log
        self.fragment_material = fragment_material or material

    def strength(self, d_phys, fragments: bool = False) -> np.ndarray:
        """Damage thresholds of grains (fragments: of new fragments) of diameter d [m] (size law,
        Weibull scatter, d_min)."""
        m = self.fragment_material if fragments else self.material
        return m.strength(np.atleast_1d(d_phys), self.rng)

    def averaged_contacts(self, world, sigma_int):
        """Contacts of every grain, forces averaged over `average_steps` steps, in body frames
        and physical units: dict gid -> list[Contact] (the World's moment-balanced points on the
        outline, granbreak.dem.engine.loads). Widths narrower than the material's contact
        width (Material.contact_width × d) are left to the model (None), which spreads them over that:
        a pymunk point span is not a contact patch, and the load must not depend on the resolution."""
        raw = world.averaged_contacts(self.average_steps, sigma_int)
        by_gid = {g.gid: g for g in world.grains.values()}
        out = {}
        for gid, (pt, f, wd) in raw.items():
            v = by_gid[gid].vertices
            pt, f, wd = sanitize(v, pt, f, wd)
            wd = np.where(wd >= self.material.contact_width * by_gid[gid].d, wd, 0.0)
            pt, f, wd = pt * self.units.length, self.units.force(f), wd * self.units.length
            out[gid] = [Contact(point=p, force=ff, width=float(w) if w > 0 else None)
                        for p, ff, w in zip(pt, f, wd)]
        return out

    def cycle(self, world, stage, sigma_int, screen: bool = False) -> int:
        """One breakage check of all loaded breakable grains; replaces the broken ones.

        screen: skip grains whose load factor, extrapolated from their last check by the
        homogeneity of ψ in the loads (λ_now ≈ λ_last · F_last / F_now, F the largest contact
        force), exceeds the scenario's `screen` factor. Returns the number of broken grains.
        """
        contacts = self.averaged_contacts(world, sigma_int)
        by_gid = {g.gid: g for g in world.grains.values()}
        min_c = self.spec.min_contacts
        factor = self.spec.screen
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
                g.model_vertices = g.vertices * self.units.length
        items = [(g.model_vertices, cs, g.eps) for g, cs, _ in cand]
        t0 = time.perf_counter()
        try:
            verdicts = self.model.check_many(items)
        except Exception as err:                 # find the grain(s) the model fails on
            raise_interrupt(err)
            verdicts = [self._check_one(g, item) for (g, _, _), item in zip(cand, items)]
        self.result.model_time += time.perf_counter() - t0
        for (g, _, load), v in zip(cand, verdicts):
            if v is not None:
                g.last_lf, g.last_load = float(v.load_factor), load
        broken = [(g, v) for (g, cs, _), v in zip(cand, verdicts)
                  if v is not None and v.broken and len(v.fragments) > 1 and self.valid(g, v, cs)]
        for g, v in broken:
            self.replace(world, g, v, stage)
        return len(broken)

    def valid(self, g, verdict, contacts=()) -> bool:
        """Fragments are simple polygons whose areas sum to the parent's (1e-9 relative); they are
        kept cleaned (repeated vertices dropped, counter-clockwise), whatever model made them.
        Otherwise the breakage is rejected, counted (run.json rejected_fragments), logged, and the
        grain with its loads kept as a reproducer (cases.json)."""
        parent = abs(signed_area(g.model_vertices))
        try:                                     # as_polygon: simple, nonzero area, counter-clockwise
            frags = [as_polygon(f, "fragment") for f in verdict.fragments]
            total = math.fsum(signed_area(f) for f in frags)
            why = (None if abs(total - parent) <= 1e-9 * parent else
                   f"the fragments' areas sum to {total / parent:.12g} of the parent's")
        except (ValueError, TypeError) as err:
            why = str(err)
        if why is None:
            verdict.fragments = frags
            return True
        res = self.result
        res.rejected_fragments += 1
        self._keep_case("rejected_fragments", g, contacts, why, verdict.fragments)
        if res.rejected_fragments <= 5:
            self.log(f"rejected the fragments of grain {g.gid}: {why} (its loads are kept in cases.json)")
        return False

    def _keep_case(self, kind: str, g, contacts, why: str, fragments=()):
        """A grain the run could not break cleanly, as a reproducer: vertices [m], contacts (point,
        force, width), eps, what went wrong (at most MAX_CASES per run)."""
        cases = self.result.cases
        if len(cases) < MAX_CASES:
            cases.append(dict(kind=kind, gid=int(g.gid), why=why, eps=float(g.eps),
                              vertices=np.asarray(g.model_vertices, dtype=float).tolist(),
                              contacts=[[list(map(float, c.point)), list(map(float, c.force)), c.width]
                                        for c in contacts],
                              fragments=[np.asarray(f, dtype=float).tolist() for f in fragments]))

    def _check_one(self, g, item):
        """One check; a model error on grain g is counted and reported (run.json check_errors), its
        loads kept as a reproducer (cases.json), and the grain survives this check, instead of
        aborting the run."""
        try:
            return self.model.check(*item)
        except Exception as err:                 # noqa: BLE001 — reported, not hidden
            raise_interrupt(err)
            res = self.result
            res.check_errors += 1
            self._keep_case("check_error", g, item[1], f"{type(err).__name__}: {err}")
            if res.check_errors <= 5:
                self.log(f"breakage check failed on grain {g.gid} ({len(item[1])} contacts): "
                         f"{type(err).__name__}: {err} (its loads are kept in cases.json)")
            return None

    def replace(self, w, g, verdict, stage):
        """Grain g of World w → its fragments: mass exactly, momentum and kinetic energy kept
        (bookkept in result.conservation), strengths drawn for the fragments' sizes."""
        res = self.result
        b = g.body
        pos, ang = np.array(b.position), float(b.angle)
        vel, om = np.array(b.velocity), float(b.angular_velocity)
        ke0 = replacement.kinetic_energy([b])
        p0 = b.mass * vel
        # the grain's own mass (its area: density 1), split by area: mass exactly conserved
        bodies = fragment_states(verdict, b, g.vertices, 1.0 / self.units.length, mass=g.area)
        d_phys = area_diameter([fb.area for fb in bodies]) * self.units.length
        eps = self.strength(d_phys, fragments=True)
        rho_parent = b.mass / g.area                         # 1 unless density-scaled
        w.remove_grain(g)
        new = []
        for fb, e in zip(bodies, eps):
            # a density-scaled fragment keeps the momentum its area had in the parent (so total
            # momentum is kept, and kinetic energy can only drop): velocities × ρ_parent / ρ
            k = rho_parent / w.inertia_density(fb.mass)
            new.append(w.add_grain(fb.vertices, fb.position, fb.angle, fb.velocity * k,
                                   fb.angular_velocity * k, mass=fb.mass,
                                   moment=fb.moment, generation=g.generation + 1,
                                   eps=e, parent=g.gid))
        ke1 = replacement.kinetic_energy([n.body for n in new])
        p1 = sum((n.body.mass * np.array(n.body.velocity) for n in new), np.zeros(2))
        scale_p = b.mass * (np.hypot(*vel) + abs(om) * g.d)
        cons = res.conservation
        cons["max_ke_increase"] = max(cons.get("max_ke_increase", 0.0),
                                      self.units.energy(ke1 - ke0))
        dp = float(np.hypot(*(p1 - p0)))
        cons["momentum_rel_change"] = max(cons.get("momentum_rel_change", 0.0),
                                          dp / scale_p if scale_p > 0 else (0.0 if dp == 0 else math.inf))
        res.events.append(dict(step=w.steps, stage=stage, parent=g.gid, generation=g.generation,
                               d=g.d * self.units.length, load_factor=float(verdict.load_factor),
                               n_fragments=len(new)))
        res.n_fragments += len(new)
        res.n_parents += 1
