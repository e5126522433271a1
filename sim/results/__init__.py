"""What a run leaves: the run directory, timeseries, MCAP recordings, metrics and figures.
Imports agent/, topology/ and sim.scenario."""
