"""The MAVLink microservices the vehicle answers minimally: mission, MAVFTP, time sync.

Ground software runs these at connect and waits on them, so silence would stall it:
- Mission protocol: QGroundControl and MAVProxy download the mission, fence and rally
  lists. The SITL vehicle flies no mission and has no rally points: MISSION_COUNT 0 of the
  type asked for; uploads are refused with MISSION_ACK UNSUPPORTED, a clear with
  MISSION_ACK ACCEPTED. The fence of a Copter or Rover is real (sim_hil.sitl_vehicle.fence);
  Blimp and PX4 vehicles answer fence requests here, as empty.
- MAVFTP (FILE_TRANSFER_PROTOCOL): MAVProxy fetches parameters over FTP first
  (@PARAM/param.pck) and falls back to PARAM_REQUEST_LIST only after a NAK. Every request is
  NAKed (FileNotFound for opens and listings, UnknownCommand otherwise) except the session
  resets, which are ACKed; the reply's seq is the request's plus one, as the protocol asks.
- TIMESYNC: a request (tc1 = 0) is answered with our clock in tc1 and the request's ts1.
"""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_hil.sitl_vehicle.transport import MavlinkMessage

MAV_MISSION_ACCEPTED = 0
MAV_MISSION_UNSUPPORTED = 3

FTP_OP_TERMINATE_SESSION = 1
FTP_OP_RESET_SESSIONS = 2
FTP_OP_LIST_DIRECTORY = 3
FTP_OP_OPEN_FILE_RO = 4
FTP_OP_LIST_DIRECTORY_WITH_TIME = 16
FTP_OP_ACK = 128
FTP_OP_NAK = 129
FTP_ERR_UNKNOWN_COMMAND = 7
FTP_ERR_FILE_NOT_FOUND = 10
_FTP_HEADER = struct.Struct("<HBBBBBBI")
FTP_PAYLOAD_BYTES = 251


def mission_reply(message: MavlinkMessage) -> MavlinkMessage | None:
    """The answer to a mission-protocol message, None for those that need none."""
    kind = message.get_type()
    sender_system, sender_component = message.get_srcSystem(), message.get_srcComponent()
    mission_type = int(getattr(message, "mission_type", 0))
    if kind == "MISSION_REQUEST_LIST":
        return mavlink2.MAVLink_mission_count_message(
            sender_system, sender_component, 0, mission_type
        )
    if kind == "MISSION_COUNT":
        result = MAV_MISSION_ACCEPTED if message.count == 0 else MAV_MISSION_UNSUPPORTED
        return mavlink2.MAVLink_mission_ack_message(
            sender_system, sender_component, result, mission_type
        )
    if kind == "MISSION_CLEAR_ALL":
        return mavlink2.MAVLink_mission_ack_message(
            sender_system, sender_component, MAV_MISSION_ACCEPTED, mission_type
        )
    return None


def ftp_reply(message: MavlinkMessage) -> MavlinkMessage | None:
    """The NAK (or, for session resets, ACK) to a FILE_TRANSFER_PROTOCOL request."""
    payload = bytes(message.payload)
    if len(payload) < _FTP_HEADER.size:
        return None
    seq, session, opcode, _size, _req, _burst, _pad, _offset = _FTP_HEADER.unpack_from(payload)
    if opcode in (FTP_OP_ACK, FTP_OP_NAK):
        return None  # a reply from some other server on the link, not a request
    if opcode in (FTP_OP_TERMINATE_SESSION, FTP_OP_RESET_SESSIONS):
        reply_opcode, data = FTP_OP_ACK, b""
    elif opcode in (FTP_OP_OPEN_FILE_RO, FTP_OP_LIST_DIRECTORY, FTP_OP_LIST_DIRECTORY_WITH_TIME):
        reply_opcode, data = FTP_OP_NAK, bytes([FTP_ERR_FILE_NOT_FOUND])
    else:
        reply_opcode, data = FTP_OP_NAK, bytes([FTP_ERR_UNKNOWN_COMMAND])
    header = _FTP_HEADER.pack((seq + 1) & 0xFFFF, session, reply_opcode, len(data), opcode, 0, 0, 0)
    body = (header + data).ljust(FTP_PAYLOAD_BYTES, b"\0")
    return mavlink2.MAVLink_file_transfer_protocol_message(
        0, message.get_srcSystem(), message.get_srcComponent(), list(body)
    )


def timesync_reply(message: MavlinkMessage, now_ns: int) -> MavlinkMessage | None:
    """TIMESYNC request (tc1 = 0) -> our time in tc1, the request's ts1 echoed."""
    if message.tc1 != 0:
        return None
    return mavlink2.MAVLink_timesync_message(now_ns, message.ts1)
