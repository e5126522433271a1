"""A robot's plant, separate from its controller: what the robot is, as the controller is not told.

The paper's robot is the model (2) with m = I = 1, integrated jointly with its controller in one RK4
step (`kind = "model"`, the default: every engine's original path, bit for bit).  Any other plant is
stepped apart from the controller (agent.sampled): at each control tick the controller reads a
*measurement* (agent.sensing: the true state, delayed and noisy), computes its command once, and the
plant holds that command for the whole step (zero-order hold) and integrates its own physics:

- `sampled` (agent.plantode): the same equations (2) with their own sub-step and the plant's true
  mass and inertia; or, with `interface = "velocity"`, a robot whose low-level loop tracks a
  commanded (v, r) with a first-order lag and acceleration limits;
- `mujoco` (agent.mujocoplant): a differential-drive robot in MuJoCo, wheels on the ground;
- `ros2` (agent.ros2plant): a ROS 2 robot outside this process, driven through its `cmd_vel` and
  measured through its `odom` on rmw_zenoh's wire; the simulators, and the stand-in robot
  (`pathsync ros2-robot`, agent.ros2robot), step `standin` (sampled or mujoco) in its place.

The command is the force interface (F in N, N in N m: the laws' accelerations times the controller's
*belief* of mass and yaw inertia) or the velocity interface (the unicycle command (vd, r_d) of the
kinematic law (6), as a cmd_vel would be).  A plant takes the held command for one control step and
returns its true state (X, Y, psi, v, r); the true state goes to the record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

PLANT_KINDS = ("model", "sampled", "mujoco", "ros2")
STANDIN_KINDS = ("sampled", "mujoco")  # what stands in for a ros2 robot (its `standin`)
INTERFACES = ("force", "velocity")
ROS2_WIRES = ("rmw_zenoh", "bridge")  # a ros2 robot's wire: rmw_zenoh's, or zenoh-bridge-ros2dds' plain keys
CMD_VEL_TYPES = ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped")  # TwistStamped: Jazzy's TurtleBot 4
ODOM_ORIGINS = ("scenario", "start")  # odom's frame: the scenario's, or the robot's pose at its first odom
INF = math.inf


@dataclass(frozen=True)
class Sensing:
    """What the controller measures of the true state: Gaussian noise (standard deviations) on each
    channel, drawn from the root seed with the fault model's counter-based fates, and a delay."""

    pose_noise_m: float = 0.0  # on X and Y each
    heading_noise_rad: float = 0.0
    speed_noise_mps: float = 0.0
    yaw_rate_noise_radps: float = 0.0
    delay_s: float = 0.0  # the measurement is the true state this long ago (a whole number of control steps)

    @property
    def noisy(self) -> bool:
        return any(x > 0.0 for x in (self.pose_noise_m, self.heading_noise_rad, self.speed_noise_mps,
                                      self.yaw_rate_noise_radps))


