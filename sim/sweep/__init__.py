"""Parameter sweeps: a grid of simulator runs, in parallel over the cores.

    pathsync sweep scenarios/faults/delay.toml --param faults.delay[0].delay_s=0:0.2:0.05 \\
        --param faults.loss[0].p=0:0.8:0.2 --out runs/sweep [--workers N] [--duration T] [--seed N]

Each `--param NAME=START:STOP:STEP` names a field of the scenario file by a dotted path
(`speed.vb_hat`, `gains.k1`, `robots.r1.lambda`, `faults.delay[0].delay_s`) and gives the
values START, START + STEP, ... up to STOP inclusive, computed in decimal so that 0:0.3:0.1
is exactly 0, 0.1, 0.2, 0.3.  The grid is the Cartesian product of the params, the first
param varying slowest.  A param naming a fault entry one past the last (`faults.loss[0].p`
on a scenario without loss) creates it; an index further on is an error.

Every grid point is validated before anything runs, as a scenario file is.  The whole grid
runs on one simulator: the networked one (`sim.engine.netsim`) when the scenario has a [faults]
table or a param is under `faults.`, else the ideal one (`sim.engine.ideal`).  Every point uses the
same root seed (common random numbers), so points differ only by their parameters.  Only the
metrics of each run are kept; DIR gets sweep.csv, sweep.json and figures.
"""

from sim.sweep.grid import (Param, expand, grid_points, parse_param, parse_path, point_data, point_text, set_path,
                            validate, value_text)
from sim.sweep.run import Progress, SweepResult, prepare, run_point, run_sweep, sweep_csv

__all__ = ["Param", "Progress", "SweepResult", "expand", "grid_points", "parse_param", "parse_path", "point_data",
           "point_text", "prepare", "run_point", "run_sweep", "set_path", "sweep_csv", "validate", "value_text"]
