"""``swarm doctor``: preflight on the robot, so what is miswired is found on the ground.

Checks, in order, each printing PASS, WARN, FAIL or SKIP with the fix:

    config          the robot config loads (errors name the key) and is consistent
    light_sensor    the sensor answers and reads plausibly (not all dark/saturated/errors)
    flight_control  heartbeat, profile, mode list, rates, pose source (swarm fc-check's report)
    setpoint_path   velocity mode entered DISARMED, zero setpoints taken, mode handed back
    zenoh_robots    the other robots' liveliness tokens
    ground_station  a monitoring subscriber on the swarm id
    clocks          other robots' pose wall_time_s against ours
    blackbox        the black-box directory is writable (or, not there yet, can be created:
                    the doctor never creates it), with free space

The exit code is 1 if any check FAILs (0 otherwise; WARN does not fail). See each check's
module for what it proves and how.
"""

from onboard.doctor.report import CheckResult, Verdict
from onboard.doctor.runner import DoctorOptions, run_doctor

__all__ = ["CheckResult", "DoctorOptions", "Verdict", "run_doctor"]
