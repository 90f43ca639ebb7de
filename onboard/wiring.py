"""Builds a running agent from its config: opens the drivers, the Zenoh session, the black box
and, beside it, the .tlog of the MAVLink traffic (``blackbox.tlog``).

This is the one place that knows which implementation each ``kind:`` names. Hardware SDKs
(smbus2, motioncapture) and the simulator's sensor are imported only when a config asks for
them. Everything opened here is closed, in reverse order, by the ExitStack of ``open_agent``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from drivers.mavlink.driver import MavlinkDriver, SystemClock
from drivers.mavlink.errors import FenceUploadError
from drivers.mavlink.tlog import TlogFiles, TlogWriter, tlog_stem
from drivers.mcap_log.errors import McapLogError
from drivers.mcap_log.rotation import RotatingMcapLog
from drivers.mcap_log.writer import ChannelSchema
from drivers.zenoh_link.errors import WireError, ZenohLinkError
from drivers.zenoh_link.neighbours import Extrapolation, NeighbourTracker, Plausibility
from drivers.zenoh_link.publish import MonitoringPublisher, PosePublisher, Presence
from drivers.zenoh_link.session import open_session
from onboard.agent import Agent, AutopilotStatus, TickRecord
from onboard.agent_config import AgentConfig, MotionCapture, StartConfig
from onboard.blackbox import (
    CONFIG_SCHEMA,
    CONFIG_TOPIC,
    TICK_SCHEMA,
    TICK_TOPIC,
    blackbox_stem,
    config_record,
    schema_bytes,
    tick_record,
)
from onboard.core import flag_names
from onboard.interfaces import (
    LightSensor,
    OwnPoseSource,
    Pose2D,
    RelativePositionSource,
    RobotOffsetSource,
)
from onboard.light_sensors import installed_kinds, light_sensor_kind
from onboard.safety import SafetyFilter

if TYPE_CHECKING:
    import zenoh

    from drivers.zenoh_link.messages import LinkState

log = logging.getLogger("onboard.wiring")

_TICK_SCHEMA = ChannelSchema("swarm_seek.BlackBoxTick", schema_bytes(TICK_SCHEMA))
_CONFIG_SCHEMA = ChannelSchema("swarm_seek.BlackBoxConfig", schema_bytes(CONFIG_SCHEMA))


class MavlinkAutopilot:
    """The MAVLink driver seen as the agent's Autopilot (SetpointSink plus status)."""

    def __init__(self, driver: MavlinkDriver) -> None:
        self.driver = driver

    def status(self) -> AutopilotStatus:
        heartbeat = self.driver.telemetry.heartbeat
        return AutopilotStatus(
            link_state=self.driver.link_state.value,
            link_age_s=self.driver.health().heartbeat_age_s,
            mode=None if heartbeat is None else heartbeat.mode_name,
            armed=None if heartbeat is None else heartbeat.armed,
            in_control=self.driver.in_control,
        )

    def take_control(self) -> None:
        self.driver.take_control()

    def release_control(self) -> None:
        self.driver.release_control()

    def send_velocity(self, vn_mps: float, ve_mps: float) -> None:
        self.driver.send_velocity(vn_mps, ve_mps)

    def hold(self) -> None:
        self.driver.hold()


StartTrigger = Callable[[AutopilotStatus], bool]
"""Whether the agent may take control now (Agent's ``take_control_when``)."""


def start_trigger(start: StartConfig, go: threading.Event | None = None) -> StartTrigger:
    """When to take control (issue: the pilot's or the crew's explicit go).

    ``go`` is the crew's go for trigger ``signal`` (set by the SIGUSR1 handler of
    ``swarm agent``); with that trigger and no event, the agent never takes control.
    """
    if start.trigger == "signal":
        event = go if go is not None else threading.Event()
        return lambda _status: event.is_set()
    if start.trigger == "armed":
        return lambda status: bool(status.armed)
    if start.trigger == "mode":
        return lambda status: status.mode == start.mode
    return lambda _status: True


class NeighbourHealth(Protocol):
    """What a neighbour source says of the poses it refused (NeighbourTracker, mocap)."""

    def refusal_counts(self) -> dict[str, int]: ...

    def duplicate_ids(self, now_s: float) -> frozenset[str]: ...


