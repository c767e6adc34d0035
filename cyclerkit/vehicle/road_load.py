"""Backward-facing road load and drivetrain: from a speed-time cycle to the
motor operating points and the battery power demand.

From a speed-time cycle, every interval [t_k, t_k+1] (METHOD.md section 5)::

    v_avg = (v_k + v_k+1) / 2,      a = (v_k+1 - v_k) / dt
    F_w = 0.5 rho Cd A v_avg^2                        (aerodynamic drag)
    F_f = m g cos(alpha) (f1 + f2 v_avg)              (rolling; 0 at standstill)
    F_t = k_m m a + m g sin(alpha) + F_w + F_f         (tractive force)

with k_m the rotating-mass factor (1 in the paper).  Wheel torque
T_w = F_t r, wheel speed w_w = v_avg / r; motor speed w_m = G w_w, motor
torque T_m = T_w / (G eta_g) when motoring and T_w eta_g / G when braking.
Braking torque goes to the motor up to ``regen_fraction`` and the generating
torque curve; the rest goes to the friction brakes, and so does a braking
demand the motor cannot turn into electrical power (its losses exceed the
shaft power at very low generating torque).  Motor electrical power comes
from the motor's loss maps (:mod:`cyclerkit.vehicle.motor`), the DC/DC
converter (constant motor voltage) adds its loss and the accessory load is
added on the battery side (:func:`battery_power_demand`).  Regeneration the
pack refuses (full, or at its voltage / current limit) is taken off the
motor afterwards and also goes to the friction brakes
(:func:`regen_torque_for_power`, used by :mod:`cyclerkit.vehicle.drive`).

Signs: battery power is **positive when CHARGING** (cyclerkit / BDF sign);
motor torque and electrical power are positive when motoring.

References
----------
METHOD.md section 5; Gillespie, *Fundamentals of Vehicle Dynamics*; FASTSim
and Plett's EV_sim (reference notes section 11) for the same equations.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import VehicleBody
from .drivecycles import DriveCycle
from .motor import MotorMap


@dataclass(frozen=True)
class RoadLoad:
    """Per-interval road loads (arrays of length N-1 for N cycle samples)."""

    time_s: np.ndarray
    duration_s: np.ndarray
    speed_start_m_s: np.ndarray
    speed_end_m_s: np.ndarray
    speed_m_s: np.ndarray
    acceleration_m_s2: np.ndarray
    grade: np.ndarray
    force_aero_N: np.ndarray
    force_rolling_N: np.ndarray
    force_grade_N: np.ndarray
    force_inertia_N: np.ndarray
    tractive_force_N: np.ndarray


def road_load(cycle: DriveCycle, body: VehicleBody) -> RoadLoad:
    """Tractive force per interval (METHOD.md section 5), vectorised."""
    t = cycle.time_s
    v = cycle.speed_m_s
    dt = np.diff(t)
    v0, v1 = v[:-1], v[1:]
    vav = 0.5 * (v0 + v1)
    a = (v1 - v0) / dt
    grade = 0.5 * (cycle.grade[:-1] + cycle.grade[1:])
    alpha = np.arctan(grade)
    m, gacc = body.mass_kg, body.gravity_m_s2
    f_w = 0.5 * body.air_density_kg_m3 * body.drag_coefficient * body.frontal_area_m2 * vav**2
    # rolling resistance acts only while the wheels turn
    f_f = np.where(vav > 0, m * gacc * np.cos(alpha) * (body.rolling_f1 + body.rolling_f2_s_per_m * vav), 0.0)
    f_g = m * gacc * np.sin(alpha)
    f_i = body.rotating_mass_factor * m * a
    return RoadLoad(t[:-1], dt, v0, v1, vav, a, grade, f_w, f_f, f_g, f_i, f_i + f_g + f_w + f_f)


@dataclass(frozen=True)
class Drivetrain:
    """Per-interval wheel / motor quantities after the motor limits."""

    wheel_torque_Nm: np.ndarray
    wheel_speed_rad_s: np.ndarray
    motor_speed_rad_s: np.ndarray
    motor_torque_demand_Nm: np.ndarray
    motor_torque_Nm: np.ndarray
    motor_mech_power_W: np.ndarray
    motor_electrical_power_W: np.ndarray
    motor_efficiency: np.ndarray
    friction_brake_force_N: np.ndarray
    force_shortfall_N: np.ndarray
    limit_torque: np.ndarray
    limit_power: np.ndarray
    limit_speed: np.ndarray
    limit_controller: np.ndarray
    regen_limited: np.ndarray
    #: motoring torque envelope at the motor speed, N m
    max_torque_Nm: np.ndarray | None = None


def _controller_clip(motor: MotorMap, w: np.ndarray, tq: np.ndarray, p_lim: float) -> np.ndarray:
    """Largest |torque| <= |tq| (same sign) whose |electrical power| <= p_lim:
    vectorised bisection (electrical power is monotonic in |torque| along a
    speed line)."""
    lo = np.zeros_like(tq)
    hi = tq.copy()
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        ok = np.abs(motor.electrical_power(w, mid)) <= p_lim
        lo = np.where(ok, mid, lo)
        hi = np.where(ok, hi, mid)
    return lo


def drivetrain(load: RoadLoad, body: VehicleBody, motor: MotorMap) -> Drivetrain:
    """Wheel and motor torque / speed, motor limits, regen split and motor
    electrical power per interval (vectorised over the cycle)."""
    r, gr, eg = body.wheel_radius_m, body.gear_ratio, body.gear_efficiency
    ft = load.tractive_force_N
    t_wheel = ft * r
    w_wheel = load.speed_m_s / r
    w_m = w_wheel * gr
    # at standstill (grade holding) the brakes hold the car: no motor torque
    moving = load.speed_m_s > 0
    motoring = (ft > 0) & moving
    braking = ft < 0
    regen_ok = braking & (load.speed_m_s >= body.regen_min_speed_m_s) & (load.speed_m_s > 0)
    t_dem = np.where(motoring, t_wheel / (gr * eg),
                     np.where(regen_ok, body.regen_fraction * t_wheel * eg / gr, 0.0))
    over_speed = w_m > motor.max_speed_rad_s * (1 + 1e-9)
    t_max = motor.max_torque(w_m)
    t_gen = motor.max_generating_torque(w_m)
    tq = np.where(t_dem > 0, np.minimum(t_dem, t_max), np.maximum(t_dem, -t_gen))
    lim_env = motoring & (t_dem > t_max * (1 + 1e-12)) & ~over_speed
    # above the base speed the envelope is the motor's power limit, below it the torque limit
    power_region = t_max < float(np.max(motor.max_torque_Nm)) * (1 - 1e-9)
    lim_torque = lim_env & ~power_region
    lim_power = lim_env & power_region
    lim_speed = over_speed & motoring
    regen_lim = regen_ok & (t_dem < -t_gen * (1 + 1e-12))
    p_lim = motor.electrical_power_limit_W
    lim_ctrl = np.zeros_like(motoring)
    if math.isfinite(p_lim):
        pe = motor.electrical_power(w_m, tq)
        over = np.abs(pe) > p_lim * (1 + 1e-9)
        if over.any():
            tq = tq.copy()
            tq[over] = _controller_clip(motor, w_m[over], tq[over], p_lim)
            lim_ctrl = over & motoring
            regen_lim = regen_lim | (over & braking)
    pe = motor.electrical_power(w_m, tq)
    # a generating point that returns nothing is not worth the motor's losses:
    # the friction brakes take that braking instead
    idle_gen = (tq < 0) & (pe >= 0)
    if idle_gen.any():
        tq = np.where(idle_gen, 0.0, tq)
        pe = np.where(idle_gen, 0.0, pe)
    pm = w_m * tq
    with np.errstate(invalid="ignore", divide="ignore"):
        eta = np.where(pm > 0, pm / np.where(pe > 0, pe, 1.0), np.where(pm < 0, pe / np.where(pm < 0, pm, 1.0), 0.0))
    # force actually delivered at the wheel by the motor
    f_motor = wheel_force(tq, body)
    friction = np.where(braking, np.maximum(f_motor - ft, 0.0), 0.0)
    shortfall = np.where(motoring, np.maximum(ft - f_motor, 0.0), 0.0)
    return Drivetrain(t_wheel, w_wheel, w_m, t_dem, tq, pm, pe, eta, friction, shortfall,
                      lim_torque, lim_power, lim_speed, lim_ctrl, regen_lim, t_max)


def wheel_force(motor_torque_Nm: np.ndarray, body: VehicleBody) -> np.ndarray:
    """Force the motor torque puts on the road, N (gear loss on the way to the
    wheel when motoring, on the way to the motor when generating)."""
    tq = np.asarray(motor_torque_Nm, float)
    r, gr, eg = body.wheel_radius_m, body.gear_ratio, body.gear_efficiency
    return np.where(tq > 0, tq * gr * eg / r, tq * gr / (eg * r))


def regen_torque_for_power(motor: MotorMap, speed_rad_s: np.ndarray, torque_Nm: np.ndarray,
                           target_power_W: np.ndarray, *, iterations: int = 60) -> np.ndarray:
    """Generating torque of the smallest magnitude (between *torque_Nm* < 0
    and 0) whose electrical power is at most *target_power_W* (<= 0, W
    returned): the regeneration cut back to what the pack accepts.

    Electrical power falls monotonically with the generating torque
    magnitude along a speed line (zero while the losses exceed the shaft
    power), so a vectorised bisection on [torque, 0] converges to the
    boundary; the result is within 2**-iterations of the torque range.
    """
    w = np.asarray(speed_rad_s, float)
    tq = np.asarray(torque_Nm, float)
    target = np.minimum(np.asarray(target_power_W, float), 0.0)
    lo = tq.copy()              # returns at least the target (more negative power)
    hi = np.zeros_like(tq)      # returns nothing
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        enough = motor.electrical_power(w, mid) <= target
        lo = np.where(enough, mid, lo)
        hi = np.where(enough, hi, mid)
    return np.where(target < 0, lo, 0.0)


def motor_torque_for_power(motor: MotorMap, speed_rad_s: np.ndarray, torque_Nm: np.ndarray,
                           available_power_W: np.ndarray, *, iterations: int = 60) -> np.ndarray:
    """Largest motoring torque in [0, *torque_Nm*] whose electrical power is
    at most *available_power_W* (>= 0, W drawn): the traction cut back to
    what the pack delivers (vectorised bisection; electrical power rises
    monotonically with the motoring torque along a speed line)."""
    w = np.asarray(speed_rad_s, float)
    tq = np.maximum(np.asarray(torque_Nm, float), 0.0)
    avail = np.maximum(np.asarray(available_power_W, float), 0.0)
    lo = np.zeros_like(tq)
    hi = tq.copy()
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        ok = motor.electrical_power(w, mid) <= avail
        lo = np.where(ok, mid, lo)
        hi = np.where(ok, hi, mid)
    return lo


def battery_power_demand(motor_electrical_power_W: np.ndarray, dcdc_efficiency: float,
                         accessory_W: float) -> np.ndarray:
    """Battery power, W, **positive = charging** (cyclerkit sign): DC/DC loss
    on the motor power in both directions, plus the accessory load."""
    pm = np.asarray(motor_electrical_power_W, float)
    drawn = np.where(pm > 0, pm / dcdc_efficiency, pm * dcdc_efficiency) + accessory_W
    return -drawn
