"""docker-compose fleets: the compose file, its secrets, the recorder's conductor, host-side node
faults and the containers' healthcheck.  Imports sim.fleet and everything below it."""
