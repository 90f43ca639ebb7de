"""Single-robot extremum seeking for a nonholonomic vehicle (Cochran and Krstic 2009).

Each robot on its own, with only its own measurement: a unicycle at constant forward speed
whose angular velocity is tuned by a demodulated, washed-out measurement,

    ẋ = V_c cos θ,   ẏ = V_c sin θ,                                 (unicycle, v = V_c)
    θ̇ = Ω = a ω cos(ωt) + c ξ sin(ωt),                              (the tuning law)
    ξ = s/(s + h) [J],                                                (washout filter)

J the measured objective. Cochran and Krstic seek a maximum of J, with c > 0; source seeking
here seeks the minimum of z, so J = −z. Averaging (their analysis) gives a heading drift
along ∇J and convergence of the vehicle to an annulus around the source whose size shrinks
with V_c/ω; far from the source the vehicle needs a long path to turn (the limitation the
paper's introduction notes). Why the washout matters: the dither a sin ωt of θ sways the
vehicle across its track by −(V_c a/ω) cos ωt, so J carries −(V_c a/ω) cos(ωt) ∂J/∂e_⊥;
s/(s + h) leads that by atan(h/ω), and only the lead survives the demodulation by sin ωt,
in proportion to ωh/(ω² + h²), largest at h = ω (the defaults).

Parameters (controller.baseline.extremum_seeking, onboard.config.ExtremumSeekingConfig):
forward_speed_mps V_c, dither_amplitude a [rad], dither_frequency_rps ω [rad/s], gain c,
high_pass_rps h [rad/s].

Discrete form, per control step dt (t = k·dt): the washout is ξ = J − η with the low-pass
state η̇ = h (J − η), advanced exactly over dt, η ← η + (1 − e^{−h dt})(J − η), and started
at η = J on the first usable sample (no transient from the filter's zero state); a missing
or unusable sample gives ξ = 0 and leaves η as it is. The velocity setpoint of the step is
u = V_c [cos θ, sin θ], then θ ← θ + Ω dt.

Vehicles. The scheme is the unicycle's; the point it steers is the robot's sensed point,
which every vehicle model of the simulator moves at the velocity setpoint u: the
integrator exactly, the unicycle model through its near-identity map (ṗ = u, so the
sensed point is the ES unicycle while the robot's own speed and turn-rate limits are not
hit), the blimp with its velocity lag. The strategy's speed limit bounds V_c as well.

Reference: J. Cochran, M. Krstic, "Nonholonomic source seeking with tuning of angular
velocity", IEEE Transactions on Automatic Control 54(4):717-731, 2009.
"""

from __future__ import annotations

import math

import numpy as np

from onboard.config import ControllerConfig, ExtremumSeekingConfig
from sim_hil.baselines.base import BaselineOutput, BoolArray, Finish, FloatArray, MeasuredField
from sim_hil.graphs import NeighbourTable


class TuningLaw:
    """The washout filter and the angular velocity Ω of N robots; pure, time as k·dt."""

    def __init__(
        self, count: int, config: ExtremumSeekingConfig, initial_heading_rad: FloatArray
    ) -> None:
        self.config = config
        self.heading_rad = np.asarray(initial_heading_rad, dtype=np.float64).copy()
        self.low_pass = np.zeros(count)
        self.started = np.zeros(count, dtype=bool)
        self.step_index = 0

    def step(self, objective: FloatArray, usable: BoolArray, dt: float) -> FloatArray:
        """(N, 2) the velocity of this step, from (N,) J; then the headings advance."""
        c = self.config
        t = self.step_index * dt
        self.low_pass = np.where(usable & ~self.started, objective, self.low_pass)
        self.started |= usable
        self.low_pass = np.where(
            usable,
            self.low_pass + (1.0 - math.exp(-c.high_pass_rps * dt)) * (objective - self.low_pass),
            self.low_pass,
        )
        xi = np.where(usable, objective - self.low_pass, 0.0)
        w = c.dither_frequency_rps
        turn_rate = c.dither_amplitude * w * math.cos(w * t) + c.gain * xi * math.sin(w * t)
        u = c.forward_speed_mps * np.stack(
            (np.cos(self.heading_rad), np.sin(self.heading_rad)), axis=-1
        )
        self.heading_rad = np.arctan2(
            np.sin(self.heading_rad + turn_rate * dt), np.cos(self.heading_rad + turn_rate * dt)
        )
        self.step_index += 1
        return u


class ExtremumSeeking:
    """controller.strategy: extremum_seeking, for N robots (each on its own)."""

    def __init__(
        self,
        count: int,
        controller: ControllerConfig,
        initial_heading: FloatArray,
        initial_yaw_rad: float,
    ) -> None:
        self.measured = MeasuredField(count, controller)
        self.law = TuningLaw(
            count, controller.baseline.extremum_seeking, np.full(count, initial_yaw_rad)
        )
        self.finish = Finish(count, controller, initial_heading)

    def step(
        self,
        positions_m: FloatArray,
        readings: FloatArray,
        offsets_m: FloatArray,
        table: NeighbourTable,
        dt: float,
    ) -> BaselineOutput:
        """Each robot's own measured z only; positions and offsets are not used."""
        z, usable = self.measured.step(readings, dt)
        u = self.law.step(-z, usable, dt)
        return self.finish(u, z, usable)
