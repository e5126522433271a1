"""One robot: the pure numeric core (paths, Frenet errors, the paper's laws, RK4)
and, around it, the robot process that runs it over a transport."""
