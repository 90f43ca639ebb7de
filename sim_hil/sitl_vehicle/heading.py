"""The vehicle's heading: what its autopilot does with a target's yaw, its yaw rate, or neither.

A velocity target may carry a yaw, a yaw rate, or ignore both (SET_POSITION_TARGET_LOCAL_NED
type_mask bits 10 and 11; autopilot.py reads them into the held target). Each firmware then
points the vehicle its own way, and ATTITUDE.yaw and GLOBAL_POSITION_INT.hdg report it:

- ArduPilot Copter, GUIDED: a yaw is flown as a fixed yaw target (relative to the heading in
  the BODY frames), reached at ATC_SLEW_YAW at most; a yaw rate turns at that rate; both
  given, the yaw target moves on at the rate (auto_yaw FIXED, RATE and ANGLE_RATE,
  ArduCopter/autoyaw.cpp). With neither, auto_yaw's default mode from WP_YAW_BEHAVIOR: 0 holds
  the heading; 1 and 2 (the default) point along the velocity target once it is faster than
  5 % of WPNAV_SPEED (AC_PosControl.cpp calculate_yaw_and_rate_yaw), else hold; 3 looks ahead
  along the actual velocity once faster than 1 m/s (autoyaw.cpp look_ahead_yaw,
  YAW_LOOK_AHEAD_MIN_SPEED 100 cm/s).
- PX4, OFFBOARD: yaw and yaw rate are passed on as given, NaN when ignored
  (mavlink_receiver.cpp); a finite yaw is flown, a yaw rate turns, both NaN holds the
  heading. Turns are limited to MC_YAWRATE_MAX.
- ArduPilot Rover, GUIDED: the target's heading (firmware.py ArduRoverBehaviour.velocity_target)
  or its turn rate; with the point models it turns at once (steering rate limits are not
  modelled), with the unicycle model the heading is the robot's own, from its physics.
- ArduPilot Blimp: no position targets; the yaw stick is at trim, so the heading is held.

Without a target (disarmed, another mode, timed out) every vehicle holds its heading.
"""

from __future__ import annotations

import math

from drivers.mavlink.profiles import AutopilotProfile
from sim_hil.sitl_vehicle.autopilot_types import VelocityTarget
from sim_hil.sitl_vehicle.firmware import behaviour_for
from sim_hil.sitl_vehicle.params import ParameterTable

WP_YAW_BEHAVIOR_NONE = 0
WP_YAW_BEHAVIOR_LOOK_AHEAD = 3
_LOOK_AT_VELOCITY_FRACTION = 0.05  # AC_PosControl: 5 % of the maximum horizontal speed
_LOOK_AHEAD_MIN_SPEED_MPS = 1.0  # ArduCopter/config.h YAW_LOOK_AHEAD_MIN_SPEED (100 cm/s)


def wrap_pi(angle_rad: float) -> float:
    return math.atan2(math.sin(angle_rad), math.cos(angle_rad))


class HeadingModel:
    """The heading [rad, from north] and yaw rate [rad/s] of one vehicle, stepped with the
    physics. ``step`` takes the target being flown (None: holding), the velocity target and
    the vehicle's velocity in north/east [m/s]."""

    def __init__(self, profile: AutopilotProfile, params: ParameterTable, yaw_rad: float) -> None:
        self.behaviour = behaviour_for(profile)
        self.params = params
        self.yaw_rad = wrap_pi(yaw_rad)
        self.yaw_rate_rps = 0.0

    def goal(
        self,
        target: VelocityTarget | None,
        velocity_target_ne: tuple[float, float],
        velocity_ne: tuple[float, float],
        now_s: float,
    ) -> tuple[float | None, float | None]:
        """(the yaw to turn to, the rate to turn at): either may be None, both: hold."""
        if target is None:
            return None, None
        if target.yaw_rad is not None:
            if target.yaw_rate_rps is not None and self.behaviour.yaw_rate_moves_yaw_target:
                # ANGLE_RATE: the angle target moves on at the rate from the given yaw.
                return target.yaw_rad + target.yaw_rate_rps * (now_s - target.received_s), None
            return target.yaw_rad, None
        if target.yaw_rate_rps is not None:
            return None, target.yaw_rate_rps
        if self.behaviour.follows_wp_yaw_behavior:
            return self._copter_default(velocity_target_ne, velocity_ne), None
        return None, None  # PX4 holds on NaN; Rover and Blimp targets carry their heading

    def _copter_default(
        self, velocity_target_ne: tuple[float, float], velocity_ne: tuple[float, float]
    ) -> float | None:
        """auto_yaw's default mode (WP_YAW_BEHAVIOR) in GUIDED velocity control."""
        behaviour = int(self.params.get("WP_YAW_BEHAVIOR", 2))
        if behaviour == WP_YAW_BEHAVIOR_NONE:
            return None
        if behaviour == WP_YAW_BEHAVIOR_LOOK_AHEAD:
            velocity, threshold_mps = velocity_ne, _LOOK_AHEAD_MIN_SPEED_MPS
        else:
            velocity = velocity_target_ne
            max_speed_mps = self.params.get("WPNAV_SPEED", 1000.0) / 100.0
            threshold_mps = _LOOK_AT_VELOCITY_FRACTION * max_speed_mps
        if math.hypot(*velocity) > threshold_mps:
            return math.atan2(velocity[1], velocity[0])
        return None

    def step(
        self,
        dt_s: float,
        now_s: float,
        target: VelocityTarget | None,
        velocity_target_ne: tuple[float, float],
        velocity_ne: tuple[float, float],
    ) -> None:
        yaw_goal, rate = self.goal(target, velocity_target_ne, velocity_ne, now_s)
        # Copter ATC_SLEW_YAW, PX4 MC_YAWRATE_MAX; Rover and Blimp turn at once (firmware.py).
        limit = self.behaviour.max_yaw_rate_rps(self.params)
        if yaw_goal is not None:
            error = wrap_pi(yaw_goal - self.yaw_rad)
            turn = max(-limit * dt_s, min(limit * dt_s, error))
        elif rate is not None:
            turn = max(-limit, min(limit, rate)) * dt_s
        else:
            turn = 0.0
        self.yaw_rad = wrap_pi(self.yaw_rad + turn)
        self.yaw_rate_rps = turn / dt_s