class NeighbourSource(RelativePositionSource, RobotOffsetSource, NeighbourHealth, Protocol):
    """What a relative-position source is to the agent and its recorder: N_i's offsets,
    every tracked robot for the safety filter, and what it refused (NeighbourTracker over
    Zenoh, MotionCaptureNeighbours); mypy checks both against it at the factory."""


class TrafficLogHealth(Protocol):
    """What the .tlog writer says of itself (drivers.mavlink.tlog.TlogWriter)."""

    @property
    def failure(self) -> Exception | None: ...


DUPLICATE_FLAG = "duplicate_robot_id"
BLACKBOX_FLAG = "blackbox_lost"
TLOG_FLAG = "tlog_lost"


class AgentRecorder:
    """The agent's outputs: pose exchange, monitoring at telemetry_hz, and the black box.

    A failure here (a value the wire refuses, a full disk) is counted in ``failures`` and
    logged, never raised into the control loop: monitoring must not stop the robot.
    ``neighbour_health``, once set, puts the refused-pose counters into the telemetry and
    raises an error event when two senders claim one robot id. ``tlog``, once set, is
    watched the same way as the black box: when it stops, an error event once and the
    ``tlog_lost`` telemetry flag from then on.
    """

    def __init__(
        self,
        robot_id: str,
        poses: PosePublisher,
        monitoring: MonitoringPublisher,
        blackbox: RotatingMcapLog,
        telemetry_hz: float,
    ) -> None:
        self.robot_id = robot_id
        self.poses = poses
        self.monitoring = monitoring
        self.blackbox = blackbox
        self.telemetry_period_s = 1.0 / telemetry_hz
        self._next_telemetry_s: float | None = None
        self.failures: dict[str, int] = {}
        self.neighbour_health: NeighbourHealth | None = None
        self.blackbox_lost: str | None = None
        """Why the black box stopped, once a write failed; None while it records."""
        self.tlog: TrafficLogHealth | None = None
        self.tlog_lost: str | None = None
        """Why the .tlog stopped (its writer fails on its own thread); None while it records."""
        self._duplicates_said: frozenset[str] = frozenset()

    def _failed(self, what: str, exc: Exception) -> None:
        count = self.failures.get(what, 0) + 1
        self.failures[what] = count
        if count == 1 or count % 100 == 0:  # say it, but do not flood the journal
            log.error("%s failed (%d so far): %s: %s", what, count, type(exc).__name__, exc)
        if isinstance(exc, McapLogError) and self.blackbox_lost is None:
            # The black box stopped (disk full, write error): from now on this robot flies
            # without its record. Said once as an event (it still reaches the ground station)
            # and as a telemetry flag for as long as the agent runs.
            self.blackbox_lost = f"{type(exc).__name__}: {exc}"
            self.event(
                "error",
                BLACKBOX_FLAG,
                f"{self.robot_id}: black box stopped, "
                f"nothing more is logged onboard: {self.blackbox_lost}",
                time.monotonic(),
            )

    def log_config(self, record: dict[str, Any]) -> None:
        now = time.time()
        self.blackbox.write(
            self.robot_id,
            CONFIG_TOPIC,
            _CONFIG_SCHEMA,
            json.dumps(record).encode(),
            log_time_ns=round(now * 1e9),
            publish_time_ns=round(now * 1e9),
        )

    def pose(self, pose: Pose2D, now_s: float) -> None:
        try:
            message = self.poses.publish_if_due(pose, now_s)
            if message is not None:
                self.blackbox.write_message(message, log_time_s=message.wall_time_s)
        except (WireError, ZenohLinkError, McapLogError) as exc:
            self._failed("pose", exc)

    def _watch_tlog(self, now_s: float) -> None:
        failure = self.tlog.failure if self.tlog is not None else None
        if failure is None or self.tlog_lost is not None:
            return
        self.tlog_lost = str(failure)
        self.event(
            "error",
            TLOG_FLAG,
            f"{self.robot_id}: MAVLink log stopped, the traffic "
            f"with the autopilot is no longer recorded: {self.tlog_lost}",
            now_s,
        )

    def tick(self, record: TickRecord) -> None:
        now = time.time()
        self._watch_tlog(record.t_s)
        try:
            payload = json.dumps(tick_record(self.robot_id, record)).encode()
            self.blackbox.write(
                self.robot_id,
                TICK_TOPIC,
                _TICK_SCHEMA,
                payload,
                log_time_ns=round(now * 1e9),
                publish_time_ns=round(now * 1e9),
            )
        except (McapLogError, ValueError) as exc:
            self._failed("black box", exc)
        if self._next_telemetry_s is not None and record.t_s < self._next_telemetry_s:
            return
        self._next_telemetry_s = record.t_s + self.telemetry_period_s
        try:
            self._telemetry(record)
        except (WireError, ZenohLinkError, McapLogError) as exc:
            self._failed("telemetry", exc)

    def _neighbour_health(self, now_s: float) -> tuple[dict[str, int] | None, frozenset[str]]:
        """Refusal counters, and the ids two senders claim (an event when one is new)."""
        if self.neighbour_health is None:
            return None, frozenset()
        duplicates = self.neighbour_health.duplicate_ids(now_s)
        for robot_id in sorted(duplicates - self._duplicates_said):
            self.event(
                "error",
                DUPLICATE_FLAG,
                f"{self.robot_id}: two senders claim robot id "
                f"{robot_id}; only the first one's poses are used",
                now_s,
            )
        self._duplicates_said = duplicates
        return self.neighbour_health.refusal_counts(), duplicates

    def _telemetry(self, record: TickRecord) -> None:
        out, ap = record.output, record.autopilot
        link_age = None if ap.link_age_s is None else max(0.0, ap.link_age_s)
        refusals, duplicates = self._neighbour_health(record.t_s)
        flags = (
            _telemetry_flags(record)
            + ((DUPLICATE_FLAG,) if duplicates else ())
            + ((BLACKBOX_FLAG,) if self.blackbox_lost is not None else ())
            + ((TLOG_FLAG,) if self.tlog_lost is not None else ())
        )
        message = self.monitoring.telemetry(
            timestamp_s=record.t_s,
            z_measured=_finite(out.z_measured[0]) if record.reading.usable else None,
            z_filtered=out.estimate(0),  # null until the filter has an estimate
            q=(float(out.q_hat[0, 0]), float(out.q_hat[0, 1])),
            n=(float(out.n_hat[0, 0]), float(out.n_hat[0, 1])),
            lambda_q=_finite(out.lambda_q[0]),
            lambda_n=_finite(out.lambda_n[0]),
            setpoint_vn_mps=record.setpoint_sent[0],
            setpoint_ve_mps=record.setpoint_sent[1],
            neighbour_ids=tuple(n.robot_id for n in record.neighbours),
            flags=flags,
            loop_rate_hz=record.loop_rate_hz,
            deadline_overruns=record.deadline_overruns,
            autopilot_mode=ap.mode,
            armed=ap.armed,
            autopilot_link_state=_link_state(ap.link_state),
            autopilot_link_age_s=link_age,
            pose_refusals=refusals,
        )
        self.blackbox.write_message(message, log_time_s=message.wall_time_s)

    def event(self, severity: str, code: str, text: str, now_s: float) -> None:
        try:
            message = self.monitoring.event(
                timestamp_s=now_s,
                severity=severity,  # type: ignore[arg-type]
                code=code,
                text=text[:500],
            )
            self.blackbox.write_message(message, log_time_s=message.wall_time_s)
        except (WireError, ZenohLinkError, McapLogError) as exc:
            self._failed("event", exc)


