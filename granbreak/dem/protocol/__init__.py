"""The protocol room: oedometric compression of a crushable packing, in the engine's World.

- `scenario`: the typed TOML records a run is made of (what every room reads);
- `packing`: random convex grains and their deposition into the box;
- `oedometer`: `Oedometer`, the stage protocol — ramp the piston stress, breakage cycles, close the
  stage (record, checkpoint state, hooks);
- `crushing`: `Crusher`, one breakage cycle: contacts → the breakage hook → fragments in the World;
- `faults`: the detectors that stop a run gone wrong (`DEMFault`), and the rule for failed checks
  (`CheckFailure`);
- `checkpoint`: the run's state as plain data, the World rebuilt from it, and its file;
- `results`: `StageRecord`, `RunResult`, what a run produced.

Nothing here writes a run's output files: that is granbreak.dem.outputs, which reads these records.
The names users call are on granbreak.dem (`Oedometer`, `RunResult`, `StageRecord`, `make_material`,
`scenario`).
"""
