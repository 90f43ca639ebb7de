"""Doctor checks over Zenoh: the other robots, the ground station, and the swarm's clocks.

One session, opened from the robot's ``zenoh:`` section exactly as the agent opens it, listens
for ``timeout_s`` (or less, once everything expected has been seen). Nothing is published
and no liveliness token is declared: the doctor must not look like a running agent to the
swarm (run it with this robot's agent stopped, since it opens the same serial port).

- ``zenoh_robots``: the liveliness tokens ``swarm/<swarm_id>/alive/<robot_id>`` the other
  agents hold while they run. PASS when every expected robot (``--expect`` or the
  inventory) is seen; with none expected, at least one other robot.
- ``ground_station``: the ground station declares no liveliness token of its own (finding:
  groundstation/ only subscribes). It is detected instead by Zenoh's *matching status* of a
  publisher declared (never used) on this robot's event key: it is true exactly when some
  subscriber matches ``swarm/<swarm_id>/<robot_id>/event``. Agents subscribe to poses only
  (drivers.zenoh_link.keys), so a match is a monitoring subscriber: the ground station (or
  another recorder) on the same swarm id.
- ``clocks``: for every pose a robot publishes, d = time.time() at receipt − its
  ``wall_time_s`` = (our clock − its clock) + transport latency. The latency is at least
  zero and its variable part (queueing, Wi-Fi retries) only adds, so the smallest d over
  the window, d_min, is the offset plus the smallest latency seen (about 0.3 ms on loopback,
  1-5 ms on Wi-Fi). PASS when |d_min| ≤ tolerance for every robot heard. The tolerance
  (default 20 ms) is below half of a 20 Hz control period, so logs merged by wall time keep
  the robots' ticks in order; the algorithm itself never compares clocks (poses are aged on
  the receiver's monotonic clock). A robot whose clock is unsynchronised (a Raspberry Pi has
  no RTC) is typically seconds to days off, far outside it. Without poses there is nothing
  to compare: WARN.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from drivers.zenoh_link.errors import WireError, ZenohLinkError
from drivers.zenoh_link.keys import (
    all_liveliness_key,
    all_poses_key,
    event_key,
    parse_liveliness_key,
)
from drivers.zenoh_link.messages import PoseMessage
from drivers.zenoh_link.publish import MONITORING_DELIVERY, declare_publisher
from drivers.zenoh_link.session import open_session
from onboard.agent_config import AgentConfig
from onboard.doctor.report import CheckResult, failed, passed, skipped, warned

CHECK_ROBOTS = "zenoh_robots"
CHECK_GCS = "ground_station"
CHECK_CLOCKS = "clocks"
MIN_POSES_FOR_CLOCK = 5


@dataclass(frozen=True)
class NetworkCheckOptions:
    timeout_s: float = 5.0
    expected_robots: tuple[str, ...] = ()
    clock_tolerance_s: float = 0.020
    require_ground_station: bool = True


@dataclass
class _Heard:
    """What the subscriptions saw, written on Zenoh's threads."""

    alive: set[str] = field(default_factory=set)
    offsets_s: dict[str, list[float]] = field(default_factory=dict)
    undecodable: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def offset_samples(self) -> dict[str, list[float]]:
        with self.lock:
            return {robot: list(values) for robot, values in self.offsets_s.items()}


def check_network(
    config: AgentConfig,
    options: NetworkCheckOptions | None = None,
    wall_clock: Callable[[], float] = time.time,
) -> list[CheckResult]:
    """The zenoh_robots, ground_station and clocks results, in that order."""
    import zenoh

    options = options or NetworkCheckOptions()
    swarm_id, own_id = config.zenoh.swarm_id, config.robot_id
    heard = _Heard()

    def on_liveliness(sample: zenoh.Sample) -> None:
        try:
            robot_id = parse_liveliness_key(str(sample.key_expr)).robot_id
        except WireError:
            return
        with heard.lock:
            if sample.kind == zenoh.SampleKind.PUT:
                heard.alive.add(robot_id)
            else:
                heard.alive.discard(robot_id)

    def on_pose(sample: zenoh.Sample) -> None:
        received_wall_s = wall_clock()
        try:
            message = PoseMessage.decode(sample.payload.to_bytes(), str(sample.key_expr))
        except WireError:
            with heard.lock:
                heard.undecodable += 1
            return
        if message.robot_id == own_id:
            return
        with heard.lock:
            heard.offsets_s.setdefault(message.robot_id, []).append(
                received_wall_s - message.wall_time_s
            )

    expected = set(options.expected_robots) - {own_id}
    try:
        with open_session(config.zenoh) as session:
            subscribers = [
                session.liveliness().declare_subscriber(
                    all_liveliness_key(swarm_id), on_liveliness, history=True
                ),
                session.declare_subscriber(all_poses_key(swarm_id), on_pose),
            ]
            probe = declare_publisher(session, event_key(swarm_id, own_id), MONITORING_DELIVERY)
            try:
                gcs_seen = _listen(heard, probe, expected, own_id, options)
            finally:
                probe.undeclare()
                for subscriber in subscribers:
                    subscriber.undeclare()
    except (ZenohLinkError, zenoh.ZError) as exc:
        fix = (
            "check zenoh.session: the router or peers named there must be reachable from "
            "this robot (ping them), and the port must be free"
        )
        return [
            failed(CHECK_ROBOTS, f"Zenoh session did not open: {exc}", fix),
            skipped(CHECK_GCS, "no Zenoh session"),
            skipped(CHECK_CLOCKS, "no Zenoh session"),
        ]
    with heard.lock:
        others = heard.alive - {own_id}
    return [
        _robots_result(others, expected, swarm_id, options),
        _gcs_result(gcs_seen, swarm_id, options),
        _clock_result(heard.offset_samples(), others, options),
    ]


