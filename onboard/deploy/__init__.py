"""Deployment to the companion computers, with ssh, rsync, venv and systemd.

From a fresh companion computer (Raspberry Pi OS / Debian, reachable by ssh as a user with
passwordless sudo) to a running agent, from the workstation::

    python -m build --wheel                      # or: pip wheel . --no-deps -w dist
    swarm deploy push --inventory swarm.yaml --wheel dist/swarm_seek-0.1.0-py3-none-any.whl \\
        --robot blimp1 --dry-run                 # read the exact ssh/rsync commands first
    swarm deploy push --inventory swarm.yaml --wheel dist/... --restart
    ssh blimp1 sudo systemctl stop swarm-agent@blimp1 && \\
        ssh blimp1 /opt/swarm/current/venv/bin/swarm doctor --config /etc/swarm/blimp1.yaml
    swarm deploy rollback --inventory swarm.yaml --restart          # back to previous

On the robot::

    /opt/swarm/releases/<version>/   venv/ (python3 -m venv; pip install <wheel>[hardware]),
                                     etc/<robot>.yaml, the wheel, swarm-release.sh, the unit
    /opt/swarm/current  -> releases/<version>      /opt/swarm/previous -> the one before
    /etc/swarm/<robot>.yaml -> /opt/swarm/current/etc/<robot>.yaml
    /etc/systemd/system/swarm-agent@.service       journalctl -u swarm-agent@<robot>

Modules: ``inventory`` (the schema and config generation), ``credentials`` (Zenoh mTLS),
``signing_keys`` (MAVLink 2 signing keys), ``unit`` (the systemd template),
``release_script`` (what runs on the robot), ``push`` (the commands), ``cli``.
"""
