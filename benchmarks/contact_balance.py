"""Moment balance of the contacts read from pymunk: the mean of an arbiter's points against the
moment-balanced points of granbreak.dem.engine.loads, on a relaxed packing.

    python benchmarks/contact_balance.py [--scenario oedometer_small] [--stages 3] [--steps 40]
    python benchmarks/contact_balance.py --checkpoint out/oedometer_small   # a crushed packing

The scenario's packing, without breakage, is taken through its first stages (ramp, relax: what an
oedometer stage does before its breakage check); after each, its contacts are averaged over
`--steps` steps and every grain with two or more contacts is checked by the scenario's model
(BreakageModel at its resolution, residuals not warned), contacts read two ways:

- **mid**: each arbiter's force at the mean of its two contact points, width the span (the read
  before);
- **balanced**: at the point of the span that keeps the grain in moment balance, on its outline
  (`engine.body_loads`, what the oedometer hands over now).

Printed per stage: the share of grains whose relative residual |(ΣF, ΣM/ℓ)| / Σ|F| exceeds
`bem.RESIDUAL_TOL` (the model's ResidualWarning), the median and the largest residual; and, as the
reference neither read can see, the residual of the per-point impulses pymunk's solver applied
(read from its private cffi struct, `cpContact.jnAcc/jtAcc`): how far the grains really are from
equilibrium. With `--checkpoint DIR` the packing is the one a run left (fragments of several convex
pieces among them), relaxed again at its last stress. No timing: numbers of physics, the same run to run.
"""
from __future__ import annotations

import argparse
import math

import numpy as np

from granbreak import BreakageModel
from granbreak.bem import RESIDUAL_TOL
from granbreak.dem import Oedometer, scenario
from granbreak.dem.engine import body_loads, pair_loads, sanitize
from granbreak.geometry import Boundary
from granbreak.records import Contact


def true_loads(space, dt):
    """{body id: (net force (2,), net moment about the body origin, world frame)} of the per-point
    impulses of the last step (pymunk's private cffi struct: not for production code)."""
    from pymunk._chipmunk_cffi import ffi, lib
    out = {}
    for arb in space._get_arbiters():
        count = lib.cpArbiterGetCount(arb)
        if count == 0:
            continue
        n = arb.n
        for body, r_of, sign in ((arb.body_a, "r1", -1.0), (arb.body_b, "r2", 1.0)):
            key = int(ffi.cast("uintptr_t", lib.cpBodyGetUserData(body)))
            f_sum, m_sum = out.get(key, (np.zeros(2), 0.0))
            cog = lib.cpBodyGetPosition(body)
            for i in range(count):
                c = arb.contacts[i]
                j = sign * np.array([n.x * c.jnAcc - n.y * c.jtAcc, n.y * c.jnAcc + n.x * c.jtAcc]) / dt
                r = getattr(c, r_of)                  # from the body's centre of gravity, world frame
                f_sum = f_sum + j
                m_sum += r.x * j[1] - r.y * j[0]
            out[key] = (f_sum, m_sum)
    return out


