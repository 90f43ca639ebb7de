"""MAVLink 2 signing between two pymavlink codecs on loopback: accepted, rejected, counted."""

from __future__ import annotations

import os
import select
import time

import pytest
from waiting import scaled

from drivers.mavlink import wire
from drivers.mavlink.transport import open_transport, parse_connection

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))


class Endpoint:
    """A codec on a UDP transport, as the driver and a vehicle each have."""

    def __init__(self, connection: str, system_id: int, key: bytes | None, allow=()):
        self.transport = open_transport(parse_connection(connection))
        self.codec, sink = wire.new_codec(system_id, 1)
        sink.write_frame = self.transport.write
        if key is not None:
            wire.enable_signing(self.codec, key, link_id=1, allow_unsigned_ids=allow)

    def receive(self, timeout_s: float = 2.0) -> list:
        deadline = time.monotonic() + scaled(timeout_s)
        while time.monotonic() < deadline:
            select.select([self.transport.fileno()], [], [], 0.05)
            data = self.transport.read()
            if data:
                return self.codec.parse_buffer(data) or []
        raise AssertionError("nothing arrived")

    def close(self) -> None:
        self.transport.close()


@pytest.fixture
def pair():
    made: list[Endpoint] = []

    def make(receiver_key, sender_key, allow=()):
        receiver = Endpoint("udpin:127.0.0.1:0", 1, receiver_key, allow)
        sender = Endpoint(f"udpout:127.0.0.1:{receiver.transport.local_port}", 255, sender_key)
        made.extend([receiver, sender])
        return receiver, sender

    yield make
    for endpoint in made:
        endpoint.close()


def _heartbeat(codec) -> None:
    codec.heartbeat_send(18, 8, 0, 0, 4)


def test_codec_is_mavlink2_whatever_the_environment_says():
    assert os.environ["MAVLINK20"] == "1"
    codec, _sink = wire.new_codec(1, 1)
    frame = codec.heartbeat_encode(18, 8, 0, 0, 4).pack(codec)
    assert frame[0] == wire.MAVLINK2_MAGIC
    assert wire.mavutil().mavlink.WIRE_PROTOCOL_VERSION == "2.0"


def test_signed_frames_with_the_same_key_are_accepted(pair):
    receiver, sender = pair(KEY, KEY)
    _heartbeat(sender.codec)
    (message,) = receiver.receive()
    assert message.get_type() == "HEARTBEAT"
    assert message.get_signed()
    assert receiver.codec.signing.goodsig_count == 1


def test_wrong_key_is_rejected_as_a_bad_signature(pair):
    receiver, sender = pair(KEY, OTHER_KEY)
    _heartbeat(sender.codec)
    (message,) = receiver.receive()
    assert wire.is_signature_rejection(message)
    assert wire.frame_was_signed(message)
    assert receiver.codec.signing.badsig_count == 1


def test_unsigned_frames_are_rejected_when_signing_is_on(pair):
    receiver, sender = pair(KEY, None)
    _heartbeat(sender.codec)
    (message,) = receiver.receive()
    assert wire.is_signature_rejection(message)
    assert not wire.frame_was_signed(message)
    assert receiver.codec.signing.reject_count == 1


def test_listed_messages_may_arrive_unsigned(pair):
    receiver, sender = pair(KEY, None, allow=[wire.message_id("RADIO_STATUS")])
    sender.codec.radio_status_send(200, 190, 100, 90, 80, 0, 0)
    (message,) = receiver.receive()
    assert message.get_type() == "RADIO_STATUS"
    _heartbeat(sender.codec)
    assert wire.is_signature_rejection(receiver.receive()[0])


def test_replayed_frame_is_rejected(pair):
    receiver, sender = pair(KEY, KEY)
    frame = sender.codec.heartbeat_encode(18, 8, 0, 0, 4).pack(sender.codec)
    sender.transport.write(frame)
    assert receiver.receive()[0].get_type() == "HEARTBEAT"
    sender.transport.write(frame)  # same timestamp again: a replay
    assert wire.is_signature_rejection(receiver.receive()[0])


def test_signing_timestamp_counts_10_us_since_2015():
    assert wire.signing_timestamp(wire.SIGNING_EPOCH_UNIX_S + 1.0) == 100_000
    assert wire.signing_timestamp(0.0) == 0