def _telemetry_flags(record: TickRecord) -> tuple[str, ...]:
    """The core's flags, plus the agent's own hold reason (e.g. hold_autopilot_lost)."""
    flags = flag_names(int(record.output.flags[0]))
    if record.sent.startswith("hold:autopilot") or record.sent in (
        "hold:no_own_pose",
        "hold:fence_breach",
    ):
        flags.append(record.sent.replace(":", "_"))
    if record.safety is not None:
        flags.extend(f"safety_{name}" for name in record.safety.flags)
    if not record.safety_filter:
        flags.append("safety_filter_off")  # the ground station alarms on it
    return tuple(flags)


def _finite(value: float) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def _link_state(state: str) -> LinkState:
    """The MAVLink driver's link state in the wire's words."""
    words: dict[str, LinkState] = {"connected": "ok", "lost": "lost"}
    return words.get(state, "unknown")


@dataclass
class RunningAgent:
    agent: Agent
    recorder: AgentRecorder
    blackbox_paths: list[Path]
    tlog_paths: list[Path] = field(default_factory=list)
    """The .tlog files of this run (more than one after a rotation); empty when off."""


def open_tlog(
    config: AgentConfig, stack: contextlib.ExitStack
) -> tuple[TlogWriter | None, list[Path]]:
    """The robot's .tlog writer and its files, closed by ``stack``; (None, []) when off.

    Rotated at the black box's file size and flushed at its chunk age, so the loss on a kill
    is the black box's (drivers.mavlink.tlog). It must be entered before the driver opens:
    the stack then closes it after the driver, with the hand-back traffic in it.
    """
    directory = config.blackbox.tlog_directory
    if directory is None:
        log.warning(
            "%s: blackbox.tlog.record is false: the MAVLink traffic with the "
            "autopilot is not recorded",
            config.robot_id,
        )
        return None, []
    files = stack.enter_context(
        TlogFiles(
            directory,
            tlog_stem(config.robot_id),
            max_file_bytes=int(config.blackbox.max_file_mb * 1024 * 1024),
        )
    )
    writer = stack.enter_context(TlogWriter(files, max_age_s=config.blackbox.max_chunk_age_s))
    log.info("%s: MAVLink traffic recorded in %s", config.robot_id, files.paths[-1])
    return writer, files.paths