def residuals(oed, model, steps: int, sigma_int: float) -> dict:
    """Residuals per rule ("mid", "balanced", "pymunk") of every grain with two or more contacts (NaN
    where the model refused the check), and "errors": (rule, gid, message, contacts) of those."""
    w = oed.world
    collected, truth = [], {}
    for _ in range(steps):
        w.step(1, sigma_int)
        collected.append(w.arbiters())
        for key, (f, m) in true_loads(w.space, w.dt).items():
            f0, m0 = truth.get(key, (np.zeros(2), 0.0))
            truth[key] = (f0 + f / steps, m0 + m / steps)
    grains, pos, ang, _, _ = w.grain_state()
    pairs = pair_loads(collected, w.dt, w.contact_keys())
    gids = [g.gid for g in grains]
    outlines = {g.gid: g.vertices for g in grains}
    by_gid = {g.gid: g for g in grains}
    out = {"mid": [], "balanced": [], "pymunk": [], "errors": []}
    reads = {rule: body_loads(pairs, gids, pos, ang, outlines=outlines, points=rule) for rule in ("mid", "balanced")}
    ell_m = oed.units.length
    for gid in reads["balanced"]:
        g = by_gid[gid]
        if len(reads["balanced"][gid][1]) < 2:
            continue
        for rule in ("mid", "balanced"):
            pt, f, wd = sanitize(g.vertices, *reads[rule][gid])
            wd = np.where(wd >= oed.material.contact_width * g.d, wd, 0.0)      # as the oedometer hands over
            cs = [Contact(p * ell_m, oed.units.force(ff), float(x * ell_m) if x > 0 else None)
                  for p, ff, x in zip(pt, f, wd)]
            try:
                out[rule].append(model.check(g.vertices * ell_m, cs, eps=1e300).residual)
            except ValueError as err:                 # a check the model refuses: counted, not measured
                out["errors"].append((rule, gid, str(err), cs))
                out[rule].append(np.nan)
        f_net, m_net = truth.get(g.body.id, (np.zeros(2), 0.0))
        ell = Boundary(g.vertices).perimeter / (2 * math.pi)
        total = float(np.hypot(*reads["balanced"][gid][1].T).sum())
        out["pymunk"].append(math.hypot(f_net[0], f_net[1], m_net / ell) / total)
    errors = out.pop("errors")
    res = {k: np.array(v) for k, v in out.items()}
    res["errors"] = errors
    return res


def point_offsets(oed) -> dict:
    """Where each two-point arbiter's force acts, against where pymunk's own per-point normal
    impulses put it (t* = jn₂ / (jn₁ + jn₂) along the span, from its private cffi struct), one step:
    distances along the span in units of the largest grain diameter, for the balanced point (this
    step's arbiters balanced per grain) and for the midpoint."""
    from pymunk._chipmunk_cffi import lib
    from granbreak.dem.engine import loads
    w = oed.world
    w.step(1, -w.piston_force / w.width)
    a = w.arbiters()
    tstar = []
    for arb in w.space._get_arbiters():                   # the batch walks the same cached arbiters
        n = lib.cpArbiterGetCount(arb)
        if n:
            j1, j2 = (arb.contacts[0].jnAcc, arb.contacts[1].jnAcc) if n == 2 else (0.0, 0.0)
            tstar.append(j2 / (j1 + j2) if j1 + j2 > 0 else np.nan)
    tstar = np.array(tstar)
    grains, pos, _, _, _ = w.grain_state()
    idx = {g.gid: i for i, g in enumerate(grains)}
    first, second, force, body, which = [], [], [], [], []
    for e, ((ka, kb), imp, pa, pb_) in enumerate(zip(loads.stable_keys(a.ids, w.contact_keys()), a.impulse,
                                                     a.point_a, a.point_b)):
        for key, pts, sign in ((ka, pa, 1.0), (kb, pb_, -1.0)):
            if int(key) in idx:
                c = pos[idx[int(key)]]
                first.append(pts[0] - c), second.append(pts[1] - c), force.append(sign * imp)
                body.append(idx[int(key)]), which.append(e)
    first, second, force, body, which = map(np.array, (first, second, force, body, which))
    t = loads.balance(first, second, force, body)
    span = np.hypot(*(second - first).T)
    sel = np.isfinite(tstar[which]) & (span > 1e-3)
    out = {"n": int(sel.sum())}
    for name, tt in (("balanced", t[sel]), ("mid", np.full(sel.sum(), 0.5))):
        d = np.abs(tt - tstar[which][sel]) * span[sel]
        out[name] = (float(np.median(d)), float(np.quantile(d, 0.9)))
    return out


