"""The vehicle's height and landed state: on the ground, taking off, in the air, landing.

Ground software reads whether a vehicle flies from EXTENDED_SYS_STATE.landed_state and how
high from GLOBAL_POSITION_INT.relative_alt (MAVSDK's telemetry.in_air() and landed_state(),
QGroundControl's flight display). The SITL vehicle's horizontal model is 2-D; this adds
the vertical part the autopilot's own controller would fly:

- A ground rover (MAV_TYPE_GROUND_ROVER) is always ON_GROUND at height 0.
- An aerial vehicle (Copter, PX4, Blimp) starts on the ground. Armed, it climbs to its hold
  altitude (the SITL's stand-in for the takeoff a pilot or a mission would fly first: the
  driver flies velocity as soon as it has armed) at the takeoff climb rate, Copter
  WPNAV_SPEED_UP, PX4 MPC_TKO_SPEED; landed_state TAKEOFF until there, then IN_AIR.
- In the landing mode (Copter and Blimp LAND, PX4 AUTO_LAND) it descends at the landing speed
  (Copter LAND_SPEED, PX4 MPC_LAND_SPEED), landed_state LANDING, and on touchdown it is
  ON_GROUND and disarms, as Copter's land mode does once landed (ArduCopter/mode_land.cpp);
  PX4 disarms COM_DISARM_LAND (2 s) after landing, which is not modelled apart.
- Disarmed, it is on the ground at once: a vehicle disarmed in the air falls, which is not
  modelled.

Blimp climb and landing rates are this model's choice (0.5 m/s): ArduPilot Blimp has no
takeoff and its LAND mode only stops the motors.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.mavlink.profiles import MAV_TYPE_GROUND_ROVER, AutopilotProfile
from sim_hil.sitl_vehicle.firmware import behaviour_for
from sim_hil.sitl_vehicle.params import ParameterTable

MAV_LANDED_STATE_ON_GROUND = 1
MAV_LANDED_STATE_IN_AIR = 2
MAV_LANDED_STATE_TAKEOFF = 3
MAV_LANDED_STATE_LANDING = 4

DEFAULT_HOLD_ALTITUDE_M = 1.0
"""Height above home an aerial vehicle climbs to when none is configured: indoor-swarm scale."""
_LANDING_MODES = frozenset({"LAND", "AUTO_LAND"})


def is_ground_vehicle(profile: AutopilotProfile) -> bool:
    return profile.mav_type == MAV_TYPE_GROUND_ROVER


@dataclass
class VerticalState:
    height_m: float = 0.0
    """Above home, up positive."""
    climb_mps: float = 0.0
    """Up positive."""
    landed_state: int = MAV_LANDED_STATE_ON_GROUND


class AltitudeModel:
    """Height, climb rate and landed state of one vehicle, stepped with the physics."""

    def __init__(
        self, profile: AutopilotProfile, params: ParameterTable, hold_altitude_m: float | None
    ) -> None:
        self.profile = profile
        self.behaviour = behaviour_for(profile)
        self.params = params
        self.ground = is_ground_vehicle(profile)
        self.hold_altitude_m = (
            0.0
            if self.ground
            else DEFAULT_HOLD_ALTITUDE_M
            if hold_altitude_m is None
            else hold_altitude_m
        )
        self.state = VerticalState()

    def step(self, dt_s: float, armed: bool, mode_name: str) -> bool:
        """Advance by dt_s; returns True when the vehicle has just landed in the landing mode
        (the caller disarms it)."""
        state = self.state
        if self.ground or not armed:
            self.state = VerticalState()
            return False
        before_m = state.height_m
        if mode_name in _LANDING_MODES:
            if before_m <= 0.0:
                self.state = VerticalState()
                return state.landed_state != MAV_LANDED_STATE_ON_GROUND
            landing_mps = self.behaviour.landing_rate_mps(self.params)
            state.height_m = max(0.0, before_m - landing_mps * dt_s)
            state.landed_state = MAV_LANDED_STATE_LANDING
        else:
            goal_m = self.hold_altitude_m
            step_m = self.behaviour.climb_rate_mps(self.params) * dt_s
            state.height_m = min(goal_m, before_m + step_m) if before_m < goal_m else goal_m
            if state.landed_state in (MAV_LANDED_STATE_ON_GROUND, MAV_LANDED_STATE_TAKEOFF):
                if goal_m <= 0.0:
                    state.landed_state = MAV_LANDED_STATE_ON_GROUND  # held at height 0
                elif state.height_m >= goal_m:
                    state.landed_state = MAV_LANDED_STATE_IN_AIR
                else:
                    state.landed_state = MAV_LANDED_STATE_TAKEOFF
            elif state.landed_state == MAV_LANDED_STATE_LANDING:
                state.landed_state = MAV_LANDED_STATE_IN_AIR  # the landing was called off
        state.climb_mps = (state.height_m - before_m) / dt_s
        return False