def _listen(
    heard: _Heard, probe: Any, expected: set[str], own_id: str, options: NetworkCheckOptions
) -> bool:
    """Wait until the robots, the ground station and enough poses are in, or the timeout.

    probe: the zenoh.Publisher on our event key, whose matching status reveals the station.
    """
    deadline_s = time.monotonic() + options.timeout_s
    gcs_seen = False
    while time.monotonic() < deadline_s:
        gcs_seen = gcs_seen or bool(probe.matching_status.matching)
        with heard.lock:
            others = heard.alive - {own_id}
            enough_poses = all(
                len(heard.offsets_s.get(r, ())) >= MIN_POSES_FOR_CLOCK for r in others
            )
        robots_in = expected <= others if expected else bool(others)
        if robots_in and enough_poses and (gcs_seen or not options.require_ground_station):
            break
        time.sleep(0.05)
    return gcs_seen


def _robots_result(
    others: set[str], expected: set[str], swarm_id: str, options: NetworkCheckOptions
) -> CheckResult:
    seen = ", ".join(sorted(others)) or "none"
    fix = (
        f"start the other robots' agents; check that they use zenoh.swarm_id {swarm_id!r} "
        "and that their zenoh.session endpoints reach this robot"
    )
    if expected:
        missing = sorted(expected - others)
        if missing:
            return failed(
                CHECK_ROBOTS,
                f"missing {', '.join(missing)} after {options.timeout_s:g} s (seen: {seen})",
                fix,
            )
        return passed(CHECK_ROBOTS, f"all {len(expected)} expected robots alive: {seen}")
    if not others:
        return failed(
            CHECK_ROBOTS,
            f"no other robot's liveliness token in {options.timeout_s:g} s on swarm {swarm_id!r}",
            fix,
        )
    return passed(CHECK_ROBOTS, f"alive on swarm {swarm_id!r}: {seen}")


def _gcs_result(seen: bool, swarm_id: str, options: NetworkCheckOptions) -> CheckResult:
    if seen:
        return passed(
            CHECK_GCS, f"a monitoring subscriber (ground station) listens on swarm {swarm_id!r}"
        )
    summary = f"no ground station subscribed on swarm {swarm_id!r} in {options.timeout_s:g} s"
    fix = (
        f"start `swarm gcs` with the same swarm id ({swarm_id!r}) where it can reach this "
        "robot's Zenoh network; nothing records this robot's telemetry until then"
    )
    if options.require_ground_station:
        return failed(CHECK_GCS, summary, fix)
    return warned(CHECK_GCS, summary, fix)


def _clock_result(
    offsets: dict[str, list[float]], alive: Iterable[str], options: NetworkCheckOptions
) -> CheckResult:
    tolerance_ms = 1000 * options.clock_tolerance_s
    method = (
        f"d_min = min(local time.time() at receipt - pose wall_time_s); "
        f"|d_min| <= {tolerance_ms:g} ms"
    )
    heard = {robot: values for robot, values in offsets.items() if values}
    silent = sorted(set(alive) - set(heard))
    if not heard:
        return warned(
            CHECK_CLOCKS,
            "no pose from any other robot: clocks not compared",
            "start the other agents (they publish poses once their flight "
            "controller gives a position); meanwhile check `chronyc tracking`",
        )
    details = [method]
    off = []
    for robot, values in sorted(heard.items()):
        d_min_ms = 1000 * min(values)
        details.append(f"{robot}: d_min {d_min_ms:+.1f} ms over {len(values)} poses")
        if abs(d_min_ms) > tolerance_ms:
            off.append(f"{robot} {d_min_ms:+.0f} ms")
    details += [f"{robot}: alive but no pose heard" for robot in silent]
    if off:
        return failed(
            CHECK_CLOCKS,
            f"clocks disagree beyond {tolerance_ms:g} ms: {', '.join(off)}",
            "synchronise every robot to the same NTP server (chrony: `chronyc "
            "sources`, `timedatectl` shows 'System clock synchronized: yes')",
            details,
        )
    return passed(CHECK_CLOCKS, f"{len(heard)} robot(s) within {tolerance_ms:g} ms", details)
