"""Putting the robot's MAVLink 2 signing key into its flight controller, and proving it took.

``swarm fc-check ROBOT.yaml --install-signing-key`` runs this on the robot (agent stopped),
over the companion computer's own cable to the autopilot:

1. open the link without signing (a driver without a key parses signed and unsigned frames
   alike) and look at the vehicle: armed -> refuse (ArduPilot ignores SETUP_SIGNING while
   armed); its frames already signed -> it has a key, so try ours first (step 3);
2. send SETUP_SIGNING with the key of ``autopilot.signing`` and the current signing
   timestamp (10 us since 2015-01-01), a few times, as there is no ACK to wait for;
3. open the link again *with* the key, exactly as the agent will, and require a signed
   command (SET_MESSAGE_INTERVAL) to be ACKed.

A vehicle that already signs with another key drops an unsigned SETUP_SIGNING: ArduPilot
then takes a new key only over USB (its channel 0 accepts unsigned frames) or signed with
the old one (MAVProxy ``signing setup``), PX4 only signed with the old one. The reasons and
their sources are in docs/security.md.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable

from drivers.mavlink.config import MavlinkConfig
from drivers.mavlink.driver import MavlinkDriver
from drivers.mavlink.errors import CommandRefusedError, MavlinkError
from drivers.mavlink.wire import signing_timestamp

SETUP_SIGNING_REPEATS = 3
"""SETUP_SIGNING is not acknowledged; a lost datagram is covered by sending it again."""
SETUP_SIGNING_SPACING_S = 0.1
VERIFY_MESSAGE = ("SYS_STATUS", 1.0)
"""Asked for when the config requests no rates, to have a command to see ACKed."""


def _verify_signed(config: MavlinkConfig) -> str | None:
    """None if a signed command is ACKed with the config's key, else why not."""
    try:
        with MavlinkDriver(config.model_copy(update={"message_rates_hz": {}})) as driver:
            name, rate_hz = next(iter(config.message_rates_hz.items()), VERIFY_MESSAGE)
            # Refused is answered too: the signed command got through.
            with contextlib.suppress(CommandRefusedError):
                driver.set_message_interval(name, rate_hz, attempts=2)
    except MavlinkError as exc:
        return str(exc)
    return None


def _send_key(
    config: MavlinkConfig,
    key: bytes,
    echo: Callable[[str], None],
    sleep: Callable[[float], None],
    wall_time_s: Callable[[], float],
) -> tuple[bool, list[str]]:
    """Steps 1 and 2 over an unsigned link: (already installed, problems)."""
    unsigned = config.model_copy(update={"signing": None, "message_rates_hz": {}})
    with MavlinkDriver(unsigned) as driver:
        heartbeat = driver.telemetry.heartbeat
        if heartbeat is not None and heartbeat.armed:
            return False, [
                "the vehicle is ARMED: ArduPilot refuses SETUP_SIGNING while "
                "armed; disarm and run again"
            ]
        if driver.health().vehicle_signs and _verify_signed(config) is None:
            return True, []
        for _ in range(SETUP_SIGNING_REPEATS):
            driver.send_setup_signing(key, signing_timestamp(wall_time_s()))
            sleep(SETUP_SIGNING_SPACING_S)
        echo(f"SETUP_SIGNING sent to system {heartbeat.system_id if heartbeat else '?'}")
        refusals = [t.log_line() for t in driver.status_texts() if "signing" in t.text.lower()]
    if refusals:
        return False, [f"the vehicle refused the key: {'; '.join(refusals)}"]
    return False, []


def install_signing_key(
    config: MavlinkConfig,
    echo: Callable[[str], None],
    sleep: Callable[[float], None] = time.sleep,
    wall_time_s: Callable[[], float] = time.time,
) -> list[str]:
    """Install ``config.signing``'s key into the vehicle; the problems (empty: installed)."""
    if config.signing is None:
        return ["autopilot.signing names no key: there is nothing to install"]
    try:
        key = config.signing.load_key()
        already, problems = _send_key(config, key, echo, sleep, wall_time_s)
    except MavlinkError as exc:
        return [str(exc)]
    if already:
        echo("the flight controller already signs with this key")
        return []
    if problems:
        return problems
    why = _verify_signed(config)
    if why is not None:
        return [
            f"the vehicle did not take the key ({why}); if it already had another key, "
            "install over USB or sign SETUP_SIGNING with the old key (docs/security.md)"
        ]
    echo("signing key installed: a signed command was ACKed")
    return []
