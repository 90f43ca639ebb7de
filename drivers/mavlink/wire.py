"""MAVLink 2 on the wire: the codec the driver packs and parses with, and signing set-up.

pymavlink picks its wire protocol from the MAVLINK20 environment variable when mavutil is
first imported, and falls back to MAVLink 1 framing without it; MAVLink 1 cannot be signed
and truncates nothing but drops extension fields. The choice must not depend on how the user
started Python, so this module makes it in code: it sets MAVLINK20 before anything here can
import mavutil (for any other pymavlink user in the process) and imports the v20 dialect
module directly, which is MAVLink 2 whatever the environment says. ``mavutil()`` hands other
code (tests, tools) the mavutil module with that dialect selected.

Signing (MAVLink 2 message signing, https://mavlink.io/en/guide/message_signing.html): a
32-byte secret key; every outgoing frame carries a 48-bit timestamp (10 µs units since
2015-01-01) and a truncated SHA-256 over key, header, payload and timestamp. Incoming frames
that are unsigned, wrongly signed or replayed raise inside pymavlink's parser and come out
as BAD_DATA with reason 'Invalid signature' (pymavlink dialects/v20/*.py decode); the
driver counts those and logs them. Message ids listed in ``allow_unsigned_ids`` (e.g.
RADIO_STATUS from a SiK radio, which cannot sign) are accepted unsigned, as ArduPilot does.
"""

from __future__ import annotations

import hashlib
import os
import time
from collections.abc import Callable, Iterable
from types import ModuleType
from typing import Any

# Set before any import of mavutil in this process, so that it too speaks MAVLink 2.
os.environ["MAVLINK20"] = "1"

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from drivers.mavlink.errors import SigningKeyError

DIALECT = "ardupilotmega"
SIGNING_KEY_BYTES = 32
SIGNING_EPOCH_UNIX_S = 1420070400  # 2015-01-01T00:00:00Z, MAVLink's signing epoch
MAVLINK2_MAGIC = 0xFD
MAVLINK_IFLAG_SIGNED = 0x01

Codec = Any
"""A pymavlink MAVLink object (v20 dialect); pymavlink ships no type information for it."""
Message = Any
"""A decoded pymavlink MAVLink_message."""


def mavutil() -> ModuleType:
    """pymavlink.mavutil with the MAVLink 2 ardupilotmega dialect selected."""
    from pymavlink import mavutil as module

    module.set_dialect(DIALECT)
    if module.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
        raise RuntimeError("pymavlink did not select MAVLink 2 although MAVLINK20 is set")
    return module


class FrameSink:
    """Where the codec's send() writes: the current transport, swapped on reconnection."""

    def __init__(self) -> None:
        self.write_frame: Callable[[bytes], None] | None = None

    def write(self, frame: bytes) -> None:
        if self.write_frame is not None:
            self.write_frame(bytes(frame))


def new_codec(system_id: int, component_id: int) -> tuple[Codec, FrameSink]:
    """A MAVLink 2 codec sending as (system_id, component_id), and the sink it writes to.

    The codec outlives reconnections (its sequence numbers and signing timestamps must keep
    increasing), so the transport is plugged into the sink, not into the codec.
    """
    sink = FrameSink()
    codec = mavlink2.MAVLink(sink, srcSystem=system_id, srcComponent=component_id)
    codec.robust_parsing = True  # malformed input becomes BAD_DATA, never an exception
    if mavlink2.WIRE_PROTOCOL_VERSION != "2.0":
        raise RuntimeError("the v20 dialect module is not MAVLink 2")
    return codec, sink


def signing_key_from_hex(text: str, source: str = "config") -> bytes:
    """A 32-byte key written as 64 hexadecimal digits."""
    cleaned = text.strip()
    try:
        key = bytes.fromhex(cleaned)
    except ValueError:
        raise SigningKeyError(source, "not hexadecimal") from None
    if len(key) != SIGNING_KEY_BYTES:
        raise SigningKeyError(source, f"{len(key)} bytes, need {SIGNING_KEY_BYTES} (64 hex digits)")
    return key


def signing_key_from_passphrase(passphrase: str) -> bytes:
    """SHA-256 of a passphrase: the key MAVProxy's and Mission Planner's 'signing setup' make."""
    if not passphrase:
        raise SigningKeyError("passphrase", "empty passphrase")
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def signing_key_from_file(path: str) -> bytes:
    """A key file: 32 raw bytes, or 64 hex digits (whitespace ignored)."""
    try:
        with open(path, "rb") as handle:
            content = handle.read()
    except OSError as exc:
        raise SigningKeyError(path, f"cannot read: {exc.strerror or exc}") from exc
    if len(content) == SIGNING_KEY_BYTES:
        return content
    try:
        text = content.decode("ascii")
    except UnicodeDecodeError:
        raise SigningKeyError(path, f"{len(content)} bytes: neither 32 raw bytes nor hex") from None
    return signing_key_from_hex(text, source=path)


def signing_timestamp(unix_time_s: float) -> int:
    """MAVLink signing timestamp (10 µs since 2015-01-01) for a wall-clock time."""
    return int(max(0.0, unix_time_s - SIGNING_EPOCH_UNIX_S) * 100_000)


def enable_signing(
    codec: Codec,
    key: bytes,
    link_id: int,
    allow_unsigned_ids: Iterable[int] = (),
    wall_time_s: Callable[[], float] = time.time,
) -> None:
    """Sign everything the codec sends and reject incoming frames not signed with key."""
    if len(key) != SIGNING_KEY_BYTES:
        raise SigningKeyError("enable_signing", f"{len(key)} bytes, need {SIGNING_KEY_BYTES}")
    allowed = frozenset(allow_unsigned_ids)

    def allow_unsigned(_codec: Codec, message_id: int) -> bool:
        return message_id in allowed

    codec.signing.secret_key = key
    codec.signing.sign_outgoing = True
    codec.signing.link_id = link_id
    codec.signing.timestamp = signing_timestamp(wall_time_s())
    # pymavlink accepts unsigned frames only if the callback says so; with a callback that
    # answers False it also counts them (signing.reject_count).
    codec.signing.allow_unsigned_callback = allow_unsigned


def is_signature_rejection(message: Message) -> bool:
    """True for the BAD_DATA pymavlink produces when a frame fails the signature check."""
    return message.get_type() == "BAD_DATA" and "signature" in str(message.reason).lower()


def frame_was_signed(message: Message) -> bool:
    """For a rejected frame: did it carry a signature at all (wrong key) or none (unsigned)?"""
    data = bytes(message.data)
    return len(data) > 2 and data[0] == MAVLINK2_MAGIC and bool(data[2] & MAVLINK_IFLAG_SIGNED)


def message_id(name: str) -> int:
    """The numeric id of a message name such as 'RADIO_STATUS'; KeyError if unknown."""
    constant = f"MAVLINK_MSG_ID_{name.upper()}"
    if not hasattr(mavlink2, constant):
        raise KeyError(f"unknown MAVLink message {name!r}")
    return int(getattr(mavlink2, constant))


def enum_name(enum: str, value: int) -> str:
    """The name of a MAVLink enum value (e.g. MAV_RESULT 4 -> MAV_RESULT_FAILED)."""
    entry = mavlink2.enums.get(enum, {}).get(value)
    return str(entry.name) if entry is not None else f"{enum}({value})"
