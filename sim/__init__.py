"""Whole runs, above agent/ (one robot) and topology/ (the graph): the scenario model (scenario/), the
simulators (engine/), the fleet on this machine (fleet/) and in docker-compose (docker/), what runs
leave (results/), parameter sweeps (sweep/) and the command line (cli.py, args.py)."""
