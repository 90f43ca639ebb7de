"""The smbus2 boundary: lazy import, clear errors without I2C, the plain-read adapter."""

from __future__ import annotations

import subprocess
import sys

import pytest
from fake_i2c import FakeClock
from waiting import scaled

from drivers.light.bus import SMBus2Bus, open_i2c_bus
from drivers.light.config import parse_light_sensor_config
from drivers.light.errors import BusUnavailableError
from drivers.light.factory import open_light_sensor


class _RecordingSMBus:
    def __init__(self) -> None:
        self.calls: list[tuple[str, tuple[object, ...]]] = []
        self.closed = False

    def i2c_rdwr(self, *messages: object) -> None:
        self.calls.append(("i2c_rdwr", messages))

    def read_i2c_block_data(self, address: int, register: int, length: int) -> list[int]:
        self.calls.append(("read_i2c_block_data", (address, register, length)))
        return [1, 2][:length]

    def close(self) -> None:
        self.closed = True


class _Message:
    """Stands in for smbus2.i2c_msg: the bytes read are filled in by i2c_rdwr."""

    def __init__(self, address: int, length: int) -> None:
        self.address, self.length = address, length

    def __iter__(self):
        return iter([0x12, 0x34][: self.length])


def test_plain_read_goes_through_i2c_rdwr_with_a_read_message() -> None:
    smbus = _RecordingSMBus()
    with SMBus2Bus(smbus, _Message) as bus:
        assert bus.read_bytes(0x23, 2) == b"\x12\x34"
        assert bus.read_i2c_block_data(0x48, 0x00, 2) == [1, 2]
    (name, (message,)), _ = smbus.calls
    assert name == "i2c_rdwr"
    assert (message.address, message.length) == (0x23, 2)
    assert smbus.closed


def test_plain_read_with_real_smbus2_messages() -> None:
    smbus2 = pytest.importorskip("smbus2")
    smbus = _RecordingSMBus()
    bus = SMBus2Bus(smbus, smbus2.i2c_msg.read)
    assert bus.read_bytes(0x23, 2) == b"\x00\x00"  # nothing filled the buffer in
    (_, (message,)) = smbus.calls[0]
    assert (message.addr, message.len, message.flags & 0x0001) == (0x23, 2, 1)  # I2C_M_RD


def test_a_machine_without_smbus2_gets_a_bus_error_with_the_install_hint(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setitem(sys.modules, "smbus2", None)  # import smbus2 now raises ImportError
    with pytest.raises(BusUnavailableError, match=r"smbus2 is not installed.*\.\[robot\]"):
        open_i2c_bus(1)


def test_a_missing_bus_device_is_a_bus_error_naming_it() -> None:
    pytest.importorskip("smbus2")
    with pytest.raises(BusUnavailableError, match="/dev/i2c-97"):
        open_i2c_bus(97)


def test_factory_without_a_bus_opens_the_configured_one() -> None:
    pytest.importorskip("smbus2")
    config = parse_light_sensor_config({"kind": "tsl2591", "bus": 97})
    with pytest.raises(BusUnavailableError) as raised:
        open_light_sensor(config, FakeClock())
    assert raised.value.bus == 97


def test_importing_the_drivers_does_not_import_smbus2() -> None:
    # A fresh interpreter: this process may already hold smbus2 from another test.
    probe = "import sys, drivers.light, drivers.light.cli; print('smbus2' in sys.modules)"
    result = subprocess.run(
        [sys.executable, "-c", probe],
        capture_output=True,
        text=True,
        check=True,
        timeout=scaled(60.0),
    )
    assert result.stdout.strip() == "False"
