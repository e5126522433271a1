"""One robot: the laws as plain functions (paths, Frenet errors, the paper's laws, RK4), the node
built from its RobotConfig, the message codec and keys, the receive-side link faults, the transport
and the process.  Imports topology/ at most, never sim/."""