def open_light_sensor_for(
    config: AgentConfig, own_pose: OwnPoseSource, clock: SystemClock
) -> contextlib.AbstractContextManager[LightSensor]:
    """The configured sensor, opened by the package that registers its kind."""
    kind = config.light_sensor.kind
    registered = light_sensor_kind(kind)
    if registered is None:  # validated with it moments ago: only an uninstall gets here
        raise LookupError(
            f"light_sensor.kind {kind!r}: no installed package registers it "
            f"(registered: {', '.join(installed_kinds()) or 'none'})"
        )
    return registered.open(config.light_sensor, own_pose, clock.monotonic)


def open_relative_positions(
    config: AgentConfig, session: zenoh.Session, own_pose: OwnPoseSource
) -> contextlib.AbstractContextManager[NeighbourSource]:
    source = config.relative_positions
    if isinstance(source, MotionCapture):
        from drivers.mocap import MotionCaptureNeighbours

        return MotionCaptureNeighbours(source, own_robot_id=config.robot_id)
    # On a secured network the roster says who the robots are: any other id is refused and
    # counted (the access rules already keep it off the network; this is the second layer).
    roster = config.zenoh.robot_roster()
    checks = source.plausibility
    if config.arena is None:
        log.warning(
            "no arena in the config: neighbour poses are not checked against the "
            "room's bounds (give arena: {polygon: [[n, e], ...], margin_m: ...})"
        )
    plausibility = Plausibility(
        arena=config.arena.arena() if config.arena is not None else None,
        max_speed_mps=checks.max_speed_mps,
        position_jitter_m=checks.position_jitter_m,
        latency_allowance_s=checks.latency_allowance_s,
    )
    compensation = source.latency_compensation
    extrapolation = (
        Extrapolation(max_s=compensation.max_s, clock_tolerance_s=compensation.clock_tolerance_s)
        if compensation.enabled
        else None
    )
    return NeighbourTracker(
        session,
        swarm_id=config.zenoh.swarm_id,
        own_robot_id=config.robot_id,
        own_pose=own_pose,
        frame_id=source.frame_id,
        max_pose_age_s=source.max_pose_age_s,
        policy=source.neighbours,
        require_liveliness=source.require_liveliness,
        roster=roster,
        plausibility=plausibility,
        extrapolation=extrapolation,
    )


def safety_filter_for(config: AgentConfig) -> SafetyFilter | None:
    """The robot's safety filter, saying in the log what it cannot keep."""
    fence = config.arena.arena() if config.arena is not None else None
    if not config.safety.filter:
        log.warning(
            "safety filter off (safety.filter: false): nothing keeps this robot apart "
            "from the others or inside the room"
        )
        return None
    if config.safety.min_separation_m is None:
        log.warning(
            "no safety.min_separation_m: the safety filter keeps no distance from the other robots"
        )
    if fence is None:
        log.warning("no arena: the safety filter has no fence to keep the robot inside")
    params = config.safety.params(fence, config.controller.speed_limit.max_speed_mps)
    return None if params is None else SafetyFilter(params)


