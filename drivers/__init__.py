"""Hardware and transport drivers behind the interfaces onboard declares.

MAVLink autopilots, the Zenoh transport, MCAP logs, light sensors, motion capture.
"""