@dataclass(frozen=True)
class PlantSpec:
    """One robot's plant, as its scenario table gives it ([plant], [robots.<id>.plant]).  Units last."""

    kind: str = "model"
    interface: str = "force"
    # the plant's truth
    mass_kg: float = 1.0
    yaw_inertia_kgm2: float = 1.0
    # the controller's belief (None: the truth): F and N of the laws become mass_belief * F, inertia_belief * N
    mass_belief_kg: float | None = None
    yaw_inertia_belief_kgm2: float | None = None
    # sampled, force interface: actuator saturation of the chassis force and yaw torque
    force_limit_N: float = INF
    yaw_torque_limit_Nm: float = INF
    # sampled: the plant's own integration sub-step (None: dt_s / SAMPLED_SUBSTEPS)
    substep_s: float | None = None
    # velocity interface (sampled): the low-level loop's time constants and acceleration limits
    speed_lag_s: float = 0.05
    yaw_rate_lag_s: float = 0.05
    accel_limit_mps2: float = INF
    yaw_accel_limit_radps2: float = INF
    # mujoco
    wheel_radius_m: float = 0.1
    track_width_m: float = 0.5
    friction: float = 1.0
    wheel_torque_limit_Nm: float = 0.3  # per wheel motor: 3 N at a 0.1 m wheel, below what friction 1 grips for 1 kg
    timestep_s: float = 0.002
    wheel_kv: float = 0.5  # the velocity servos' gain, N m s/rad (agent.mujocoplant: 0.5, not a stiffer 5)
    wheel_accel_limit_mps2: float = 5.0  # velocity interface: each wheel's rim-speed target ramps at most this fast
    # ros2 (agent.ros2plant): the robot's ROS names and how it is judged
    ros_namespace: str = ""  # "" : the robot's id (topics /<ns>/odom, /<ns>/cmd_vel)
    odom_topic: str = "odom"
    cmd_vel_topic: str = "cmd_vel"
    cmd_vel_type: str = "geometry_msgs/msg/Twist"  # or geometry_msgs/msg/TwistStamped (stamped, frame base_link)
    wire: str = "rmw_zenoh"  # or "bridge": a DDS robot behind zenoh-bridge-ros2dds (plain keys, no attachment)
    bridge_namespace: str = ""  # wire "bridge": the bridge's `namespace`, the first chunks of every key
    odom_origin: str = "scenario"  # "start": odom's frame starts where the robot stands at its first odom
    stale_s: float = 0.5  # simulated seconds without a new odom: the robot is silent (an odom_stale fault)
    standin: str = "sampled"  # what stands in for the robot in the simulators and `pathsync ros2-robot`
    start_standin: bool = True  # `pathsync up` starts a stand-in for it (false: a real robot is there)
    odom_rate_hz: float | None = None  # the stand-in's odom rate (None: one a control step, 1 / dt_s)
    sensing: Sensing = field(default_factory=Sensing)

    @property
    def separate(self) -> bool:
        """Whether the plant is stepped apart from the controller (every kind but `model`)."""
        return self.kind != "model"

    def standin_spec(self) -> "PlantSpec":
        """What stands in for a ros2 robot: this spec as its `standin` kind (the simulators' plant and the
        stand-in robot's); any other kind is its own."""
        if self.kind != "ros2":
            return self
        from dataclasses import replace

        return replace(self, kind=self.standin)

    def namespace(self, robot: str) -> str:
        """The robot's ROS namespace, without slashes: ros_namespace, else its id."""
        return (self.ros_namespace or robot).strip("/")

    @property
    def mass_belief(self) -> float:
        return self.mass_kg if self.mass_belief_kg is None else self.mass_belief_kg

    @property
    def inertia_belief(self) -> float:
        return self.yaw_inertia_kgm2 if self.yaw_inertia_belief_kgm2 is None else self.yaw_inertia_belief_kgm2


MODEL = PlantSpec()
SAMPLED_SUBSTEPS = 4  # a sampled plant's default RK4 sub-steps per control step (its error is far below the hold's)


class Plant(Protocol):
    """One robot's physics.  `state()` is the true (X, Y, psi, v, r); `step` holds the command
    (force: F_N, N_Nm; velocity: v_mps, r_radps) for dt_s and returns the true state after it."""

    interface: str

    def state(self) -> tuple[float, float, float, float, float]: ...

    def step(self, u1: float, u2: float, dt_s: float) -> tuple[float, float, float, float, float]: ...

    @property
    def saturated_steps(self) -> int: ...


class PlantDiverged(RuntimeError):
    """A plant's physics could not go on (MuJoCo's accelerations blew up): the robot is lost at t_s."""

    def __init__(self, robot: str, t_s: float, why: str) -> None:
        self.robot, self.t_s, self.why = robot, t_s, why
        super().__init__(f"{robot}: its plant diverged at t = {t_s:g} s ({why})")
