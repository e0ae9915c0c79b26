"""The DEM layer: pymunk oedometer with particle replacement, in three rooms.

- `granbreak.dem.engine`: the only code that touches pymunk (the World, arbiter reads, loads,
  bodies, units) — what a pymunk loop of your own calls;
- `granbreak.dem.protocol`: the oedometer protocol (scenario, packing, Oedometer, crushing,
  faults, checkpoint, results);
- `granbreak.dem.outputs`: what a run leaves on disk (tables, run summary, run.json, figures, VTK,
  movie, the run directory).

`run_scenario` (granbreak.dem.run) runs a scenario into a directory; `sweep` runs many on Dask;
`analysis` holds the yardsticks every room reads (PSD, void ratio, B_r, fractal and NCL fits).

    from granbreak.dem import scenario
    from granbreak.dem import run_scenario
    run_scenario(scenario.load("oedometer_small"), "out/oedometer_small")
"""
from granbreak.dem.protocol import scenario
from granbreak.dem.protocol.oedometer import Oedometer, make_material
from granbreak.dem.protocol.results import RunResult, StageRecord
from granbreak.dem.outputs.recorder import write_result
from granbreak.dem.outputs.summary import summary
from granbreak.dem.run import run_scenario

__all__ = ["Oedometer", "RunResult", "StageRecord", "make_material", "run_scenario", "summary",
           "write_result", "scenario"]
