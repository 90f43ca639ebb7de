"""The MAVLink autopilot driver: the onboard agent's SetpointSink and OwnPoseSource on a flight
controller (ArduPilot Rover, Copter, Blimp; PX4), over pymavlink with MAVLink 2 forced.

profiles: the autopilot facts shared with the SITL vehicle (pure, importable anywhere).
config: MavlinkConfig, the driver's validated configuration.
driver: MavlinkDriver, the context manager that owns the link.
"""
