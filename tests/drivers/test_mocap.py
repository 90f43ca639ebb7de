"""Motion capture as the relative-position source: offsets, frames, staleness, policy, errors.

Two kinds of test: against the ``motioncapture`` package's own ``mock`` system (static rigid
bodies at 100 Hz through the real binding and the real reader thread), and against a
scripted connection with an explicit clock, for what the mock cannot do (bodies that move,
vanish or carry bad values) with exact times.
"""

from __future__ import annotations

import math
import queue
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from types import SimpleNamespace
from typing import Any

import pytest
from waiting import scaled, wait_for

from drivers.mocap import (
    VELOCITY_BASELINE_S,
    MotionCaptureError,
    MotionCaptureNeighbours,
    split_host_port,
    to_north_east,
)
from drivers.mocap_config import MotionCapture
from drivers.zenoh_link.policy import ExplicitIds, KNearest
from onboard.agent_config import load_agent_config
from onboard.interfaces import NeighbourOffset, Pose2D

pytestmark = pytest.mark.timeout(30)

# Three robots, in the mock's "name(x,y,z,qw,qx,qy,qz)" syntax: values exact in float32.
MOCK_BODIES = "r1(1,2,0.5,1,0,0,0);r2(3,5,0.5,1,0,0,0);r3(-1,0.5,0.5,1,0,0,0)"


def wait_until(condition: Callable[[], Any], timeout_s: float = 5.0) -> Any:
    return wait_for(condition, timeout_s, "the condition", poll_s=0.005)


def mock_config(**fields: Any) -> MotionCapture:
    return MotionCapture.model_validate(
        {"system": "mock", "options": {"rigid_bodies": MOCK_BODIES}, **fields}
    )


def offsets_by_id(offsets: list[NeighbourOffset]) -> dict[str, tuple[float, float]]:
    return {o.robot_id: (o.north_m, o.east_m) for o in offsets}


# --- the motioncapture package's mock system -------------------------------------------


@pytest.mark.parametrize(
    ("frame", "expected"),
    [
        # ENU: north = y, east = x. r1 is at (n 2, e 1); r2 at (n 5, e 3); r3 at (n 0.5, e -1).
        ("enu", {"r2": (3.0, 2.0), "r3": (-1.5, -2.0)}),
        # NED: north = x, east = y. r1 (n 1, e 2); r2 (n 3, e 5); r3 (n -1, e 0.5).
        ("ned", {"r2": (2.0, 3.0), "r3": (-2.0, -1.5)}),
    ],
)
def test_mock_system_gives_offsets_from_own_body_in_the_configured_frame(
    frame: str, expected: dict[str, tuple[float, float]]
) -> None:
    pytest.importorskip("motioncapture")
    with MotionCaptureNeighbours(mock_config(frame=frame), own_robot_id="r1") as mocap:
        offsets = wait_until(lambda: mocap.neighbour_offsets(time.monotonic()))
        assert offsets_by_id(offsets) == expected
        assert all(0.0 <= o.age_s < 0.5 for o in offsets)
        assert mocap.frames > 0
        assert not mocap.refusals


def test_mock_system_gives_the_own_pose_in_the_shared_frame() -> None:
    pytest.importorskip("motioncapture")
    with MotionCaptureNeighbours(mock_config(), own_robot_id="r1") as mocap:
        pose = wait_until(mocap.latest_pose)
        assert (pose.north_m, pose.east_m) == (2.0, 1.0)
        wait_until(lambda: mocap.frames > 20)  # more than VELOCITY_BASELINE_S of frames
        pose = mocap.latest_pose()
        assert pose is not None
        assert (pose.vn_mps, pose.ve_mps) == (0.0, 0.0)  # the mock's bodies stand still


@pytest.mark.parametrize(
    ("policy", "expected"),
    [
        (KNearest(k=1), ["r3"]),  # r3 is 2.5 m away, r2 3.6 m
        (ExplicitIds(robot_ids=("r2",)), ["r2"]),
    ],
)
def test_neighbour_policy_picks_from_the_bodies(policy: Any, expected: list[str]) -> None:
    pytest.importorskip("motioncapture")
    with MotionCaptureNeighbours(mock_config(neighbours=policy), own_robot_id="r1") as mocap:
        offsets = wait_until(lambda: mocap.neighbour_offsets(time.monotonic()))
        assert [o.robot_id for o in offsets] == expected


def test_leaving_the_context_stops_the_reader_thread() -> None:
    pytest.importorskip("motioncapture")
    before = set(threading.enumerate())
    with MotionCaptureNeighbours(mock_config(), own_robot_id="r1") as mocap:
        wait_until(lambda: mocap.frames > 0)
        assert any(t.name == "mocap-mock" for t in set(threading.enumerate()) - before)
    assert not any(t.name == "mocap-mock" for t in set(threading.enumerate()) - before)