def crushed(directory, steps: int) -> int:
    """The table's row for the state a run left in `directory`, relaxed again at its stress."""
    from granbreak.dem.protocol import checkpoint
    oed, state = checkpoint.inspect(directory)
    s_int = state["sigma_prev"] / oed.units.stress
    oed.stage = state["next_stage"]
    oed.set_stage_dt(s_int)
    oed.relax(s_int)
    m = oed.sc.model
    model = BreakageModel(oed.material, elements=m.elements, grid=m.grid, on_residual="ignore")
    r = residuals(oed, model, steps, s_int)
    multi = sum(len(g.shapes) > 1 for g in oed.world.grains.values())
    print(f"{directory}: {len(oed.world.grains)} grains ({multi} of several convex pieces) at "
          f"{state['sigma_prev']:.3g} Pa, {len(r['mid'])} with two or more contacts; share above {RESIDUAL_TOL}:")
    print("| read | share | median | max |")
    print("|---|---|---|---|")
    for k in ("mid", "balanced", "pymunk"):
        x = r[k][np.isfinite(r[k])]
        print(f"| {k} | {np.mean(x > RESIDUAL_TOL):.1%} | {np.median(x):.3g} | {x.max():.3g} |")
    if r["errors"]:
        print(f"checks the model refused: {len(r['errors'])} ({'; '.join(sorted({e[0] + ': ' + e[2] for e in r['errors']}))})")
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="oedometer_small")
    ap.add_argument("--stages", type=int, default=3, help="stages to take the packing through")
    ap.add_argument("--steps", type=int, default=40, help="steps the contacts are averaged over")
    ap.add_argument("--grains", type=int, default=0, help="n_grains (0: the scenario's)")
    ap.add_argument("--checkpoint", help="a run's directory: its end state instead of a new packing")
    ns = ap.parse_args(argv)
    if ns.checkpoint:
        return crushed(ns.checkpoint, ns.steps)
    sc = scenario.load(ns.scenario).replace(breakage={"enabled": False, "control": False},
                                            output={"progress": False})
    if ns.grains:
        sc = sc.replace(packing={"n_grains": ns.grains})
    oed = Oedometer(sc)
    oed.build()
    m = sc.model
    model = BreakageModel(oed.material, elements=m.elements, grid=m.grid, on_residual="ignore")
    print(f"{ns.scenario}: {len(oed.world.grains)} grains, contacts averaged over {ns.steps} steps, "
          f"share of grains with residual > {RESIDUAL_TOL}")
    print("| stage | sigma_v [Pa] | grains | mid: share | mid: median / max | balanced: share "
          "| balanced: median / max | pymunk per-point: share | median / max |")
    print("|---|---|---|---|---|---|---|---|---|")
    prev = 0.0
    for stage, sigma in enumerate(oed.stresses()[:ns.stages]):
        s_int = sigma / oed.units.stress
        oed.stage = stage
        oed.set_stage_dt(s_int)
        nr = sc.loading.ramp_steps
        for k in range(1, nr + 1):
            oed.world.step(1, prev / oed.units.stress + (s_int - prev / oed.units.stress) * k / nr)
        oed.relax(s_int)
        r = residuals(oed, model, ns.steps, s_int)
        fin = {k: r[k][np.isfinite(r[k])] for k in ("mid", "balanced", "pymunk")}
        cells = [f"{np.mean(x > RESIDUAL_TOL):.1%} | {np.median(x):.3g} / {x.max():.3g}" for x in fin.values()]
        print(f"| {stage} | {sigma:.3g} | {len(r['mid'])} | " + " | ".join(cells) + " |")
        prev = sigma
    off = point_offsets(oed)
    print(f"\nwhere the force acts on a two-point arbiter, against pymunk's own per-point impulses ({off['n']} "
          f"grain sides, one step), in largest grain diameters: balanced point median {off['balanced'][0]:.2g} "
          f"(90 % {off['balanced'][1]:.2g}), midpoint median {off['mid'][0]:.2g} (90 % {off['mid'][1]:.2g})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
