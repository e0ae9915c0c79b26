"""The outputs room: what a run leaves on disk, from the protocol's records.

- `summary`: `RunSummary`, a run's stages in one typed record (a `StageRow` per stage: ncl.csv's
  row; yield, the NCL past it, the final fractal fit and void ratio);
- `tables`: ncl.csv, psd.csv, events.csv, cases.json and their column schemas;
- `info`: run.json, its status vocabulary, reading it back;
- `figures`: ncl.png, psd.png, the packing snapshots, fault.png;
- `vtk`: ParaView time series of the grains and the force network; `animate`: the movie drawn
  from them;
- `rundir`: the run directory — its output names, the lock, claiming a directory;
- `recorder`: one run's files as the run goes (`Recorder`, on the Oedometer's callbacks) or at
  once (`write_result`).

Reads granbreak.dem.protocol (results, checkpoint, scenario) and the engine's World only through
the Oedometer it is handed; the protocol never imports this room.
"""