class NoPose:
    def latest_pose(self) -> None:
        return None


def test_the_agent_wiring_builds_it_from_a_robot_config() -> None:
    pytest.importorskip("motioncapture")
    from onboard.wiring import open_relative_positions

    config = load_agent_config("configs/agents/blimp.yaml")
    config = config.model_copy(update={"relative_positions": mock_config()})
    config = config.model_copy(update={"robot_id": "r2"})
    # Neither the Zenoh session nor the autopilot's pose is used by a motion-capture source.
    with open_relative_positions(config, session=None, own_pose=NoPose()) as source:
        assert isinstance(source, MotionCaptureNeighbours)
        offsets = wait_until(lambda: source.neighbour_offsets(time.monotonic()))
        assert offsets_by_id(offsets) == {"r1": (-3.0, -2.0), "r3": (-4.5, -4.0)}


# --- a scripted connection with an explicit clock ----------------------------------------


class ScriptedMocap:
    """A motioncapture connection whose frames the test hands over, one at a time."""

    def __init__(self, clock: list[float]) -> None:
        self._clock = clock
        self._frames: queue.Queue[tuple[float, dict[str, Any]] | Exception] = queue.Queue()
        self._current: dict[str, Any] = {}

    def push(self, item: tuple[float, dict[str, Any]] | Exception) -> None:
        self._frames.put(item)

    def waitForNextFrame(self) -> None:  # noqa: N802 - the binding's name
        item = self._frames.get()
        if isinstance(item, Exception):
            raise item
        self._clock[0], self._current = item

    @property
    def rigidBodies(self) -> dict[str, Any]:  # noqa: N802 - the binding's name
        return self._current


def body(x: float, y: float, z: float = 0.0) -> SimpleNamespace:
    return SimpleNamespace(position=(x, y, z))


class Scripted:
    """The driver under test, its scripted connection and its clock."""

    def __init__(self, **config: Any) -> None:
        self.clock = [0.0]
        self.connection = ScriptedMocap(self.clock)
        self.connect_calls: list[tuple[str, dict[str, str]]] = []
        self.mocap = MotionCaptureNeighbours(
            MotionCapture.model_validate({"system": "mock", "max_pose_age_s": 0.5, **config}),
            own_robot_id="r1",
            monotonic=lambda: self.clock[0],
            connect=self._connect,
        )

    def _connect(self, system: str, options: dict[str, str]) -> ScriptedMocap:
        self.connect_calls.append((system, options))
        return self.connection

    def frame(self, t_s: float, bodies: dict[str, Any]) -> None:
        """Hand one frame to the reader thread and wait until it has taken it."""
        seen = self.mocap.frames
        self.connection.push((t_s, bodies))
        wait_until(lambda: self.mocap.frames > seen)


@pytest.fixture
def scripted() -> Iterator[Scripted]:
    harness = Scripted()
    with harness.mocap:
        yield harness
        harness.connection.push((harness.clock[0], {}))  # lets the reader see the stop


def test_constructing_connects_to_nothing() -> None:
    harness = Scripted()
    assert harness.connect_calls == []
    assert harness.mocap.latest_pose() is None


def test_a_body_that_leaves_the_frames_is_dropped_after_max_pose_age(scripted: Scripted) -> None:
    mocap = scripted.mocap
    scripted.frame(10.0, {"r1": body(0, 0), "r2": body(1, 1), "r3": body(2, 2)})
    assert [o.robot_id for o in mocap.neighbour_offsets(10.0)] == ["r2", "r3"]
    scripted.frame(10.3, {"r1": body(0, 0), "r2": body(1, 1)})  # r3 occluded
    offsets = mocap.neighbour_offsets(10.3)
    assert [(o.robot_id, o.age_s) for o in offsets] == [("r2", 0.0), ("r3", 10.3 - 10.0)]
    scripted.frame(10.6, {"r1": body(0, 0), "r2": body(1, 1)})
    assert [o.robot_id for o in mocap.neighbour_offsets(10.6)] == ["r2"]  # 0.6 s > 0.5 s


def test_no_offsets_and_no_own_pose_while_the_own_body_is_stale(scripted: Scripted) -> None:
    mocap = scripted.mocap
    scripted.frame(1.0, {"r1": body(0, 0), "r2": body(1, 1)})
    assert mocap.neighbour_offsets(1.0)
    assert mocap.latest_pose() is not None
    scripted.frame(1.6, {"r2": body(1, 1)})  # own body gone for 0.6 s
    assert mocap.neighbour_offsets(1.6) == []
    assert mocap.latest_pose() is None
    assert mocap.visible_ids(1.6) == ["r2"]


