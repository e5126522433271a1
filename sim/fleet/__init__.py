"""The fleet on this machine: the launcher, its child supervisor and fleet monitor, the router, the
recorder and `--secure`.  Imports agent/, topology/, sim.scenario, sim.results and sim.engine."""
