"""Deployment to the companion computers, with ssh, rsync, venv and systemd.

From a fresh companion computer (Raspberry Pi OS / Debian, reachable by ssh as a user with
passwordless sudo) to a running agent, from the workstation::

    pip wheel . --no-deps -w dist                # its version is the git tag's
    swarm deploy wheelhouse --wheel dist/active_perception_swarm-0.2.0-py3-none-any.whl \\
        --out build/wheels --platform manylinux2014_aarch64 --python-version 3.11
    swarm deploy push --inventory swarm.yaml --wheel dist/active_perception_swarm-0.2.0-... \\
        --wheelhouse build/wheels --robot blimp1 --dry-run   # the exact ssh/rsync commands
    swarm deploy push --inventory swarm.yaml --wheel dist/... --wheelhouse build/wheels --restart
    ssh blimp1 sudo systemctl stop swarm-agent@blimp1 && \\
        ssh blimp1 /opt/swarm/current/venv/bin/swarm doctor --config /etc/swarm/blimp1.yaml
    swarm deploy rollback --inventory swarm.yaml --restart          # back to previous

On the robot::

    /opt/swarm/releases/<version>/   venv/ (python3 -m venv; the wheels of wheels/robot.lock,
                                     each by its SHA-256, no index), etc/<robot>.yaml, the
                                     wheel, wheels/, swarm-release.sh, the unit
    /opt/swarm/current  -> releases/<version>      /opt/swarm/previous -> the one before
    /etc/swarm/<robot>.yaml -> /opt/swarm/current/etc/<robot>.yaml
    /etc/systemd/system/swarm-agent@.service       journalctl -u swarm-agent@<robot>

Modules: ``inventory`` (the schema and config generation), ``credentials`` (Zenoh mTLS),
``signing_keys`` (MAVLink 2 signing keys), ``unit`` (the systemd template),
``release_script`` (what runs on the robot), ``wheelhouse`` (the robots' pinned, hashed
wheels), ``push`` (the commands), ``cli``.
"""
