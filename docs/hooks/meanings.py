"""The one hand-written column of the scenario file reference: what each field means.

Keys are 'FILE:FIELD' (FILE 'scenario' or 'envelope'; FIELD as the reference names it, '' section for the
top level), 'FILE:SECTION.KEY' without a table's variant to cover all its variants, or 'FILE:*.KEY' for a
key that means the same in every table.  'FILE:[SECTION]' holds a note printed above a table.  A value
may also give 'type', 'unit' or 'default' where the reader's own (from its getters) would mislead: a
default computed from other fields, or a field whose absence the reader handles itself.
tests/test_docs_reference.py fails when a field has no meaning here, or a key here names no field.
"""

P = "robots.<id>.path"
S = "scenario:"
E = "envelope:"
WINDOW = "window [start_s, end_s) of simulated time"
PROB = {"type": "number in [0, 1]"}

MEANING: dict[str, dict[str, str]] = {
    # --- top level
    S + "name": {"meaning": "the scenario's name", "default": "the file's name without `.toml`"},
    S + "fleet": {"meaning": "the Zenoh key segment of the fleet (`pathsync/<fleet>/...`): 1-64 letters, digits, "
                             "`_` or `-`", "default": "`name`, if it is a valid key segment, else `\"fleet\"`"},
    S + "seed": {"meaning": "root seed of every random draw (fault fates, jitter); `--seed` overrides it"},
    S + "duration_s": {"meaning": "simulated length of the run; `--duration` overrides it"},
    S + "dt_s": {"meaning": "fixed step of the RK4 integration and of each robot's control loop"},
    S + "record_rate_hz": {"meaning": "rows per simulated second in `timeseries.csv`; 1/record_rate_hz must be a "
                                      "whole multiple of dt_s"},
    S + "allow_disconnected": {"meaning": "only then may the communication graph be disconnected"},
    S + "topology": {"type": "string or table", "meaning": "a topology file name (relative to this file), or the "
                                                           "`[topology]` table below"},
    S + "speed": {"meaning": "the speed profile of eq. (13)"},
    S + "gains": {"meaning": "the controller gains"},
    S + "helmsman": {"meaning": "the form of the look-ahead distance Δ", "default": "`delta = \"paper\"`"},
    S + "robot_defaults": {"type": "table", "default": "none", "meaning": "keys merged into every `[robots.<id>]` (its own keys win)"},
    S + "robots": {"meaning": "one `[robots.<id>]` table per robot of the topology (optional for a robot when "
                              "`robot_defaults.path` is given)", "default": "required unless `robot_defaults.path`"},
    S + "faults": {"type": "table", "default": "no faults", "meaning": "the fault plan ([faults and chaos](chaos.md)); a scenario with it "
                                               "runs in the networked simulator"},
    S + "comm": {"meaning": "when each robot sends its s", "default": "periodic"},
    S + "hosts": {"meaning": "which emulated host each robot runs on (`pathsync up --netns`)",
                  "default": "round-robin"},
    # --- topology
    S + "[topology]": {"meaning": "Either `robots` and `edges`, or `generate`."},
    S + "topology.robots": {"type": "array of robot ids", "default": "required (or `generate`)", "meaning": "the robots: ids of 1-64 letters, digits, "
                                                                     "`_` or `-`, each once"},
    S + "topology.edges": {"type": "array of [id, id]", "meaning": "undirected edges of the communication graph; "
                                                                   "no self-loop, none twice"},
    S + "topology.generate": {"meaning": "a generated graph instead of robots and edges",
                              "default": "instead of `robots`, `edges`"},
    S + "topology.generate.kind": {"meaning": "ring, path, star (centred on the first robot) or complete graph"},
    S + "topology.generate.n": {"meaning": "number of robots (at most 1 000 000; 1000 for complete)"},
    S + "topology.generate.prefix": {"meaning": "robot ids are prefix1 .. prefixN"},
    # --- speed, gains, helmsman
    S + "speed.vmin_mps": {"meaning": "lowest commanded speed; every robot's vd range must lie in [vmin, vmax]"},
    S + "speed.vmax_mps": {"meaning": "highest commanded speed; above vmin_mps"},
    S + "speed.va_hat": {"unit": "m/s per λ", "meaning": "v̂a of vd_i = λ_i (v̂a − v̂b tanh(L_i Γ)), eq. (13)"},
    S + "speed.vb_hat": {"unit": "m/s per λ", "meaning": "v̂b of eq. (13); 0 < v̂b < v̂a"},
    S + "gains.k0": {"meaning": "Δ = k0 |cc| + ε, eq. (4)"},
    S + "gains.epsilon": {"unit": "m", "meaning": "ε of eq. (4): the smallest look-ahead distance"},
    S + "gains.k1": {"meaning": "gain of eq. (6)"},
    S + "gains.k2": {"meaning": "gain of eq. (6)"},
    S + "gains.k3": {"meaning": "gain of eq. (8)"},
    S + "gains.k4": {"meaning": "gain of eq. (12)"},
    S + "helmsman.delta": {"meaning": "`paper`: Δ of eq. (4); `smooth`: Δ = k0 √(cc² + η²) + ε ([paths](paths.md))"},
    S + "helmsman.eta_per_m": {"meaning": "η of the smooth Δ; only with `delta = \"smooth\"`"},
    # --- robots
    S + "robots.<id>.lambda": {"meaning": "λ_i: γ_i = s_i / λ_i − φ_i; scales the robot's speed profile"},
    S + "robots.<id>.phi": {"meaning": "φ_i: the robot's offset in the formation"},
    S + "robots.<id>.path": {"meaning": "the path the robot follows: one of the kinds below"},
    S + "robots.<id>.initial": {"meaning": "initial state: Frenet errors (`x1`, `y1`, `psi1_rad`) or a pose "
                                           "(`x`, `y`, `psi_rad`), not both", "default": "the target's start"},
    S + "robots.<id>.initial.s0": {"unit": "m", "meaning": "the virtual target's initial path parameter"},
    S + "robots.<id>.initial.x1": {"unit": "m", "meaning": "along-path error from the target (Frenet frame)"},
    S + "robots.<id>.initial.y1": {"unit": "m", "meaning": "cross-path error from the target (Frenet frame)"},
    S + "robots.<id>.initial.psi1_rad": {"meaning": "heading error against the path's tangent (Frenet frame)"},
    S + "robots.<id>.initial.x": {"unit": "m", "meaning": "inertial position x (pose)"},
    S + "robots.<id>.initial.y": {"unit": "m", "meaning": "inertial position y (pose)"},
    S + "robots.<id>.initial.psi_rad": {"meaning": "inertial heading (pose)"},
    S + "robots.<id>.initial.v_mps": {"meaning": "initial forward speed"},
    S + "robots.<id>.initial.r_radps": {"meaning": "initial yaw rate"},
    # --- paths (every kind)
    S + P + ".kind": {"meaning": "the path kind"},
    S + P + ".origin": {"unit": "m", "meaning": "the path is moved by this, after `rotation_rad`"},
    S + P + ".rotation_rad": {"meaning": "the path is turned by this about the origin"},
    S + P + ".offset_m": {"meaning": "the lane this far to the left of the path (negative: right); every vd on it "
                                     "must stay in [vmin, vmax]"},
    S + P + ' kind = "circle".center': {"unit": "m", "meaning": "centre [x, y]"},
    S + P + ' kind = "circle".radius_m': {"meaning": "radius"},
    S + P + ".direction": {"meaning": "counter-clockwise or clockwise"},
    S + P + ' kind = "circle".start_angle_rad': {"meaning": "polar angle of the point where s = 0"},
    S + P + ' kind = "line".point': {"unit": "m", "meaning": "the point where s = 0"},
    S + P + ".heading_rad": {"meaning": "heading of the path at s = 0"},
    S + P + ' kind = "sine_curvature".start': {"unit": "m", "meaning": "the point where s = 0"},
    S + P + ' kind = "sine_curvature".period_m': {"meaning": "period of cc(s) = c0 + a sin(2πs / period)"},
    S + P + ' kind = "sine_curvature".amplitude_per_m': {"meaning": "a of cc(s)"},
    S + P + ' kind = "sine_curvature".c0_per_m': {"meaning": "c0 of cc(s)", "default": "give it or `lobes`"},
    S + P + ' kind = "sine_curvature".lobes': {"meaning": "instead of c0_per_m: c0 = 2π / (lobes · period_m), "
                                                          "the path closes after `lobes` periods",
                                               "default": "give it or `c0_per_m`"},
    S + P + ' kind = "waypoints".points': {"type": "array of [x, y]", "unit": "m",
                                           "meaning": "the route, 6 to 100 000 points; a degree-5 spline passes "
                                                      "through (or near) them", "default": "give it or `file`"},
    S + P + ' kind = "waypoints".file': {"meaning": "instead of points: a CSV file (relative to the scenario) with "
                                                    "columns `x_m`, `y_m`", "default": "give it or `points`"},
    S + P + ' kind = "waypoints".closed': {"meaning": "the route closes on itself (its last point may repeat the "
                                                      "first)"},
    S + P + ' kind = "waypoints".smoothing_m2': {"meaning": "0: through the points; > 0: near them, smoother"},
    S + P + ' kind = "racetrack".straight_m': {"meaning": "length of each straight"},
    S + P + ' kind = "racetrack".radius_m': {"meaning": "radius of the half-turns"},
    S + P + ' kind = "racetrack".transition_m': {"meaning": "length of each curvature transition (C²), "
                                                            "shorter than π · radius_m"},
    S + P + ' kind = "lemniscate".half_width_m': {"meaning": "a of the figure-eight x = a sin u, y = (a/2) sin 2u"},
    # --- plants (sim/scenario/plant.py)
    S + "plant": {"type": "table", "default": "the model plant", "meaning": "every robot's plant: the keys of "
                  "`[robots.<id>.plant]`, which overrides it field by field"},
    S + "robots.<id>.plant": {"meaning": "the plant this robot's controller drives", "default": "`[plant]`, else "
                              "the model"},
    S + "[robots.<id>.plant]": {"meaning": "A field that does not apply to the kind (or interface) is an error."},
    S + "robots.<id>.plant.kind": {"meaning": "`model`: the paper's robot (2), integrated jointly with its "
                                   "controller; `sampled`: stepped apart from it under a held command; `mujoco`: "
                                   "a differential-drive robot in MuJoCo, wheels on the ground; `ros2`: a ROS 2 "
                                   "robot driven through its cmd_vel and odom on rmw_zenoh's wire "
                                   "(docs/ros2-robots.md), its `standin`'s plant in the simulators"},
    S + "robots.<id>.plant.interface": {"meaning": "`force`: the command is F and N (the laws' accelerations "
                                        "times the controller's belief of mass and inertia); `velocity`: the "
                                        "unicycle command (vd, r_d), as a cmd_vel"},
    S + "robots.<id>.plant.mass_kg": {"meaning": "the plant's true mass"},
    S + "robots.<id>.plant.yaw_inertia_kgm2": {"meaning": "the plant's true yaw inertia"},
    S + "robots.<id>.plant.belief": {"meaning": "what the controller believes of mass and inertia",
                                     "default": "the truth"},
    S + "robots.<id>.plant.sensing": {"meaning": "what the controller measures of the true state",
                                      "default": "the truth, at once"},
    S + "robots.<id>.plant.force_limit_N": {"meaning": "force interface: saturation of the chassis force"},
    S + "robots.<id>.plant.yaw_torque_limit_Nm": {"meaning": "force interface: saturation of the yaw torque"},
    S + "robots.<id>.plant.substep_s": {"meaning": "the plant's own integration sub-step; divides dt_s",
                                        "default": "dt_s / 4"},
    S + "robots.<id>.plant.speed_lag_s": {"meaning": "velocity interface: time constant of the speed loop"},
    S + "robots.<id>.plant.yaw_rate_lag_s": {"meaning": "velocity interface: time constant of the yaw-rate loop"},
    S + "robots.<id>.plant.accel_limit_mps2": {"meaning": "velocity interface: acceleration limit"},
    S + "robots.<id>.plant.yaw_accel_limit_radps2": {"meaning": "velocity interface: yaw acceleration limit"},
    S + "robots.<id>.plant.wheel_radius_m": {"meaning": "wheel radius"},
    S + "robots.<id>.plant.track_width_m": {"meaning": "distance between the wheels"},
    S + "robots.<id>.plant.friction": {"unit": "", "meaning": "friction coefficient of the wheels on the ground"},
    S + "robots.<id>.plant.wheel_torque_limit_Nm": {"meaning": "saturation of each wheel's torque"},
    S + "robots.<id>.plant.timestep_s": {"meaning": "MuJoCo's time step; divides dt_s"},
    S + "robots.<id>.plant.wheel_kv": {"unit": "", "meaning": "velocity gain of the wheel actuators"},
    S + "robots.<id>.plant.belief.mass_kg": {"meaning": "the mass the controller believes"},
    S + "robots.<id>.plant.belief.yaw_inertia_kgm2": {"meaning": "the yaw inertia the controller believes"},
    S + "robots.<id>.plant.sensing.pose_noise_m": {"meaning": "standard deviation of the noise on X and Y each"},
    S + "robots.<id>.plant.sensing.heading_noise_rad": {"meaning": "standard deviation of the heading noise"},
    S + "robots.<id>.plant.sensing.speed_noise_mps": {"meaning": "standard deviation of the speed noise"},
    S + "robots.<id>.plant.sensing.yaw_rate_noise_radps": {"meaning": "standard deviation of the yaw-rate noise"},
    S + "robots.<id>.plant.ros_namespace": {"meaning": "ros2: the robot's ROS namespace, its topics "
                                            "/<ns>/odom and /<ns>/cmd_vel", "default": "the robot's id"},
    S + "robots.<id>.plant.odom_topic": {"meaning": "ros2: the robot's odometry (nav_msgs/msg/Odometry), in its "
                                         "namespace", "default": "`odom`"},
    S + "robots.<id>.plant.cmd_vel_topic": {"meaning": "ros2: the robot's velocity command "
                                            "(geometry_msgs/msg/Twist), in its namespace", "default": "`cmd_vel`"},
    S + "robots.<id>.plant.cmd_vel_type": {"meaning": "ros2: what cmd_vel carries: `geometry_msgs/msg/Twist`, or "
                                           "`geometry_msgs/msg/TwistStamped` (stamped, frame `base_link`: Jazzy's "
                                           "TurtleBot 4)", "default": "`geometry_msgs/msg/Twist`"},
    S + "robots.<id>.plant.wire": {"meaning": "ros2: `rmw_zenoh` (its keys, tokens and attachments), or `bridge`: a "
                                   "DDS robot behind zenoh-bridge-ros2dds (plain keys `<ns>/odom`, CDR, no "
                                   "attachment)", "default": "`rmw_zenoh`"},
    S + "robots.<id>.plant.bridge_namespace": {"meaning": "ros2, wire `bridge`: the bridge's `namespace`, the first "
                                               "chunks of its keys (`<bridge ns>/<ns>/odom`)", "default": "none"},
    S + "robots.<id>.plant.odom_origin": {"meaning": "ros2: `scenario`: odom's poses are in the scenario's frame; "
                                          "`start`: the robot's odom frame starts where it stands at its first "
                                          "odom, which is its initial pose in the scenario (a real robot's odom "
                                          "starts where it booted)", "default": "`scenario`"},
    S + "robots.<id>.plant.stale_s": {"meaning": "ros2: no new odom for this long (simulated time) is an "
                                      "`odom_stale` fault: zero twist, no s sent", "default": "0.5"},
    S + "robots.<id>.plant.standin": {"meaning": "ros2: what stands in for the robot in the simulators and in "
                                      "`pathsync ros2-robot`: `sampled` (velocity) or `mujoco`",
                                      "default": "`sampled`"},
    S + "robots.<id>.plant.start_standin": {"meaning": "ros2: `pathsync up` starts a stand-in robot for it "
                                            "(false: a real robot answers)", "default": "true"},
    S + "robots.<id>.plant.odom_rate_hz": {"unit": "Hz", "meaning": "ros2: the stand-in's odom per simulated "
                                           "second", "default": "one per control step (1 / dt_s)"},
    S + "robots.<id>.plant.sensing.delay_s": {"meaning": "the measurement is the true state this long ago; a whole "
                                              "number of dt_s"},
    # --- comm
    S + "comm.rate_hz": {"unit": "Hz", "default": "every control step (1 / dt_s)",
                         "meaning": "periodic: s messages per simulated second, in every engine and the fleet; "
                                    "1 / rate_hz a whole multiple of dt_s"},
    S + "comm.mode": {"meaning": "`periodic`: every control step; `event`: when |s − ŝ| exceeds `threshold`"},
    S + "comm.threshold": {"unit": "m", "meaning": "event mode: send when the neighbours' prediction ŝ is off "
                                                   "by more than this"},
    S + "comm.min_interval_s": {"meaning": "event mode: no two sends closer than this"},
    S + "comm.max_interval_s": {"meaning": "event mode: a heartbeat at least this often; below "
                                           "`faults.agent.stale_timeout_s` when failure detection is on"},
    # --- ros2
    S + "ros2": {"meaning": "each robot process also a ROS 2 node (docs/ros2.md)", "default": "off"},
    S + "ros2.enabled": {"meaning": "every robot a ROS 2 node for every run (`pathsync up --ros2` for one run); "
                                    "each robot id must then be a ROS 2 name token"},
    S + "ros2.mode": {"meaning": "`rmw_zenoh`: rmw_zenoh's keys, liveliness tokens and attachments; `bridge`: "
                                 "zenoh-bridge-ros2dds' plain keys, for DDS robots behind that bridge"},
    S + "ros2.domain_id": {"unit": "", "meaning": "ROS_DOMAIN_ID: the first chunk of every data key and token"},
    S + "ros2.rate_hz": {"unit": "Hz", "meaning": "odom, cmd_vel, gamma and s messages per simulated second; "
                                                  "1 / rate_hz a whole multiple of dt_s"},
    S + "ros2.path_period_s": {"meaning": "the path again every this many simulated seconds, and at the start"},
    S + "ros2.namespace": {"meaning": "`robot`: /<robot>/odom ...; `fleet`: /<fleet>/<robot>/odom ... (the fleet "
                                      "name then a ROS 2 name token)"},
    S + "ros2.distribution": {"meaning": "the rosbags type store the message types and RIHS01 hashes come from "
                                         "(the four types hash alike in humble, jazzy and kilted)"},
    S + "hosts.h<N>": {"default": "—", "meaning": "the robots on host N (h1, h2, ... without gaps); every robot on exactly one"},
    # --- faults
    S + "[faults]": {"meaning": "Every sub-table is optional; each fault kind is an array of tables "
                                "(`[[faults.loss]]`). A message's fate is a pure function of the seed, the directed "
                                "link, its seq and the fault kind."},
    S + "faults.agent": {"meaning": "failure handling in every robot", "default": "the defaults below"},
    S + "faults.agent.detect_failures": {"meaning": "the staleness timeout and liveliness decide who is alive"},
    S + "faults.agent.stale_timeout_s": {"meaning": "a neighbour silent this long leaves the Laplacian row"},
    S + "faults.agent.compensate_delay": {"meaning": "predict each neighbour's s forward from its timestamp at v̂a"},
    S + "faults.agent.liveliness": {"meaning": "crashes and restarts are announced at once (Zenoh liveliness); "
                                               "false: only the staleness timeout finds a dead neighbour"},
    S + "faults.delay": {"type": "array of tables", "meaning": "netem's delay TIME JITTER distribution"},
    S + "faults.loss": {"type": "array of tables", "meaning": "Bernoulli loss"},
    S + "faults.gilbert_elliott": {"type": "array of tables", "meaning": "bursts of loss: netem's gemodel p r 1-h 1-k"},
    S + "faults.duplicate": {"type": "array of tables", "meaning": "messages delivered twice"},
    S + "faults.reorder": {"type": "array of tables", "meaning": "messages held back so later ones overtake them"},
    S + "faults.cut": {"type": "array of tables", "meaning": "links that carry nothing during the window"},
    S + "faults.partition": {"type": "array of tables", "meaning": "a cut of every link between groups (Jepsen's "
                                                                   "grudge)"},
    S + "faults.switching": {"type": "array of tables", "meaning": "switching topology: edges on and off over time"},
    S + "faults.net": {"default": "none", "meaning": "kernel-level faults between emulated hosts (`pathsync up "
                                                     "--netns` only)"},
    S + "faults.crash": {"type": "array of tables", "meaning": "crash-stop of a robot"},
    S + "faults.restart": {"type": "array of tables", "meaning": "restart of a crashed robot"},
    S + "faults.router": {"type": "array of tables", "meaning": "the fleet's Zenoh router killed (SIGKILL) and "
                                                               "restarted on the same endpoint; in the simulators "
                                                               "every link is cut for the outage"},
    S + "faults.router[].at_s": {"meaning": "simulated time the router is killed"},
    S + "faults.router[].down_s": {"meaning": "how long it stays down before the launcher starts it again",
                                   "default": "required unless `restart = false`"},
    S + "faults.router[].restart": {"meaning": "false: the router stays down to the end of the run"},
    S + "faults.recorder": {"type": "array of tables", "meaning": "the fleet's recorder killed (SIGKILL) and "
                                                                 "restarted; the run directory names the interval "
                                                                 "missing; nothing to do in the simulators"},
    S + "faults.recorder[].at_s": {"meaning": "simulated time the recorder is killed"},
    S + "faults.recorder[].down_s": {"meaning": "how long it stays down before the launcher starts it again",
                                     "default": "required unless `restart = false`"},
    S + "faults.recorder[].restart": {"meaning": "false: the recorder stays down to the end of the run"},
    S + "faults.clock": {"type": "array of tables",
                         "meaning": "a robot's wall clock off, one entry per robot: it reads t + offset_s + "
                                    "drift_ppm 1e-6 (t - start_s) from start_s on; its stamps and its judgment of "
                                    "received stamps read it, its tick and timeouts do not"},
    S + "faults.clock[].robot": {"meaning": "the robot whose clock is off"},
    S + "faults.clock[].offset_s": {"meaning": "the clock's step at start_s (positive: ahead), within +-3600 s"},
    S + "faults.clock[].drift_ppm": {"meaning": "its rate error from start_s on, parts per million, within +-1e5"},
    S + "faults.clock[].start_s": {"meaning": "true time the clock goes off (right before)"},
    S + "faults.pause": {"type": "array of tables", "meaning": "a robot stopped for a window, then resumed"},
    S + "*.start_s": {"meaning": "start of the " + WINDOW},
    S + "*.end_s": {"meaning": "end of the " + WINDOW},
    S + "faults.pause[].end_s": {"meaning": "end of the pause"},
    S + "faults.pause[].start_s": {"meaning": "start of the pause"},
    S + "*.link": {"type": "string", "meaning": "one link, `\"A->B\"` (directed) or `\"A<->B\"` (both ways)",
                   "default": "all links (or `links`)"},
    S + "*.links": {"type": "string or array", "meaning": "`\"all\"`, one link or a list of links "
                                                           "(`\"A->B\"`, `\"A<->B\"`); not with `link`",
                    "default": "`\"all\"` (or `link`)"},
    S + "faults.cut[].links": {"type": "string or array", "meaning": "the links cut: one, a list, or `\"all\"`",
                               "default": "required (or `link`)"},
    S + "faults.cut[].link": {"type": "string", "meaning": "one link cut", "default": "required (or `links`)"},
    S + "faults.delay[].delay_s": {"meaning": "constant part of the delay"},
    S + "faults.delay[].jitter_s": {"meaning": "spread of the random part (0: none)"},
    S + "faults.delay[].distribution": {"meaning": "uniform: +U(−jitter, jitter); normal: +N(0, jitter²); "
                                                   "exponential: +Exp(mean jitter); the total is clipped at 0",
                                        "default": "`\"uniform\"` with jitter_s, else `\"none\"`"},
    S + "faults.loss[].p": {**PROB, "meaning": "each message lost with this probability"},
    S + "faults.gilbert_elliott[].p": {**PROB, "meaning": "P(good → bad) per message"},
    S + "faults.gilbert_elliott[].r": {**PROB, "meaning": "P(bad → good) per message", "default": "1 − p"},
    S + "faults.gilbert_elliott[].1-h": {**PROB, "meaning": "loss probability in the bad state"},
    S + "faults.gilbert_elliott[].1-k": {**PROB, "meaning": "loss probability in the good state"},
    S + "faults.duplicate[].p": {**PROB, "meaning": "each message delivered twice with this probability (the copy "
                                                    "draws its own delay; the receiver drops it as a replay)"},
    S + "faults.reorder[].p": {**PROB, "meaning": "each message held back with this probability"},
    S + "faults.reorder[].hold_s": {"meaning": "how much longer a held-back message takes"},
    S + "faults.partition[].shape": {"meaning": "halves: robots in topology order split at N // 2; isolate: "
                                                "`robot` hears and is heard by no one; bridge: halves with `bridge` "
                                                "linked to both; groups: `groups`, a robot in no group isolated"},
    S + "faults.partition[].robot": {"meaning": "the robot isolated", "default": "required with `isolate`"},
    S + "faults.partition[].bridge": {"meaning": "the robot linked to both halves",
                                      "default": "the first of the second half"},
    S + "faults.partition[].groups": {"type": "array of arrays of robot ids", "meaning": "the groups",
                                      "default": "required with `groups`"},
    S + "faults.switching[].period_s": {"meaning": "periodic switching: an edge is on when "
                                                   "(t − phase_s) mod period_s < on_s",
                                        "default": "none: each edge lists its `on` intervals"},
    S + "faults.switching[].on_s": {"meaning": "periodic switching: how long each edge is on per period, "
                                               "at most period_s", "default": "with `period_s`"},
    S + "faults.switching[].edges": {"type": "array of tables", "meaning": "the switched edges, at least one; "
                                                                          "each is cut whenever it is off"},
    S + "faults.switching[].edges[].phase_s": {"meaning": "periodic switching: this edge's phase"},
    S + "faults.switching[].edges[].on": {"type": "array of [start_s, end_s]", "unit": "s",
                                          "meaning": "listed switching: the intervals this edge is on",
                                          "default": "required without `period_s`"},
    S + "faults.switching[].edges[].link": {"type": "string", "meaning": "the edge, `\"A<->B\"` or `\"A->B\"`",
                                            "default": "required (or `links`)"},
    S + "faults.switching[].edges[].links": {"type": "string or array", "meaning": "several edges switched alike",
                                             "default": "required (or `link`)"},
    S + "*.robot": {"meaning": "the robot"},
    S + "faults.crash[].at_s": {"meaning": "simulated time of the crash"},
    S + "faults.restart[].at_s": {"meaning": "simulated time of the restart (the robot must be crashed then)"},
    S + "faults.restart[].state": {"meaning": "fresh: from its initial state; resume: from its state when it "
                                              "crashed"},
    S + "[faults.net[]]": {"meaning": "Kernel-level faults between emulated hosts, as nftables rules: only "
                                      "`pathsync up --netns` reads them (the simulators and the agents ignore them)."},
    S + "faults.net[].kind": {"type": '`"loss"` \\| `"partition"` \\| `"link_down"`', "meaning": "the fault"},
    S + 'faults.net[] kind = "loss".p': {**PROB, "meaning": "an nftables random drop per direction"},
    S + 'faults.net[] kind = "loss".from': {"type": "host number", "meaning": "the sending host",
                                            "default": "every host"},
    S + 'faults.net[] kind = "loss".to': {"type": "host number", "meaning": "the receiving host",
                                          "default": "every host"},
    S + 'faults.net[] kind = "partition".groups': {"type": "array of arrays of host numbers",
                                                   "meaning": "everything between the groups is dropped, both ways"},
    S + 'faults.net[] kind = "link_down".host': {"type": "host number", "meaning": "the host whose veth goes down"},
    # --- the chaos envelope
    E + "kinds": {"type": "array of fault kinds", "meaning": "the kinds a seed may draw (restart comes under crash); `clock` is an opt-in kind, not in the default"},
    E + "heal_s": {"meaning": "every fault window has ended, every crashed robot restarted (or down for good) and "
                              "every pause ended by then"},
    E + "settle_s": {"meaning": "liveness: within this after the heal, spread and speeds settled"},
    E + "hold_s": {"meaning": "... and still so until the run's end, heal_s + settle_s + hold_s"},
    E + "max_link_faults": {"meaning": "link-fault entries per seed, at most (at least one fault per seed)"},
    E + "max_crashed": {"meaning": "robots crashed at once, at most"},
    E + "max_paused": {"meaning": "robots paused at once, at most"},
    E + "min_window_s": {"meaning": "a fault window lasts at least this; at most heal_s"},
    E + "agent": {"meaning": "the `[faults.agent]` table of every drawn schedule"},
    E + "agent.detect_failures": {"meaning": "as `faults.agent.detect_failures`"},
    E + "agent.stale_timeout_s": {"meaning": "as `faults.agent.stale_timeout_s`"},
    E + "agent.compensate_delay": {"meaning": "as `faults.agent.compensate_delay`", "default": "the scenario's"},
    E + "agent.liveliness": {"meaning": "as `faults.agent.liveliness`", "default": "the scenario's"},
    E + "loss": {"meaning": "ranges of `[[faults.loss]]`"},
    E + "gilbert_elliott": {"meaning": "ranges of `[[faults.gilbert_elliott]]`"},
    E + "delay": {"meaning": "ranges of `[[faults.delay]]`"},
    E + "duplicate": {"meaning": "ranges of `[[faults.duplicate]]`"},
    E + "reorder": {"meaning": "ranges of `[[faults.reorder]]`"},
    E + "switching": {"meaning": "ranges of `[[faults.switching]]`"},
    E + "clock": {"meaning": "signed ranges of `[[faults.clock]]`, drawn only when `kinds` names \"clock\" (each "
                             "robot skewed with probability 1/2, at least one), from the seed's own stream"},
    E + "clock.offset_s": {"meaning": "the clock's step, s (signed range)"},
    E + "clock.drift_ppm": {"meaning": "its rate error, ppm (signed range)"},
    E + "clock.step_p": {"meaning": "the probability that the clock goes off at a time drawn before heal_s, "
                                    "not from t = 0"},
    E + "pause": {"meaning": "ranges of `[[faults.pause]]`"},
    E + "router": {"meaning": "`[[faults.router]]` outages, drawn from the seed's own stream (every other kind's "
                              "draws unchanged); always restarted, over by heal_s; in the simulators every link cut"},
    E + "router.p": {"meaning": "the probability that a seed has one router outage"},
    E + "router.down_s": {"meaning": "how long the router stays down, s"},
    E + "crash": {"meaning": "crashes and the restarts after them"},
    E + "checks": {"meaning": "what the checkers demand"},
    E + "*.p": {"meaning": "range of the fault's probability p"},
    E + "gilbert_elliott.r": {"meaning": "range of P(bad → good)"},
    E + "delay.delay_s": {"meaning": "range of the constant delay (the uncompensated law fails near 4 s)"},
    E + "delay.jitter_s": {"meaning": "range of the jitter"},
    E + "reorder.hold_s": {"meaning": "range of the hold-back"},
    E + "switching.period_s": {"meaning": "range of the switching period"},
    E + "switching.on_fraction": {"unit": "", "meaning": "range of on_s / period_s"},
    E + "crash.down_s": {"meaning": "range of the time from a crash to its restart"},
    E + "pause.pause_s": {"meaning": "range of a pause's length"},
    E + "crash.restart_p": {**PROB, "meaning": "the probability that a crash is followed by a restart"},
    E + "crash.states": {"type": "array of `\"fresh\"`, `\"resume\"`", "meaning": "the restart states drawn from"},
    E + "crash.fresh_by_s": {"meaning": "a fresh restart (s back to s0) comes by then: the law's catch-up is "
                                        "bounded"},
    E + "checks.transient_s": {"meaning": "path errors are judged from this long after each (re)start"},
    E + "checks.path_error_m": {"meaning": "|x1|, |y1| at most this after the transient"},
    E + "checks.spread": {"unit": "", "meaning": "liveness: max γ − min γ of the live robots below this"},
    E + "checks.speed_tolerance": {"unit": "", "meaning": "liveness: every live speed within this fraction of "
                                                          "nominal"},
    E + "checks.record_every_step_max_robots": {"meaning": "fleets this small are recorded (and judged) at every "
                                                           "control step"},
    E + "checks.watch_every": {"meaning": "every K-th seed also runs on the RobotNode engine (sequence and "
                                          "neighbour checks)"},
}
