"""The DEM layer: pymunk oedometer with particle replacement (the only place that imports pymunk).

    from granbreak.dem import scenario
    from granbreak.dem import run_scenario
    run_scenario(scenario.load("oedometer_small"), "out/oedometer_small")
"""
from granbreak.dem.protocol import scenario
from granbreak.dem.protocol.oedometer import Oedometer, make_material
from granbreak.dem.protocol.results import RunResult, StageRecord
from granbreak.dem.run import run_scenario, summary, write_result

__all__ = ["Oedometer", "RunResult", "StageRecord", "make_material", "run_scenario", "summary",
           "write_result", "scenario"]
