"""Firmware behaviour as strategy classes: one chosen per profile, and nowhere else by name."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from drivers.mavlink.profiles import PROFILES, AutopilotProfile, profile_by_name
from sim_hil.sitl_vehicle import firmware
from sim_hil.sitl_vehicle.firmware import (
    ArduBlimpBehaviour,
    ArduCopterBehaviour,
    ArduPilotBehaviour,
    ArduRoverBehaviour,
    FirmwareBehaviour,
    Px4Behaviour,
    behaviour_for,
)

EXPECTED = {
    "ardupilot_rover": ArduRoverBehaviour,
    "ardupilot_copter": ArduCopterBehaviour,
    "ardupilot_blimp": ArduBlimpBehaviour,
    "px4": Px4Behaviour,
}
SITL_VEHICLE = Path(firmware.__file__).parent


def test_every_profile_has_an_expected_behaviour() -> None:
    assert set(EXPECTED) == set(PROFILES)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_behaviour_for_picks_the_firmware_class(name: str) -> None:
    profile = profile_by_name(name)
    behaviour = behaviour_for(profile)
    assert type(behaviour) is EXPECTED[name]
    assert behaviour.profile is profile
    assert isinstance(behaviour, ArduPilotBehaviour) == name.startswith("ardupilot_")
    # The class facts agree with the profile's modes.
    assert behaviour.initial_mode in profile.modes
    assert behaviour.not_armable_modes <= set(profile.modes)


def test_behaviour_for_refuses_an_unknown_profile() -> None:
    stranger = AutopilotProfile(**{**vars(profile_by_name("px4")), "name": "nuttx_custom"})
    with pytest.raises(KeyError, match="nuttx_custom"):
        behaviour_for(stranger)


def test_px4_and_ardupilot_answer_differently() -> None:
    px4 = behaviour_for(profile_by_name("px4"))
    copter = behaviour_for(profile_by_name("ardupilot_copter"))
    assert px4.unknown_mode_text(7) == "Unknown mode"
    assert copter.unknown_mode_text(7) == "Unknown mode 7"
    assert (px4.prearm_prefix, copter.prearm_prefix) == ("Preflight Fail: ", "PreArm: ")
    assert px4.needs_offboard_signal
    assert not copter.needs_offboard_signal
    assert px4.bytewise_parameters
    assert not copter.bytewise_parameters
    assert (px4.land_mode, px4.return_mode) == ("AUTO_LAND", "AUTO_RTL")
    assert not px4.has_gcs_failsafe
    assert copter.has_gcs_failsafe
    assert behaviour_for(profile_by_name("ardupilot_blimp")).gcs_failsafe_mode is None


def test_parameter_tables_carry_the_profiles_defaults() -> None:
    for name in EXPECTED:
        profile = profile_by_name(name)
        table = behaviour_for(profile).parameter_table(1, 255)
        for parameter, value in profile.parameters.items():
            assert table.get(parameter, -1.0) == value, (name, parameter)


# A comparison with a firmware's name, or the old PX4 test: only firmware.py may branch so.
_NAME_BRANCH = re.compile(
    r"is_px4|profile\.name\s*[!=]=|profile_name\s*[!=]=|[!=]=\s*\"(?:px4|ardupilot_\w+)\""
    r"|MAV_AUTOPILOT_PX4"
)


def test_only_firmware_py_compares_profile_names() -> None:
    sources = sorted(SITL_VEHICLE.glob("*.py"))
    assert len(sources) > 10
    offenders = [
        f"{path.name}:{number}: {line.strip()}"
        for path in sources
        if path.name != "firmware.py"
        for number, line in enumerate(path.read_text().splitlines(), start=1)
        if _NAME_BRANCH.search(line)
    ]
    assert offenders == []


def test_firmware_py_is_where_the_names_are() -> None:
    source = (SITL_VEHICLE / "firmware.py").read_text()
    for name in EXPECTED:
        assert f'"{name}"' in source
    assert issubclass(Px4Behaviour, FirmwareBehaviour)
