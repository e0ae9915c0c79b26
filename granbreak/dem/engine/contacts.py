"""The contacts of the bodies of a pymunk space, averaged over steps, as `gb.Contact` lists: in each
body's frame, forces ON the body, physical units, points that keep each body in moment balance
(granbreak.dem.engine.loads).

    steps = []
    for _ in range(20):
        space.step(dt)
        steps.append(engine.read_arbiters(space))
    contacts = engine.body_contacts(space, steps, dt, outlines, units)   # {body: [gb.Contact, ...]}
    verdict = model.check(outlines[body] * units.length, contacts[body], eps)

Also `sanitize`, the core's contact preparation on arrays, which the oedometer applies before its
own hand-over.
"""
from __future__ import annotations

import numpy as np

from granbreak.contacts import prepare
from granbreak.geometry import Boundary, equivalent_diameter
from granbreak.records import DEFAULT_CONTACT_WIDTH, Contact
from granbreak.dem.engine.arbiters import read_bodies
from granbreak.dem.engine.loads import body_loads, pair_loads


def body_keys(space, bodies) -> dict:
    """pymunk body id → stable integer key: `bodies` in their order 0, 1, ..., then the space's other
    bodies in the order they were added, then its static body. Stable from run to run when the
    bodies are made in the same order (pymunk's ids are memory addresses)."""
    bodies = list(bodies)
    known = {b.id for b in bodies}
    rest = [b for b in space.bodies if b.id not in known]
    order = bodies + rest + [space.static_body]
    return {b.id: k for k, b in enumerate(order)}


def body_contacts(space, steps, dt: float, outlines: dict, units=None, points: str = "balanced",
                  min_width: float = DEFAULT_CONTACT_WIDTH) -> dict:
    """{body: [gb.Contact]} for the bodies of `outlines` that touch anything in `steps`.

    space: the pymunk space (its bodies' present poses define their frames); steps: the
    `read_arbiters(space)` of each step to average over; dt: the time step they were taken at
    (the space's units); outlines: {pymunk.Body: (n,2) polygon in the body frame, the space's
    units} — the grains (walls, pistons and other bodies without an outline get no contacts but
    load the grains they touch); units: a `Units` (points and widths × units.length, forces →
    newtons for units.thickness) or None (returned in the space's units).
    Moments are balanced about each body's centre of gravity; points lie on the outline. A width is
    None (the model's default, Material.contact_width × d_eq) where the patch is narrower than
    min_width × the grain's d_eq: a short pymunk point span is not a contact patch, and a load
    spread over less than an element would depend on the BEM resolution."""
    bodies = list(outlines)
    key_of = body_keys(space, bodies)
    ids, pos, ang, _, _ = read_bodies(space)
    at = {int(i): j for j, i in enumerate(ids)}
    missing = [b for b in bodies if b.id not in at]
    if missing:
        raise ValueError(f"{len(missing)} of the outlines' bodies are not dynamic bodies of this space "
                         f"(e.g. {missing[0]!r}); give the outlines of the space's grains.")
    sel = np.array([at[b.id] for b in bodies], dtype=int)
    centres = np.array([tuple(b.center_of_gravity) for b in bodies], dtype=float).reshape(-1, 2)
    loads = body_loads(pair_loads(steps, dt, key_of), np.arange(len(bodies)), pos[sel], ang[sel],
                       centres=centres, outlines={k: np.asarray(outlines[b], dtype=float)
                                                  for k, b in enumerate(bodies)}, points=points)
    length = 1.0 if units is None else units.length
    force = 1.0 if units is None else units.scale("force")
    out = {}
    for k, (pts, fs, ws) in loads.items():
        narrow = min_width * equivalent_diameter(outlines[bodies[k]])
        out[bodies[k]] = [Contact(p * length, f * force, float(w * length) if w >= narrow and w > 0 else None)
                          for p, f, w in zip(pts, fs, ws)]
    return out


def project_to_boundary(vertices: np.ndarray, points: np.ndarray):
    """Nearest boundary points (k,2) to `points` (k,2), and their arc length s (k,) from vertex 0."""
    b = Boundary(np.asarray(vertices, dtype=float))
    s, _ = b.project_many(np.asarray(points, dtype=float).reshape(-1, 2))
    return b.point(s), s


def sanitize(vertices, points, forces, widths):
    """Contacts ready for the model, in the grain's body frame: `granbreak.contacts.prepare` on arrays
    (every point projected, however far, without a depth warning).

    points (k,2), forces (k,2), widths (k,) (0: the model's default). Points are projected on the
    boundary; where two load intervals would overlap, the boundary between them is shared in
    proportion to their widths (granbreak.contacts.prepare: contacts are never merged into one
    point load). Returns (points, forces, widths), every width explicit.
    """
    forces = np.asarray(forces, dtype=float).reshape(-1, 2)
    widths = np.asarray(widths, dtype=float).reshape(-1)
    if len(forces) == 0:
        return np.zeros((0, 2)), forces, widths
    # a width of a billionth of the perimeter is a point (prepare's arc arithmetic made one 0.0 and
    # Contact refused it, stopping the default oedometer run at 9.8 MPa)
    tiny = 1e-9 * Boundary(np.asarray(vertices, dtype=float)).perimeter
    raw = [Contact(p, f, float(w) if w > tiny else None)
           for p, f, w in zip(np.asarray(points, dtype=float).reshape(-1, 2), forces, widths)]
    # no distance limit: with the mean of an arbiter's points a contact across a corner lay 0.13-0.19
    # d_eq inside the grain (oedometer_small); it is still that contact
    ready = prepare(vertices, raw, tolerance=np.inf, deep=np.inf)
    return (np.array([c.point for c in ready]), np.array([c.force for c in ready]),
            np.array([c.width or 0.0 for c in ready]))
