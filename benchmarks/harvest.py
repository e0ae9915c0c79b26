"""Contact sets harvested from a DEM run: what a real loop hands the breakage hook.

    python benchmarks/harvest.py [--scenario oedometer] [--stages N] [--per-stage 40] [--out FILE]

Runs a scenario's oedometer (its packing, its stages up to N) and, at every breakage cycle, keeps a
sample of the grains it checks in two forms:

- "adapter": the contacts granbreak's own pymunk adapter hands the hook (forces averaged over the
  scenario's steps, points projected, widths);
- "arbiter": what a custom pymunk loop gets from one step's arbiters — one contact per arbiter, at
  the mean of its contact points (a vertex when it has one point), width the span of its points
  (none for one point), force impulse / dt: corner contacts at vertices, whole-face contacts.

Grains are kept with their threshold eps, so that the sets mix grains near breakage (load factor
0.5-2) with ones far from it. The JSON (list of {source, stage, gid, vertices, contacts [[point,
force, width]], eps}, SI, body frame) feeds `benchmarks/resolution.py --harvested FILE`.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from granbreak.dem import scenario as scenarios
from granbreak.dem.protocol.crushing import Crusher
from granbreak.dem.protocol.oedometer import Oedometer

HERE = Path(__file__).parent


def arbiter_contacts(world, units) -> dict:
    """gid -> [(point, force, width)] from one step's arbiters, as a custom loop reads them (body
    frame, SI): the mean of the arbiter's points on the grain, width their span (None for one point)."""
    a = world.arbiters()
    grains, pos, ang, _, _ = world.grain_state()
    index = {g.body.id: k for k, g in enumerate(grains)}
    out: dict = {}
    for (ida, idb), imp, pa, pb, n in zip(a.ids, a.impulse, a.point_a, a.point_b, a.count):
        for body, pts, f in ((ida, pa, imp), (idb, pb, -imp)):
            k = index.get(int(body))
            if k is None:
                continue
            c, s = math.cos(ang[k]), math.sin(ang[k])
            rot = np.array([[c, s], [-s, c]])                 # world -> body
            p = (pts[:n] - pos[k]) @ rot.T
            point = p.mean(axis=0) * units.length
            width = float(np.hypot(*(p[0] - p[-1]))) * units.length if n > 1 else None
            force = units.force(rot @ (f / world.dt))
            out.setdefault(grains[k].gid, []).append((point.tolist(), force.tolist(), width or None))
    return out


def harvest(sc, stages: int, per_stage: int, seed: int = 0) -> list[dict]:
    rng = np.random.default_rng(seed)
    rows: list[dict] = []
    original = Crusher.cycle

    def cycle(self, world, stage, sigma_int, screen=False):
        raw = arbiter_contacts(world, self.units)
        adapter = self.averaged_contacts(world, sigma_int)
        by_gid = {g.gid: g for g in world.grains.values()}
        gids = [g for g in adapter if math.isfinite(by_gid[g].eps) and len(adapter[g]) >= 2]
        for gid in rng.permutation(gids)[:per_stage]:
            g = by_gid[int(gid)]
            v = (g.vertices * self.units.length).tolist()
            rows.append(dict(source="adapter", stage=int(stage), gid=int(gid), vertices=v, eps=float(g.eps),
                             contacts=[[list(c.point), list(c.force), c.width] for c in adapter[int(gid)]]))
            if len(raw.get(int(gid), ())) >= 2:
                rows.append(dict(source="arbiter", stage=int(stage), gid=int(gid), vertices=v, eps=float(g.eps),
                                 contacts=[list(c) for c in raw[int(gid)]]))
        return original(self, world, stage, sigma_int, screen)

    Crusher.cycle = cycle
    try:
        sc = sc.replace(loading={"n_stages": sc.loading.n_stages}, breakage={"control": False})
        oed = Oedometer(sc, progress=False, log=lambda s: None)
        stop = stages
        oed.stage_hooks.append(lambda o, rec: _stop(rec.stage, stop))
        try:
            oed.run()
        except _Done:
            pass
    finally:
        Crusher.cycle = original
    return rows


class _Done(Exception):
    pass


def _stop(stage, stop):
    if stop is not None and stage + 1 >= stop:
        raise _Done


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="oedometer")
    ap.add_argument("--stages", type=int, default=None, help="stop after this many stages")
    ap.add_argument("--per-stage", type=int, default=40, help="grains kept per breakage cycle")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    sc = scenarios.load(args.scenario)
    rows = harvest(sc, args.stages, args.per_stage)
    out = Path(args.out or HERE / "data" / f"harvested_{sc.name}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows))
    n = {s: sum(r["source"] == s for r in rows) for s in ("adapter", "arbiter")}
    print(f"{len(rows)} contact sets ({n['adapter']} adapter, {n['arbiter']} arbiter) -> {out}")


if __name__ == "__main__":
    main()
