"""Robot configs: every example loads; a bad key is named; kinds select implementations."""

from pathlib import Path

import pytest

from onboard.agent_config import load_agent_config, parse_agent_config
from onboard.config import ConfigError, ControllerConfig, validate_document

EXAMPLES = sorted(Path("configs/agents").glob("*.yaml"))


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_example_agent_configs_load(path: Path) -> None:
    config = load_agent_config(path)
    assert config.controller.core_params().k1 > 0
    assert config.light_sensor.kind in {"bh1750", "tsl2591", "ads1115_photodiode"}


def test_there_is_an_example_for_a_blimp_and_a_ground_robot() -> None:
    kinds = {load_agent_config(p).vehicle_kind for p in EXAMPLES}
    assert {"blimp", "ground_robot"} <= kinds


def minimal(**changes: object) -> dict[str, object]:
    doc: dict[str, object] = {
        "robot_id": "r1",
        "autopilot": {
            "kind": "mavlink",
            "connection": "udpout:127.0.0.1:14550",
            "profile": "ardupilot_rover",
        },
        "light_sensor": {"kind": "simulated", "field": {"kind": "convex"}},
        "zenoh": {"security": {"kind": "none"}},
    }
    doc.update(changes)
    return doc


def test_a_robot_config_must_say_how_its_network_is_secured() -> None:
    with pytest.raises(
        ConfigError,
        match=r"zenoh: .*security: say how the swarm network is "
        r"secured.*\{kind: none\} for an open network",
    ):
        parse_agent_config(minimal(zenoh={"swarm_id": "lab"}))
    assert parse_agent_config(minimal()).zenoh.security.kind == "none"


def test_simulated_sensor_kind_is_validated_by_the_simulator_schema() -> None:
    config = parse_agent_config(minimal())
    assert type(config.light_sensor).__name__ == "SimulatedLightSensorConfig"
    with pytest.raises(ConfigError, match="light_sensor"):
        parse_agent_config(minimal(light_sensor={"kind": "simulated", "field": {"kind": "x"}}))


@pytest.mark.parametrize(
    ("changes", "key"),
    [
        ({"robot_id": "has space"}, "robot_id"),
        ({"initial_heading": [0, 0]}, "initial_heading"),
        ({"rates": {"control_hz": -1}}, "rates.control_hz"),
        ({"light_sensor": {"kind": "bh1750", "bus": 1, "adress": 35}}, "light_sensor"),
        ({"start": {"trigger": "mode"}}, "start"),
        (
            {
                "autopilot": {
                    "kind": "mavlink",
                    "connection": "carrier-pigeon",
                    "profile": "ardupilot_rover",
                }
            },
            "autopilot.connection",
        ),
        ({"controler": {}}, "controler"),
    ],
)
def test_bad_config_names_the_key(changes: dict[str, object], key: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_agent_config(minimal(**changes))
    assert any(p.startswith(key) for p in info.value.problems), info.value.problems


@pytest.mark.parametrize(
    ("changes", "problem"),
    [
        # The tagged union's member (source_seeking, kalman, bh1750...) is
        # not a key: the path is the one written in the file.
        (
            {"controller": {"mission": {"kind": "source_seeking", "k2": 0.5}}},
            "controller.mission.k2: unknown key",
        ),
        (
            {"controller": {"mission": {"kind": "level_curve"}}},
            "controller.mission.z_desired: required key is missing",
        ),
        (
            {"controller": {"filter": {"kind": "kalman", "gate_sigma": -1}}},
            "controller.filter.gate_sigma: Input should be greater than 0",
        ),
        (
            {"controller": {"mission": {"kind": "seek"}}},
            "controller.mission.kind: Input tag 'seek' found using 'kind' does not match",
        ),
        ({"controller": {"mission": {"k1": 2.0}}}, "controller.mission.kind: required key"),
        # Our validators' messages, without pydantic's "Value error, " in front.
        (
            {"controller": {"formation": {"axes": ["q", "q"]}}},
            "controller.formation: axes must name q, n or both, each once",
        ),
        (
            {"light_sensor": {"kind": "bh1750", "bus": 1, "adress": 35}},
            "light_sensor.adress: unknown key",
        ),
    ],
)
def test_problems_name_the_key_path_written_in_the_file(
    changes: dict[str, object], problem: str
) -> None:
    with pytest.raises(ConfigError) as info:
        parse_agent_config(minimal(**changes))
    assert any(p.startswith(problem) for p in info.value.problems), info.value.problems
    assert not any("Value error" in p for p in info.value.problems), info.value.problems


def test_a_problem_with_the_whole_document_says_so() -> None:
    with pytest.raises(ConfigError) as info:
        validate_document(ControllerConfig, [1, 2], "controller.yaml")  # type: ignore[arg-type]
    (problem,) = info.value.problems
    assert problem.startswith("the whole document: Input should be a valid dictionary")