def test_own_velocity_is_differenced_over_the_baseline(scripted: Scripted) -> None:
    mocap = scripted.mocap
    assert VELOCITY_BASELINE_S == 0.1
    # ENU: moving north (y) at 1 m/s and west (-x) at 0.5 m/s, a frame every 0.05 s.
    scripted.frame(0.0, {"r1": body(0.0, 0.0)})
    scripted.frame(0.05, {"r1": body(-0.025, 0.05)})
    pose = mocap.latest_pose()
    assert pose is not None
    assert (pose.vn_mps, pose.ve_mps) == (0.0, 0.0)  # 0.05 s is too short a baseline
    scripted.frame(0.1, {"r1": body(-0.05, 0.1)})
    pose = mocap.latest_pose()
    assert pose == Pose2D(north_m=0.1, east_m=-0.05, vn_mps=1.0, ve_mps=-0.5, timestamp_s=0.1)


def test_bodies_with_foreign_names_or_bad_positions_are_refused(scripted: Scripted) -> None:
    mocap = scripted.mocap
    scripted.frame(
        1.0, {"r1": body(0, 0), "lamp/1": body(1, 1), "r2": body(math.nan, 1), "r3": body(1, 2)}
    )
    assert [o.robot_id for o in mocap.neighbour_offsets(1.0)] == ["r3"]
    assert mocap.refusals == {"name": 1, "not_finite": 1}


def test_a_failing_frame_is_counted_and_reading_goes_on(scripted: Scripted) -> None:
    scripted.connection.push(RuntimeError("socket closed"))
    wait_until(lambda: scripted.mocap.refusals["frame"] == 1)
    scripted.frame(2.0, {"r1": body(0, 0), "r2": body(0, 1)})
    assert offsets_by_id(scripted.mocap.neighbour_offsets(2.0)) == {"r2": (1.0, 0.0)}


def test_a_refusing_system_raises_an_error_naming_it() -> None:
    def refuse(system: str, options: dict[str, str]) -> Any:
        raise RuntimeError("Error connecting QTM on address: 10.0.0.9:22222")

    config = MotionCapture(system="qualisys", hostname="10.0.0.9")
    with pytest.raises(MotionCaptureError, match=r"qualisys at 10\.0\.0\.9: Error connecting"):
        MotionCaptureNeighbours(config, own_robot_id="r1", connect=refuse).__enter__()


def test_a_tcp_system_that_does_not_answer_fails_fast_instead_of_freezing() -> None:
    """motioncapture.connect("vicon", ...) blocks holding the GIL until a server answers."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]  # closed again before the driver tries it
    config = MotionCapture(system="vicon", hostname=f"127.0.0.1:{port}")
    started = time.monotonic()
    with pytest.raises(MotionCaptureError, match=f"TCP port {port}"):
        MotionCaptureNeighbours(config, own_robot_id="r1").__enter__()
    assert time.monotonic() - started < 3.0


def test_hostname_and_options_reach_the_connection() -> None:
    calls: list[tuple[str, dict[str, str]]] = []
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(1)
        hostname = f"127.0.0.1:{server.getsockname()[1]}"
        config = MotionCapture(system="vrpn", hostname=hostname, options={"frame_rate": "100"})
        connection = ScriptedMocap([0.0])

        def connect(system: str, options: dict[str, str]) -> ScriptedMocap:
            calls.append((system, options))
            return connection

        mocap = MotionCaptureNeighbours(config, own_robot_id="r1", connect=connect)
        with mocap:
            connection.push((0.0, {}))
    assert calls == [("vrpn", {"frame_rate": "100", "hostname": hostname})]


def test_a_networked_system_needs_a_hostname() -> None:
    with pytest.raises(MotionCaptureError, match="hostname is required"):
        MotionCaptureNeighbours(MotionCapture(system="optitrack"), own_robot_id="r1").__enter__()


def test_frame_conversion_and_host_parsing_by_hand() -> None:
    assert to_north_east((1.0, 2.0, 3.0), "enu") == (2.0, 1.0)
    assert to_north_east((1.0, 2.0, 3.0), "ned") == (1.0, 2.0)
    assert split_host_port("vicon.local", 801) == ("vicon.local", 801)
    assert split_host_port("10.0.0.2:802", 801) == ("10.0.0.2", 802)


@pytest.mark.timeout(150)
def test_importing_the_driver_does_not_load_the_sdk() -> None:
    # A fresh interpreter imports the agent's config and core too: 5 s here, 22 s under load.
    code = "import sys, drivers.mocap; sys.exit('motioncapture' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], check=False, timeout=scaled(120.0))
    assert done.returncode == 0