def upload_autopilot_fence(config: AgentConfig, driver: MavlinkDriver) -> None:
    """The autopilot's own fence, the second layer under the safety filter: the arena polygon
    uploaded, read back and enabled before the agent may take control.

    Raises FenceUploadError (logged) when it fails: a robot whose second layer is missing
    must not fly. Skipped, with the reason logged, where the firmware has no fence (ArduPilot
    Blimp), where there is no arena, or with ``autopilot.fence.upload: false``.
    """
    profile = config.autopilot.autopilot_profile
    if profile.fence is None:
        log.info(
            "%s: no autopilot fence (%s); the onboard safety filter is the only fence",
            config.robot_id,
            profile.no_fence_reason,
        )
        return
    if config.arena is None:
        log.warning("%s: no arena, so no autopilot fence is uploaded", config.robot_id)
        return
    fence = config.autopilot.fence
    if not fence.upload:
        log.warning(
            "%s: autopilot.fence.upload is false: the autopilot's own fence is not "
            "set; the onboard safety filter is the only fence",
            config.robot_id,
        )
        return
    try:
        verified = driver.upload_fence(config.arena.polygon, fence.altitude_max_m, fence.action)
    except FenceUploadError as exc:
        log.error("%s: refusing to start: %s", config.robot_id, exc)
        raise
    log.info(
        "%s: autopilot fence verified: %d vertices about (%.7f, %.7f), action %s, %s",
        config.robot_id,
        len(verified.vertices),
        verified.origin.latitude_deg,
        verified.origin.longitude_deg,
        verified.action,
        ", ".join(f"{k}={v:g}" for k, v in verified.parameters.items()),
    )


@contextlib.contextmanager
def open_agent(config: AgentConfig, go: threading.Event | None = None) -> Iterator[RunningAgent]:
    """Open every part of one robot's agent; yields it ready to ``run``; closes all on exit.

    ``go``: the crew's go for ``start.trigger: signal`` (see start_trigger).
    """
    clock = SystemClock()
    with contextlib.ExitStack() as stack:
        config.blackbox.directory.mkdir(parents=True, exist_ok=True)
        blackbox = stack.enter_context(
            RotatingMcapLog(
                config.blackbox.directory,
                blackbox_stem(config.robot_id),
                max_file_bytes=int(config.blackbox.max_file_mb * 1024 * 1024),
                max_chunk_age_s=config.blackbox.max_chunk_age_s,
                metadata={"robot_id": config.robot_id},
            )
        )
        tlog, tlog_paths = open_tlog(config, stack)
        session = stack.enter_context(open_session(config.zenoh))
        stack.enter_context(
            Presence(session, swarm_id=config.zenoh.swarm_id, robot_id=config.robot_id)
        )
        poses = stack.enter_context(
            PosePublisher(
                session,
                swarm_id=config.zenoh.swarm_id,
                robot_id=config.robot_id,
                frame_id=getattr(config.relative_positions, "frame_id", "swarm"),
                rate_hz=config.rates.pose_hz,
            )
        )
        monitoring = stack.enter_context(
            MonitoringPublisher(session, swarm_id=config.zenoh.swarm_id, robot_id=config.robot_id)
        )
        recorder = AgentRecorder(
            config.robot_id, poses, monitoring, blackbox, config.rates.telemetry_hz
        )
        recorder.tlog = tlog
        driver = stack.enter_context(MavlinkDriver(config.autopilot, clock, traffic_log=tlog))
        upload_autopilot_fence(config, driver)
        light: LightSensor = stack.enter_context(open_light_sensor_for(config, driver, clock))
        source = stack.enter_context(open_relative_positions(config, session, driver))
        neighbours: RelativePositionSource = source
        recorder.neighbour_health = source  # both kinds count what they refuse
        params = config.controller.core_params()
        safety = safety_filter_for(config)
        recorder.log_config(
            config_record(config.robot_id, params, config.initial_heading, config.rates.control_hz)
        )
        agent = Agent(
            robot_id=config.robot_id,
            params=params,
            initial_heading=config.initial_heading,
            control_hz=config.rates.control_hz,
            light=light,
            own_pose=driver,
            neighbours=neighbours,
            autopilot=MavlinkAutopilot(driver),
            clock=clock,
            outputs=recorder,
            take_control_when=start_trigger(config.start, go),
            safety=safety,
            robots=source,
            altitude_band_m=config.safety.altitude_band_m,
        )
        try:
            yield RunningAgent(agent, recorder, blackbox.paths, tlog_paths)
        finally:
            agent.shutdown()
