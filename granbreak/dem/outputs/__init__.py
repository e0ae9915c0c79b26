"""The outputs room: what a run leaves on disk, from the protocol's records (`vtk`: ParaView time
series of the grains and the force network; `animate`: the movie drawn from them)."""
