"""The MAVLink autopilot driver: the onboard agent's SetpointSink and OwnPoseSource on a flight
controller (ArduPilot Rover, Copter, Blimp; PX4), over pymavlink's codec with MAVLink 2 forced.

    profiles      the autopilot facts shared with the SITL vehicle (pure; importing it loads
                  nothing else, so sim_hil can use it without the driver)
    config        MavlinkConfig, validated at load time (connection, ids, profile, rates,
                  speed limit, arming opt-in, signing, timeouts, pose source, Blimp bridge)
    driver        MavlinkDriver, the context manager the agent uses
    link_io       the I/O thread: transport, our heartbeat, the setpoint stream, reopening
    vehicle_state what was heard: telemetry, link state, signature rejections, profile check
    link          LinkState, LinkHealth, the loss state machine, message rates
    commands      COMMAND_ACK and PARAM_VALUE waiting, refusals with the vehicle's reason
    setpoints     the streamed value: speed clamp, stale and link-down watchdogs, messages
    blimp_bridge  the Blimp RC-override bridge set up from the vehicle's parameters
    fence         the autopilot's own fence: polygon upload, read-back, FENCE_* parameters
    telemetry     typed, validated telemetry values
    geodesy       GPS to the shared frame about a configured origin (ArduPilot's maths)
    transport     pymavlink-style connection strings and non-blocking transports
    wire          the MAVLink 2 codec and signing
    tlog          the link's traffic, both directions, as MAVProxy's .tlog (docs/recordings.md)
    errors        the exception hierarchy (MavlinkError and its data-carrying subclasses)
    cli           ``swarm fc-check``: check a flight-controller link before flying
"""
