# A swarm of four miniature blimps in the lab: each a Raspberry Pi with ArduPilot Blimp on its
# serial port and a light sensor on I2C bus 1; positions from motion capture through the
# autopilots' EKF; Zenoh through the lab router at 192.168.1.10. `swarm deploy render` turns
# this into /etc/swarm/<robot>.yaml on each robot (onboard/deploy/inventory.py).
swarm_id: lab
defaults:
  vehicle_kind: blimp
  autopilot:
    kind: mavlink
    baud_rate: 921600
    profile: ardupilot_blimp
    system_id: 255            # ArduPilot accepts RC override only from MAV_GCS_SYSID
    max_speed_mps: 0.3
    setpoint_rate_hz: 10.0
    arm: false                # the pilot arms; the agent takes over once armed
    pose: {source: local_position_ned, max_age_s: 0.5}
  relative_positions: {kind: zenoh_poses, max_pose_age_s: 0.5, neighbours: {kind: all},
                       plausibility: {max_speed_mps: 1.0}}   # no blimp here goes faster
  # The 4 m x 4 m room in the motion-capture frame (north, east): a neighbour's pose more
  # than margin_m outside it is refused as implausible (docs/security.md).
  arena: {polygon: [[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]], margin_m: 1.0}
  # The safety filter (docs/safety.md): envelopes touch below 0.4 m centre to centre; it keeps
  # 0.5 m from every other blimp and 0.3 m inside the room, and holds outside it.
  safety: {min_separation_m: 0.4, separation_buffer_m: 0.1, fence_margin_m: 0.3,
           response_time_s: 1.5}   # the blimps' velocity loop, as measured
  controller:
    mission: {kind: source_seeking, k1: 12.0, stop_below_z: 0.0056}
    measurement: {kind: inverse_intensity, saturation: 54000.0}
    filter: {kind: kalman, process_accel_std: 0.002, relative_noise: 0.05, noise_floor: 0.0001}
    speed_limit: {max_speed_mps: 0.3, profile: tanh}
    formation: {gain: 0.3, spacing_m: 0.7, axes: [q, n]}  # above the filter's 0.5 m: docs/safety.md
  rates: {control_hz: 20.0, pose_hz: 20.0, telemetry_hz: 10.0}
  zenoh:
    session: {kind: client, connect: ["tls/192.168.1.10:7447"]}
  blackbox: {directory: /var/log/swarm/blackbox, max_file_mb: 256}
  start: {trigger: armed}
# Secure by default (this is the default, written out): mutual TLS with the swarm CA kept in
# pki/ next to this file (created by the first render or push; keep pki/ca.key private),
# per-robot access control; the ground station's config from `swarm deploy gcs-config`.
# The robots are clients of the router "lab" on the ground station laptop (192.168.1.10,
# zenoh.session above): its certificate names that address, since each robot verifies the
# name it connected to; `swarm deploy router-config` writes its config, and
# `swarm gcs --zenoh-config <that>/zenoh.yaml` on the laptop hosts it.
security: {kind: mtls, pki_dir: pki, ground_stations: [gcs], routers: [lab],
           router_hosts: {lab: [192.168.1.10]}}
ssh: {user: swarm}
layout: {root: /opt/swarm, config_dir: /etc/swarm, service: swarm-agent}
robots:
  - robot_id: blimp1
    host: 192.168.1.21
    autopilot: {connection: /dev/ttyAMA0}
    light_sensor: {kind: bh1750, bus: 1, address: 0x23}
  - robot_id: blimp2
    host: 192.168.1.22
    autopilot: {connection: /dev/ttyAMA0}
    light_sensor: {kind: bh1750, bus: 1, address: 0x5c}    # ADDR pin high
    config: {initial_heading: [0.0, 1.0]}
  - robot_id: blimp3
    host: 192.168.1.23
    autopilot: {connection: /dev/ttyACM0, baud_rate: 115200}   # flight controller on USB
    light_sensor: {kind: tsl2591, bus: 1, integration_time_ms: 200}
  - robot_id: blimp4
    host: blimp4.local
    ssh_user: pi
    autopilot: {connection: /dev/ttyAMA0}
    light_sensor: {kind: ads1115_photodiode, bus: 1, address: 0x48, channel: ain0,
                   lux_per_volt: 500.0}
