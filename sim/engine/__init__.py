"""The simulators: the ideal coupled closed loop (numpy, or the compiled kernel) and the networked
simulator (one RobotNode per robot over a simulated faulty network), in virtual time.
Imports agent/, topology/, sim.scenario and sim.results."""
