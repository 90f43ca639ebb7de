"""The neighbour rules with exact times (PoseBook), the neighbour policies, and the configs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import zenoh
from pydantic import ValidationError

from drivers.zenoh_link.config import (
    ClientSession,
    EmbeddedSession,
    FileSession,
    PeerSession,
    RouterSession,
    ZenohConfig,
    zenoh_json,
)
from drivers.zenoh_link.errors import ZenohLinkError
from drivers.zenoh_link.messages import PoseMessage
from drivers.zenoh_link.neighbours import Extrapolation, Plausibility, PoseBook
from drivers.zenoh_link.policy import (
    AllVisible,
    ExplicitIds,
    KNearest,
    WithinRange,
    select_neighbours,
)
from drivers.zenoh_link.session import open_session
from onboard.config import format_validation_error, load_yaml_mapping
from onboard.interfaces import NeighbourOffset, Pose2D

CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs" / "zenoh"


def pose(
    robot_id: str = "b1", seq: int = 0, north_m: float = 0.0, frame_id: str = "ned"
) -> PoseMessage:
    return PoseMessage(
        robot_id=robot_id,
        seq=seq,
        timestamp_s=0.0,
        wall_time_s=0.0,
        frame_id=frame_id,
        north_m=north_m,
        east_m=0.0,
        vn_mps=0.0,
        ve_mps=0.0,
    )


def book(require_liveliness: bool = False) -> PoseBook:
    return PoseBook(
        own_robot_id="me", frame_id="ned", max_pose_age_s=1.0, require_liveliness=require_liveliness
    )


# -- PoseBook ------------------------------------------------------------------------------
def test_ids_outside_the_roster_are_refused_and_counted() -> None:
    b = PoseBook(
        own_robot_id="me",
        frame_id="ned",
        max_pose_age_s=1.0,
        require_liveliness=True,
        roster=("me", "r1"),
    )
    b.appeared("r1")
    b.appeared("r9")  # an outsider's token
    assert b.offer(pose("r1", 1), 0.0)
    assert not b.offer(pose("r9", 1), 0.0)
    assert b.refusals["unknown_robot"] == 2
    assert b.alive_ids() == frozenset({"r1"})
    assert [held.message.robot_id for held in b.visible(0.1)] == ["r1"]


def test_a_pose_older_than_the_max_age_is_dropped() -> None:
    poses = book()
    assert poses.offer(pose(), received_s=10.0)
    assert [held.message.robot_id for held in poses.visible(11.0)] == ["b1"]
    assert poses.visible(11.001) == []
    assert poses.visible(10.5) == []  # dropped for good, not just hidden


def test_out_of_order_and_duplicate_poses_are_refused() -> None:
    poses = book()
    assert poses.offer(pose(seq=5, north_m=5.0), 10.0)
    assert not poses.offer(pose(seq=4, north_m=4.0), 10.1)
    assert not poses.offer(pose(seq=5, north_m=6.0), 10.1)
    assert poses.refusals["out_of_order"] == 2
    assert poses.visible(10.2)[0].message.north_m == 5.0
    assert poses.offer(pose(seq=6, north_m=6.0), 10.2)


def test_a_restarted_sender_is_accepted_once_its_old_pose_is_stale() -> None:
    poses = book()
    assert poses.offer(pose(seq=900), 10.0)
    assert poses.offer(pose(seq=0, north_m=1.0), 11.5)
    assert poses.visible(11.6)[0].message.seq == 0


def test_poses_in_another_frame_and_our_own_echo_are_not_neighbours() -> None:
    poses = book()
    assert not poses.offer(pose(frame_id="enu"), 0.0)
    assert not poses.offer(pose(robot_id="me"), 0.0)
    assert poses.refusals["frame"] == 1
    assert poses.visible(0.0) == []


def test_with_liveliness_required_only_robots_with_a_token_are_visible() -> None:
    poses = book(require_liveliness=True)
    poses.offer(pose("b1"), 0.0)
    poses.offer(pose("b2"), 0.0)
    poses.appeared("b2")
    assert [held.message.robot_id for held in poses.visible(0.1)] == ["b2"]
    poses.disappeared("b2")
    assert poses.visible(0.1) == []
    poses.appeared("b2")
    assert poses.visible(0.1) == []  # its pose went with its token


def test_offsets_are_neighbour_minus_own_with_receive_age() -> None:
    poses = book()
    poses.offer(pose("b1", north_m=3.0), 10.0)
    (offset,) = poses.offsets_from(Pose2D(1.0, 2.0, 0.0, 0.0, 0.0), now_s=10.25)
    # With the neighbour's own velocity from its pose (for the safety filter).
    assert offset == NeighbourOffset(
        "b1", north_m=2.0, east_m=-2.0, age_s=0.25, vn_mps=0.0, ve_mps=0.0
    )


def moving_pose(vn_mps: float, ve_mps: float = 0.0, sent_wall_s: float = 100.0) -> PoseMessage:
    return PoseMessage(
        robot_id="b1",
        seq=1,
        timestamp_s=0.0,
        wall_time_s=sent_wall_s,
        frame_id="ned",
        north_m=3.0,
        east_m=0.0,
        vn_mps=vn_mps,
        ve_mps=ve_mps,
    )


def carrying_book(max_speed_mps: float = 3.0) -> PoseBook:
    return PoseBook(
        own_robot_id="me",
        frame_id="ned",
        max_pose_age_s=1.0,
        require_liveliness=False,
        plausibility=Plausibility(max_speed_mps=max_speed_mps),
        extrapolation=Extrapolation(max_s=0.5, clock_tolerance_s=0.05),
    )


OWN = Pose2D(0.0, 0.0, 0.0, 0.0, 0.0)


def test_a_pose_is_carried_forward_along_its_velocity_for_its_latency_and_local_age() -> None:
    """Sent at wall 100.0, arrived at 100.08 (80 ms on the network), used 20 ms later: it
    moved 0.3 m/s x 0.1 s since it was measured."""
    poses = carrying_book()
    poses.offer(moving_pose(0.3, -0.1), 10.0, received_wall_s=100.08)
    (offset,) = poses.offsets_from(OWN, now_s=10.02)
    assert offset.north_m == pytest.approx(3.0 + 0.3 * 0.1)
    assert offset.east_m == pytest.approx(-0.1 * 0.1)
    assert offset.age_s == pytest.approx(0.1)


def test_a_sender_whose_clock_reads_ahead_is_carried_by_its_local_age_only(
    caplog: pytest.LogCaptureFixture,
) -> None:
    poses = carrying_book()
    poses.offer(moving_pose(0.3), 10.0, received_wall_s=99.9)  # "sent" 0.1 s from now
    poses.offer(PoseMessage(**{**moving_pose(0.3).__dict__, "seq": 2}), 10.0, 99.9)
    (offset,) = poses.offsets_from(OWN, now_s=10.2)
    assert offset.north_m == pytest.approx(3.0 + 0.3 * 0.2)
    assert offset.age_s == pytest.approx(0.2)
    assert len([r for r in caplog.records if "synchronise" in r.message]) == 1  # once


def test_a_pose_older_than_the_max_age_on_arrival_is_refused_as_stale() -> None:
    """A stalled link's backlog (or a sender whose clock is 2 s behind ours): the pose is
    2 s old when it arrives, older than max_pose_age_s (1 s), and no agent acts on it."""
    poses = carrying_book()
    assert not poses.offer(moving_pose(0.3), 10.0, received_wall_s=102.0)
    assert poses.offsets_from(OWN, now_s=10.0) == []
    assert poses.refusal_counts() == {"stale_on_arrival": 1}
    assert poses.offer(moving_pose(0.3), 10.0, received_wall_s=100.9)  # 0.9 s: still usable


def test_a_lying_velocity_moves_a_pose_no_further_than_the_plausible_speed_for_max_s() -> None:
    poses = carrying_book(max_speed_mps=1.0)
    poses.offer(moving_pose(30.0, 40.0), 10.0, received_wall_s=100.5)  # 50 m/s, 0.5 s late
    (offset,) = poses.offsets_from(OWN, now_s=10.9)  # 1.4 s old in all
    assert offset.north_m == pytest.approx(3.0 + 0.6 * 1.0 * 0.5)
    assert offset.east_m == pytest.approx(0.8 * 1.0 * 0.5)


def test_without_compensation_a_pose_is_used_as_received() -> None:
    poses = book()
    poses.offer(moving_pose(0.3), 10.0, received_wall_s=100.08)
    (offset,) = poses.offsets_from(OWN, now_s=10.02)
    assert offset.north_m == 3.0
    assert offset.age_s == pytest.approx(0.02)


# -- policies ------------------------------------------------------------------------------


def offset(robot_id: str, north_m: float, east_m: float = 0.0) -> NeighbourOffset:
    return NeighbourOffset(robot_id, north_m, east_m, age_s=0.0)


CANDIDATES = [offset("c", 3.0), offset("a", 0.0, -2.0), offset("d", 4.0, 3.0), offset("b", 1.0)]


def ids(offsets: list[NeighbourOffset]) -> list[str]:
    return [o.robot_id for o in offsets]


def test_all_visible_returns_everyone_by_id() -> None:
    assert ids(select_neighbours(CANDIDATES, AllVisible())) == ["a", "b", "c", "d"]


def test_k_nearest_takes_the_closest_with_ties_by_id() -> None:
    assert ids(select_neighbours(CANDIDATES, KNearest(k=2))) == ["b", "a"]
    tied = [offset("z", 1.0), offset("y", -1.0), offset("x", 0.0, 1.0)]
    assert ids(select_neighbours(tied, KNearest(k=2))) == ["x", "y"]
    assert ids(select_neighbours(CANDIDATES, KNearest(k=9, max_range_m=3.0))) == ["b", "a", "c"]


def test_within_range_is_a_closed_disc() -> None:
    assert ids(select_neighbours(CANDIDATES, WithinRange(range_m=3.0))) == ["a", "b", "c"]


def test_explicit_ids_keep_only_the_listed_robots_that_are_visible() -> None:
    assert ids(select_neighbours(CANDIDATES, ExplicitIds(robot_ids=("d", "b", "q")))) == ["b", "d"]


@pytest.mark.parametrize(
    "bad",
    [
        {"kind": "k_nearest", "k": 0},
        {"kind": "within_range"},
        {"kind": "explicit", "robot_ids": ["a/b"]},
    ],
)
def test_bad_policies_are_refused_at_load(bad: dict[str, object]) -> None:
    from pydantic import TypeAdapter

    from drivers.zenoh_link.policy import NeighbourPolicy

    with pytest.raises(ValidationError):
        TypeAdapter(NeighbourPolicy).validate_python(bad)


# -- configs -------------------------------------------------------------------------------


@pytest.mark.parametrize("path", sorted(CONFIG_DIR.glob("*.yaml")), ids=lambda p: p.name)
def test_every_example_zenoh_yaml_loads_and_makes_a_zenoh_config(path: Path) -> None:
    config = ZenohConfig.model_validate(load_yaml_mapping(path))
    if not isinstance(config.session, FileSession):
        document = zenoh_json(config.session, block_timeout_s=config.block_timeout_s)
        zenoh.Config.from_json5(json.dumps(document))


@pytest.mark.parametrize("path", sorted(CONFIG_DIR.glob("*.json5")), ids=lambda p: p.name)
def test_every_example_zenoh_json5_is_read_by_zenoh(path: Path) -> None:
    assert zenoh.Config.from_file(str(path)).get_json("mode") in ('"peer"', '"router"')
    assert FileSession(path=path).path == path


@pytest.mark.parametrize(
    ("document", "key"),
    [
        ({"swarm_id": "a/b"}, "swarm_id"),
        (
            {"session": {"kind": "embedded", "rendezvous_port": 0}},
            "session.embedded.rendezvous_port",
        ),
        ({"session": {"kind": "client", "connect": []}}, "session.client.connect"),
        ({"session": {"kind": "peer", "connect": ["127.0.0.1:7447"]}}, "session.peer.connect"),
        ({"session": {"kind": "peer"}}, "session.peer"),
        ({"session": {"kind": "file", "path": "/no/such.json5"}}, "session.file.path"),
        ({"session": {"kind": "mesh"}}, "session"),
        ({"sesion": {}}, "sesion"),
    ],
)
def test_bad_zenoh_configs_name_the_key(document: dict[str, object], key: str) -> None:
    with pytest.raises(ValidationError) as caught:
        ZenohConfig.model_validate(document)
    assert any(line.startswith(key) for line in format_validation_error(caught.value))


def _free_port() -> int:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


@pytest.mark.slow
def test_a_client_reaches_a_router_and_fails_at_once_without_one() -> None:
    port = _free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    client = ZenohConfig(session=ClientSession(connect=(endpoint,)))
    with pytest.raises(ZenohLinkError) as caught:
        open_session(client)
    assert caught.value.endpoint == endpoint
    router = ZenohConfig(session=RouterSession(listen=(endpoint,)))
    with open_session(router), open_session(client) as session:
        assert session.info.routers_zid()


def test_peer_and_file_sessions_open_on_loopback(tmp_path: Path) -> None:
    port = _free_port()
    peer = ZenohConfig(session=PeerSession(listen=(f"tcp/127.0.0.1:{port}",), gossip=False))
    raw = tmp_path / "peer.json5"
    raw.write_text(
        json.dumps(
            {
                "mode": "peer",
                "connect": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
                "scouting": {"multicast": {"enabled": False}},
            }
        )
    )
    with open_session(peer) as listener, open_session(ZenohConfig(session=FileSession(path=raw))):
        assert listener.info.peers_zid()


def test_a_broken_zenoh_file_is_a_link_error(tmp_path: Path) -> None:
    raw = tmp_path / "broken.json5"
    raw.write_text("{ mode: ")
    with pytest.raises(ZenohLinkError):
        open_session(ZenohConfig(session=FileSession(path=raw)))


def test_embedded_session_default_is_the_zenoh_section_default() -> None:
    assert ZenohConfig().session == EmbeddedSession()


@pytest.mark.slow
def test_a_rendezvous_held_by_something_else_is_a_clear_error() -> None:
    """A listener that accepts and never speaks Zenoh: the open fails naming the port
    (tests/drivers/test_zenoh_not_zenoh.py times it), never a process alone for good."""
    import socket

    squatter = socket.socket()
    try:
        squatter.bind(("127.0.0.1", 0))
        squatter.listen()
        port = int(squatter.getsockname()[1])
        config = ZenohConfig(session=EmbeddedSession(rendezvous_port=port))
        with pytest.raises(
            ZenohLinkError,
            match=f"127.0.0.1:{port} accepts connections but does not answer as Zenoh",
        ):
            open_session(config)
    finally:
        squatter.close()
