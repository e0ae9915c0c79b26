"""Checkpoints of an oedometer run at stage boundaries, and the World rebuilt from one.

A checkpoint is plain data — numpy arrays, floats, the RNG's state, the records so far — never
pymunk objects, pickled to DIR/checkpoint.pkl through a temporary file and `os.replace`, so a
kill during the write leaves the previous checkpoint whole.

pymunk's own pickle keeps the contact arbiters and their warm-start impulses, but a restored
space is not the space that was saved: shapes get new addresses, and the arbiter cache and the
solver's order follow them. So the run itself rebuilds its World from the checkpointed state at
every stage boundary: an uninterrupted run and a resumed one then step the same freshly built
world, and end with identical CSVs. What is lost at the boundary is the warm start of one step.

The breakage model's per-shape cache changes only how fast a check is, not its result (a
shape's first and later checks compute the stress by the same products), so a resumed run's
cold model gives the same verdicts as the warm one of the uninterrupted run.
"""
from __future__ import annotations

import os
import pickle
import tempfile
from pathlib import Path

import numpy as np

FORMAT = 1
NAME = "checkpoint.pkl"
_UMASK = os.umask(0o022)
os.umask(_UMASK)


def capture(oed, next_stage: int, sigma_prev: float, broken_total: int, partial: dict | None = None) -> dict:
    """The state of Oedometer `oed` between stages, as plain data; or, with `partial` (the stage's
    next cycle, its first step and its events so far), between two breakage cycles of stage
    next_stage."""
    w = oed.world
    grains, pos, ang, vel, om = w.grain_state()
    # mass and moment as add_grain takes them: the grain's own, before density scaling
    rows = [dict(gid=g.gid, vertices=np.array(g.vertices, dtype=float), mass=float(g.area),
                 moment=float(g.body.moment) / w.inertia_density(g.area), generation=g.generation, eps=float(g.eps),
                 parent=g.parent, last_lf=g.last_lf, last_load=float(g.last_load),
                 pieces=[np.array([tuple(q) for q in s.get_vertices()], dtype=float) for s in g.shapes])
            for g in grains]
    p = w.piston
    world = dict(width=w.width, wall_height=oed.wall_height, steps=w.steps, dt=w.dt,
                 collision_bias=w.space.collision_bias, damping=w.space.damping,
                 piston_force=w.piston_force, next_gid=w.next_gid,
                 piston=dict(mass=float(p.mass), position=tuple(p.position), velocity=tuple(p.velocity)))
    return dict(format=FORMAT, scenario=oed.sc.as_toml_dict(), source=oed.sc.source,
                next_stage=int(next_stage), sigma_prev=float(sigma_prev), broken_total=int(broken_total),
                partial=partial,
                grains=rows, position=pos.copy(), angle=ang.copy(), velocity=vel.copy(),
                angular_velocity=om.copy(), world=world, rng=oed.rng.bit_generator.state,
                initial_area=oed.initial_area, initial_mass=oed.initial_mass,
                result=oed.result)


def rebuild(oed, state: dict):
    """A new World for `oed` holding exactly the state of a checkpoint (grains in the same order,
    with the same gids, collision shapes, masses, moments, positions, angles and velocities,
    piston and stepping). The collision shapes are taken as they were, not cut again from the
    polygons: convex decomposition was 4.9 s of a 6.7 s rebuild of 840 grains."""
    ws = state["world"]
    w = oed._world(ws["width"], ws["wall_height"])
    for k, row in enumerate(state["grains"]):
        g = w.add_grain(row["vertices"], state["position"][k], float(state["angle"][k]),
                        state["velocity"][k], float(state["angular_velocity"][k]), mass=row["mass"],
                        moment=row["moment"], generation=row["generation"], eps=row["eps"],
                        parent=row["parent"], pieces=row.get("pieces"))
        g.gid, g.last_lf, g.last_load = row["gid"], row["last_lf"], row["last_load"]
    w.next_gid = ws["next_gid"]
    pk = ws["piston"]
    w.add_piston(0.0, pk["mass"])
    w.piston.position, w.piston.velocity = pk["position"], pk["velocity"]
    w.steps, w.dt, w.piston_force = ws["steps"], ws["dt"], ws["piston_force"]
    w.space.collision_bias, w.space.damping = ws["collision_bias"], ws["damping"]
    old = getattr(oed, "world", None)
    if old is not None and hasattr(old, "step_hooks"):      # observers of the old world stay on
        w.step_hooks = list(old.step_hooks)
    return w


def restore(oed, state: dict):
    """Put checkpoint `state` into a freshly constructed Oedometer (in place of `build`)."""
    oed.wall_height = state["world"]["wall_height"]
    oed.world = rebuild(oed, state)
    oed.rng.bit_generator.state = state["rng"]
    oed.initial_area, oed.initial_mass = state["initial_area"], state["initial_mass"]
    oed.result = state["result"]
    oed.packing = oed.result.packing


def atomic_write(path: str | Path, data: bytes):
    """Write `data` to `path` through a temporary file in the same directory, fsync and
    os.replace: a reader, or a kill at any moment, finds the old file or the new one whole."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}-", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)          # mkstemp's 0600 would hide the file from others
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write(directory: str | Path, state: dict, name: str = NAME) -> Path:
    """Pickle `state` to directory/name atomically."""
    path = Path(directory) / name
    atomic_write(path, pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL))
    return path


def read(directory: str | Path) -> dict | None:
    """The checkpoint in `directory`, or None when there is none; ValueError when it is not one
    this version wrote."""
    path = Path(directory) / NAME
    if not path.is_file():
        return None
    try:
        with open(path, "rb") as fh:
            state = pickle.load(fh)
    except Exception as err:                  # noqa: BLE001 — any unreadable file is the same error
        raise ValueError(f"{path}: not a readable granbreak checkpoint ({type(err).__name__}: {err}).") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise ValueError(f"{path}: checkpoint format {state.get('format') if isinstance(state, dict) else '?'} "
                         f"is not {FORMAT}, the one this granbreak reads.")
    return state


def inspect(directory: str | Path, **sections):
    """(Oedometer, state): the world a run left in `directory`, without a breakage model, to look at
    or step (sections: scenario tables to change first, as Scenario.replace takes them)."""
    from granbreak.dem import scenario
    from granbreak.dem.oedometer import Oedometer
    state = read(directory)
    if state is None:
        raise ValueError(f"{directory}: no {NAME} (has the run completed a stage?)")
    sc = scenario.validate(state["scenario"], state["source"])
    oed = Oedometer(sc.replace(**sections) if sections else sc, progress=False,
                    model_factory=lambda *a, **k: None)
    restore(oed, state)
    return oed, state
