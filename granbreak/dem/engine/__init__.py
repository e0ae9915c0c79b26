"""The engine room: the only code of granbreak that touches pymunk, and what a pymunk loop of your
own needs to call the breakage hook (docs/custom_loop.py).

- `Units`, `step_rates`: a mm-scale problem as numbers pymunk steps well, and back (units.py);
- `read_arbiters`, `read_bodies`: a space's contacts and bodies in one pymunk.batch call each
  (arbiters.py);
- `pair_loads`, `body_loads`: the arbiters of n steps → per-body loads, averaged, in body frames, with
  moment-balanced points (loads.py: pure numpy); `body_contacts`: the same as gb.Contact lists in
  physical units (contacts.py);
- `polygon_body`, `convex_shapes`, `fragment_states`, `replace`: polygons → bodies and shapes, a broken
  body → its fragments in the space, in whichever frame the verdict came (bodies.py);
- `World`: the oedometer's box, piston and grains (world.py).
"""
from granbreak.dem.engine.units import QUANTITIES, Units, step_rates
from granbreak.dem.engine.arbiters import ArbiterData, read_arbiters, read_bodies
from granbreak.dem.engine.loads import PairLoads, balance, body_loads, onto_outline, pair_loads
from granbreak.dem.engine.contacts import body_contacts, body_keys, project_to_boundary, sanitize
from granbreak.dem.engine.bodies import convex_shapes, fragment_states, polygon_body, replace
from granbreak.dem.engine.world import BOX_GROUP, Grain, World

__all__ = ["Units", "QUANTITIES", "step_rates", "ArbiterData", "read_arbiters", "read_bodies", "PairLoads",
           "pair_loads", "body_loads", "balance", "onto_outline", "body_contacts", "body_keys",
           "project_to_boundary", "sanitize", "polygon_body", "convex_shapes", "fragment_states", "replace",
           "World", "Grain", "BOX_GROUP"]
