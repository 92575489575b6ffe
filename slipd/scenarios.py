"""Named simulation scenarios: plant, floor, sensors, reference and the
controller set-up each one runs with.

`paper` reproduces section 4 of Wang et al. (2019); `floor-a/b/c` are the
paper's experiment groups A (normal), B (damp) and C (icy) on the traction
plant, a 1 m/s straight line with acceleration limits the floor can deliver;
`ice-patch` crosses an icy strip at x in [2, 3] m on an otherwise dry floor.
The model-error scenarios run the dry floor with a plant that
differs from what the controller is told: `radius-error` (true wheel radii
3 % below the configured ones, the same as a steady 3 % slip), `payload`
(mass and yaw inertia +30 %), and `dry-trapezoid` (no jerk limit, 3 m/s^2).
`ice-tail` and `ice-tail-curve` meet ice while cruising, where only
the stop at the goal needs the grip: the last 2 m of a 5 m line, and the
second half of a half circle.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from slipd import trajectory
from slipd.gains import gains_from_dict
from slipd.rbf import InputScale, RbfLayout, grid_layout
from slipd_core import (
    SURFACES,
    Floor,
    Gains,
    PaperPlant,
    PaperPlantParams,
    Plant,
    RobotParams,
    SensorParams,
    TractionPlant,
    TractionPlantParams,
)

CONTROL_DT_S = 1e-3
# 2 levels over (nu_c, dnu_c) = 16 nodes: within 12 % of the 3-level (81-node)
# grid's RMS position error on every floor at a fifth of the cost.
DEFAULT_RBF_LEVELS = 2
CONTROLLERS = ("nn", "pd", "nn-norobust", "ct", "nn-residual")

# Reflected rotor + gear + wheel inertia of the traction plant (not in the
# paper): 1e-4 kg m^2 rotor behind 20:1 is 0.04, plus 0.01 for the wheel.
WHEEL_INERTIA_KG_M2 = 0.05


@dataclass
class Scenario:
    name: str
    description: str
    make_plant: Callable[[], Plant]
    mode: str                      # "pose" (N, 7) or "wheel" (N, 4) reference
    reference: np.ndarray
    robot: RobotParams             # what the controller is told about the robot
    gains: Gains
    layout: RbfLayout
    sensors: SensorParams
    dt_s: float = CONTROL_DT_S
    goal_xy_m: tuple[float, float] | None = None
    path_heading_rad: float = 0.0
    extra: dict[str, float] = field(default_factory=dict)
    # The planned trajectory behind a pose reference (the governor re-times it).
    trajectory: trajectory.Trajectory | None = None
    # `slipd sim --governor auto` turns the reference governor on for this one.
    governor_default: bool = False

    @property
    def duration_s(self) -> float:
        return self.reference.shape[0] * self.dt_s


def paper_robot(wheel_inertia_kg_m2: float = 0.0) -> RobotParams:
    r = RobotParams()  # paper Table 1
    r.wheel_inertia_kg_m2 = wheel_inertia_kg_m2
    return r


def _paper() -> Scenario:
    t = np.arange(int(round(50.0 / CONTROL_DT_S))) * CONTROL_DT_S
    nu_c, dnu_c = trajectory.paper_wheel_reference(t)
    ref = np.hstack([nu_c, dnu_c])

    def make_plant() -> Plant:
        p = PaperPlantParams()
        p.robot = paper_robot()
        return PaperPlant(p)

    # Kv = diag(50, 50) is the paper's; it gives no other gains. Torques here
    # are tenths of N m, so the robust gain is sized to the 0.014 N m bound on
    # friction + disturbance (r * (0.02 + 0.2) / (1 - s)).
    gains = gains_from_dict(
        {"kv": 50, "lambda": 5, "ks": 0.02, "phi": 0.002, "adapt_gain": 400,
         "kappa": 0.001, "w_max": 50, "tau_max": 20}
    )
    scale = InputScale(path_error_m=0.01, speed_error_mps=0.01, speed_mps=0.1, accel_mps2=0.1)
    sensors = SensorParams()
    sensors.encoder_counts_per_rev = 0.0  # the paper simulates ideal measurements
    return Scenario(
        name="paper",
        description="paper section 4: nu_c = (0.1 sin t, 0.1 sin t), slip 0.2 sin(v), 50 s",
        make_plant=make_plant,
        mode="wheel",
        reference=ref,
        robot=paper_robot(),
        gains=gains,
        layout=grid_layout(scale, levels=DEFAULT_RBF_LEVELS),
        sensors=sensors,
    )


def virtual_robot_sensor_params() -> SensorParams:
    """Sensor models of the virtual robot (hil.robot.VirtualRobot's default;
    as the traction scenarios' but without position noise or seed): 8192 CPR
    encoder behind 20:1 (163840 counts per wheel rev), 2 ms speed filter, IMU
    yaw noise 0.001 rad, yaw-rate noise 0.005 rad/s, no bias."""
    s = SensorParams()
    s.encoder_counts_per_rev = 8192 * 20
    s.speed_filter_tau_s = 0.002
    s.imu_yaw_noise_rad = 0.001
    s.imu_yaw_bias_rad = 0.0
    s.imu_rate_noise_radps = 0.005
    s.imu_rate_bias_radps = 0.0
    s.delay_steps = 0
    return s


def _traction_sensors(seed: int) -> SensorParams:
    s = SensorParams()
    s.encoder_counts_per_rev = 8192 * 20  # 8192 CPR encoder behind a 20:1 gear
    s.speed_filter_tau_s = 0.002
    s.imu_yaw_noise_rad = 0.001
    s.imu_rate_noise_radps = 0.005
    s.position_noise_m = 0.001
    s.seed = seed
    return s


def _traction(
    name: str,
    description: str,
    floor: Floor,
    length_m: float,
    limits: trajectory.MotionLimits,
    seed: int,
    tail_s: float = 2.0,
    governor_default: bool = False,
    plant_robot: RobotParams | None = None,
    traj: trajectory.Trajectory | None = None,
) -> Scenario:
    """A traction-plant scenario on ``floor``: a ``length_m`` line along +x
    under ``limits``, or ``traj`` when given (its goal is its path's end);
    ``plant_robot`` (default: the nominal robot the controller is told
    about) is the robot the plant really is."""
    if traj is None:
        traj = trajectory.line(length_m, limits)
    gx, gy, _, _, _ = traj.path.evaluate(traj.path.length_m)
    ref = traj.sample_grid(CONTROL_DT_S, traj.duration_s + tail_s)

    def make_plant() -> Plant:
        p = traction_plant_params(floor)
        if plant_robot is not None:
            p.robot = plant_robot
        return TractionPlant(p)

    gains = gains_from_dict(
        {"kv": 50, "lambda": 5, "ks": 0.3, "phi": 0.02, "adapt_gain": 200,
         "kappa": 0.01, "w_max": 100, "tau_max": 20}
    )
    scale = InputScale(path_error_m=0.02, speed_error_mps=0.1, speed_mps=limits.v_max,
                       accel_mps2=max(limits.a_max, limits.d_max))
    return Scenario(
        name=name,
        description=description,
        make_plant=make_plant,
        mode="pose",
        reference=ref,
        robot=paper_robot(WHEEL_INERTIA_KG_M2),
        gains=gains,
        layout=grid_layout(scale, levels=DEFAULT_RBF_LEVELS),
        sensors=_traction_sensors(seed),
        goal_xy_m=(float(gx), float(gy)),
        trajectory=traj,
        governor_default=governor_default,
    )


def _floor(surface: str) -> Floor:
    return Floor(SURFACES[surface])


def ice_patch_floor() -> Floor:
    f = Floor(SURFACES["dry"])
    f.add_patch(2.0, 3.0, -1e3, 1e3, SURFACES["ice"])
    return f


def ice_tail_floor() -> Floor:
    """Dry, then ice for x >= 3 m: the last 2 m of the 5 m ice-tail line."""
    f = Floor(SURFACES["dry"])
    f.add_patch(ICE_TAIL_START_M, 1e3, -1e3, 1e3, SURFACES["ice"])
    return f


def ice_tail_curve_floor() -> Floor:
    """Dry, then ice for y >= 1 m: the second half of the ice-tail-curve half
    circle (radius 1 m from (0, 0) heading +x, centre (0, 1))."""
    f = Floor(SURFACES["dry"])
    f.add_patch(-1e3, 1e3, ICE_TAIL_CURVE_RADIUS_M, 1e3, SURFACES["ice"])
    return f


ICE_TAIL_START_M = 3.0
ICE_TAIL_CURVE_RADIUS_M = 1.0
ICE_TAIL_LIMITS = trajectory.MotionLimits(1.0, 1.0, 1.0, 4.0)
ICE_TAIL_CURVE_LIMITS = trajectory.MotionLimits(0.6, 1.0, 1.0, 4.0)
# Ungoverned on ice the stop takes ~1 m more than planned: room to show it.
ICE_TAIL_TAIL_S = 4.0

FLOORS = ("floor-a", "floor-b", "floor-c", "ice-patch", "ice-tail", "ice-tail-curve")
# The "rush" scenarios ask for more than the floor gives; their
# references run longer so a governed (slower) run still reaches the goal.
RUSH_LIMITS = trajectory.MotionLimits(1.0, 1.0, 1.0, 4.0)
RUSH_TAIL_S = 8.0


def floor_by_name(name: str) -> Floor:
    """The floor of a named scenario: floor-a dry, floor-b wet, floor-c ice,
    ice-patch dry with an icy strip at x in [2, 3] m, ice-tail dry then ice
    from x = 3 m, ice-tail-curve dry then ice from y = 1 m."""
    makers = {
        "floor-a": lambda: _floor("dry"),
        "floor-b": lambda: _floor("wet"),
        "floor-c": lambda: _floor("ice"),
        "ice-patch": ice_patch_floor,
        "ice-tail": ice_tail_floor,
        "ice-tail-curve": ice_tail_curve_floor,
    }
    if name not in makers:
        raise ValueError(f"unknown floor {name!r}; choose one of {', '.join(makers)}")
    return makers[name]()


def traction_plant_params(floor: Floor) -> TractionPlantParams:
    """The traction plant every traction scenario and the virtual robot run."""
    p = TractionPlantParams()
    p.robot = paper_robot(WHEEL_INERTIA_KG_M2)
    p.floor = floor
    p.disturbance_amplitude_nm = 0.2
    p.disturbance_freq_radps = 2.0
    return p


# Plant against model: a wheel radius 3 % under the configured one
# makes the encoders report 3 % more rim speed than the ground sees: the
# kinematic effect of a steady 3 % slip.
RADIUS_ERROR = 0.03
PAYLOAD_FACTOR = 1.3
DRY_LINE_LIMITS = trajectory.MotionLimits(1.0, 1.0, 1.0, 4.0)
TRAPEZOID_LIMITS = trajectory.MotionLimits(1.0, 3.0, 3.0)  # no jerk limit


def radius_error_robot(error: float = RADIUS_ERROR) -> RobotParams:
    """The traction plant's robot with wheel radii ``error`` below nominal."""
    r = paper_robot(WHEEL_INERTIA_KG_M2)
    r.wheel_radius_m *= 1.0 - error
    return r


def payload_robot(factor: float = PAYLOAD_FACTOR) -> RobotParams:
    """The traction plant's robot with mass and yaw inertia times ``factor``."""
    r = paper_robot(WHEEL_INERTIA_KG_M2)
    r.mass_kg *= factor
    r.yaw_inertia_kg_m2 *= factor
    return r


def build(name: str) -> Scenario:
    """A fresh Scenario by name (see SCENARIOS)."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")
    return SCENARIOS[name]()


SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "paper": _paper,
    "floor-a": lambda: _traction(
        "floor-a", "dry floor (group A), 6 m line at 1 m/s, 1 m/s^2",
        _floor("dry"), 6.0, trajectory.MotionLimits(1.0, 1.0, 1.0, 4.0), seed=1),
    "floor-b": lambda: _traction(
        "floor-b", "wet floor (group B), 6 m line at 1 m/s, 1 m/s^2",
        _floor("wet"), 6.0, trajectory.MotionLimits(1.0, 1.0, 1.0, 4.0), seed=2),
    "floor-c": lambda: _traction(
        "floor-c", "icy floor (group C), 6 m line at 1 m/s, 0.3 m/s^2 (ice allows ~0.39)",
        _floor("ice"), 6.0, trajectory.MotionLimits(1.0, 0.3, 0.3, 1.0), seed=3),
    "ice-patch": lambda: _traction(
        "ice-patch", "dry floor with an icy strip at x in [2, 3] m, 5 m line at 1 m/s",
        ice_patch_floor(), 5.0, trajectory.MotionLimits(1.0, 1.0, 1.0, 4.0), seed=4),
    "floor-c-rush": lambda: _traction(
        "floor-c-rush", "icy floor, 5 m line at 1 m/s, 1 m/s^2 (ice allows ~0.39): infeasible",
        _floor("ice"), 5.0, RUSH_LIMITS, seed=5, tail_s=RUSH_TAIL_S, governor_default=True),
    "ice-patch-rush": lambda: _traction(
        "ice-patch-rush", "dry floor, icy strip at x in [2, 3] m, 5 m line at 1 m/s, 1 m/s^2",
        ice_patch_floor(), 5.0, RUSH_LIMITS, seed=6, tail_s=RUSH_TAIL_S, governor_default=True),
    "radius-error": lambda: _traction(
        "radius-error", "dry floor, 6 m line at 1 m/s, 1 m/s^2; true wheel radii 3 % below "
        "the configured ones", _floor("dry"), 6.0, DRY_LINE_LIMITS, seed=7,
        plant_robot=radius_error_robot()),
    "payload": lambda: _traction(
        "payload", "dry floor, 6 m line at 1 m/s, 1 m/s^2; mass and yaw inertia +30 % "
        "against the nominal model", _floor("dry"), 6.0, DRY_LINE_LIMITS, seed=8,
        plant_robot=payload_robot()),
    "dry-trapezoid": lambda: _traction(
        "dry-trapezoid", "dry floor, 5 m line at 1 m/s, trapezoid 3 m/s^2 (no jerk limit)",
        _floor("dry"), 5.0, TRAPEZOID_LIMITS, seed=9),
    "ice-tail": lambda: _traction(
        "ice-tail", "dry floor, then ice for the last 2 m of a 5 m line at 1 m/s, 1 m/s^2",
        ice_tail_floor(), 5.0, ICE_TAIL_LIMITS, seed=7, tail_s=ICE_TAIL_TAIL_S),
    "ice-tail-curve": lambda: _traction(
        "ice-tail-curve", "half circle of radius 1 m at 0.6 m/s, 1 m/s^2 whose second half is ice",
        ice_tail_curve_floor(), 0.0, ICE_TAIL_CURVE_LIMITS, seed=8, tail_s=ICE_TAIL_TAIL_S,
        traj=trajectory.circle(ICE_TAIL_CURVE_RADIUS_M, ICE_TAIL_CURVE_LIMITS, turns=0.5)),
}
