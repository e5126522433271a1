"""`pathsync chaos`: random fault schedules from one seed (VOPR-style swarm testing), safety and
liveness checkers, shrinking to a minimal reproducer, replay in the real fleet.  Layer: above
sim.sweep, below sim.cli (tests/test_layers.py)."""
