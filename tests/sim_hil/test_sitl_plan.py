"""Every shipped scenario plans for process mode: what `swarm sitl` would start, built and
validated without starting it. The scenario loads as the command loads it (a baseline
strategy is refused there), the run's credentials are issued, each robot's agent config
validates after the YAML round trip the runner makes, the vehicles' fleet builds from its
own YAML, and the ground station's arguments and attach file are written. A real short run
of every scenario used to prove the same, at 20 s a scenario; what only a real run shows is
proven by the process-mode tests of test_swarm_sitl.py (four robots, ten, twenty, mixed
kinds, ground robots, level curves, router mode, external vehicles)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import yaml

from drivers.zenoh_link.config import ZenohConfig
from onboard.agent_config import parse_agent_config
from sim_hil.sitl.cli import load_for_processes
from sim_hil.sitl.plan import agent_config_for, plan_swarm, zenoh_sessions
from sim_hil.sitl.runner import gcs_safety_args, run_security, write_attach_config
from sim_hil.sitl_vehicle import SitlFleet, SitlFleetConfig

SCENARIOS = sorted((Path(__file__).parents[2] / "configs" / "scenarios").glob("*.yaml"))


def test_the_shipped_scenarios_are_all_here() -> None:
    assert {"blimp_room", "mixed_room", "sim2_right", "lct7_left"} <= {p.stem for p in SCENARIOS}


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_every_scenario_plans_for_process_mode(tmp_path: Path, path: Path) -> None:
    scenario = load_for_processes(path, [])
    count = scenario.swarm.count
    security = run_security(scenario, tmp_path, "sitl")
    plan = plan_swarm(
        scenario,
        swarm_id="sitl",
        zenoh_port=7447,
        blackbox_dir=str(tmp_path / "blackbox"),
        security=security,
    )
    assert len(plan.robot_ids) == len(plan.agent_documents) == count
    assert plan.fleet is not None
    assert len(plan.fleet.vehicles) == count
    fleet = SitlFleetConfig.model_validate(
        yaml.safe_load(yaml.safe_dump(plan.fleet.model_dump(mode="json")))
    )
    vehicles = SitlFleet(fleet).vehicles  # every vehicle model builds; nothing binds a port
    assert [v.system_id for v in vehicles] == list(range(1, count + 1))
    for i, document in enumerate(plan.agent_documents):
        config = agent_config_for(document, 14_550 + i)
        reread = parse_agent_config(
            yaml.safe_load(yaml.safe_dump(config.model_dump(mode="json"))), "round trip"
        )
        assert reread == config
        assert reread.autopilot.profile == scenario.autopilot_profile_of(i)
    own, theirs = zenoh_sessions(scenario, 7447)
    ZenohConfig.model_validate({"swarm_id": "sitl", "session": own, "security": security.monitor})
    gcs_zenoh = ZenohConfig.model_validate(
        {"swarm_id": "sitl", "session": theirs, "security": security.gcs}
    )
    assert all(isinstance(arg, str) for arg in gcs_safety_args(scenario))
    attach = yaml.safe_load(
        write_attach_config(tmp_path, gcs_zenoh, plan.robot_ids, scenario).read_text()
    )
    assert attach["station"]["robots"] == plan.robot_ids


HOSTS = (
    '{"ground_station": {"netns": "lab-gcs", "address": "10.77.0.1"}, "robot_hosts": ['
    '{"netns": "lab-robots-a", "address": "10.77.0.2"}, '
    '{"netns": "lab-robots-b", "address": "10.77.0.3"}]}'
)


def test_a_run_placed_on_hosts_plans_routers_vehicles_and_certificates_by_host(
    tmp_path: Path,
) -> None:
    """process.hosts (swarm sitl --netlab): each robot's agent and vehicle on its host, in
    contiguous shares; everyone a client of the ground station's router at its address, and
    the router's certificate names that address (the clients verify it)."""
    from cryptography import x509

    from sim_hil.sitl.plan import fleets_by_host, robot_host
    from sim_hil.sitl.runner import on_host

    path = SCENARIOS[0].parent / "blimp_room.yaml"
    scenario = load_for_processes(path, ["process.zenoh_mode=router", f"process.hosts={HOSTS}"])
    security = run_security(scenario, tmp_path, "sitl")
    plan = plan_swarm(
        scenario, swarm_id="sitl", zenoh_port=7447, blackbox_dir="b", security=security
    )
    hosts = [robot_host(scenario, i) for i in range(4)]
    assert [h.netns if h else None for h in hosts] == ["lab-robots-a"] * 2 + ["lab-robots-b"] * 2
    fleets = fleets_by_host(plan)
    assert [(h.netns if h else None, [v.system_id for v in f.vehicles]) for h, f in fleets] == [
        ("lab-robots-a", [1, 2]),
        ("lab-robots-b", [3, 4]),
    ]
    own, theirs = zenoh_sessions(scenario, 7447)
    assert own == {"kind": "router", "listen": ["tls/10.77.0.1:7447"]}
    assert theirs == {"kind": "client", "connect": ["tls/10.77.0.1:7447"]}
    assert all(d["zenoh"]["session"] == theirs for d in plan.agent_documents)
    assert on_host(hosts[2], ["swarm", "agent"]) == [
        "ip", "netns", "exec", "lab-robots-b", "swarm", "agent"
    ]  # fmt: skip
    assert on_host(None, ["swarm", "agent"]) == ["swarm", "agent"]
    certificate = x509.load_pem_x509_certificate(Path(security.monitor["certificate"]).read_bytes())
    names = certificate.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "10.77.0.1" in {str(ip) for ip in names.get_values_for_type(x509.IPAddress)}


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ([], "set process.zenoh_mode: router"),
        (
            ["process.zenoh_mode=router", "process.external_vehicles=[a, b, c, d]"],
            "external vehicles cannot be placed",
        ),
    ],
)
def test_hosts_need_the_router_and_their_own_vehicles(extra: list[str], message: str) -> None:
    from onboard.config import ConfigError
    from sim_hil.scenario import load_scenario

    path = SCENARIOS[0].parent / "blimp_room.yaml"
    with pytest.raises(ConfigError, match=message):
        load_scenario(path, [f"process.hosts={HOSTS}", *extra])


def test_a_broken_or_gone_lab_is_a_clear_refusal_before_anything_starts(tmp_path: Path) -> None:
    """--netlab with a lab.json that does not parse, or whose namespaces are gone: exit 2
    naming what is wrong, nothing started, no traceback."""
    from click.testing import CliRunner

    from sim_hil.sitl.cli import sitl_command

    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "lab.json").write_text('{"schema_version": 1, "name": "x"}')
    result = CliRunner().invoke(sitl_command, ["--netlab", str(broken), "--out", str(tmp_path)])
    assert result.exit_code == 2, result.output
    assert f"--netlab {broken}" in result.output
    assert "Traceback" not in result.output
    gone = tmp_path / "gone.json"
    gone.write_text(
        json.dumps(
            {
                "schema_version": 1,
                "name": "gone",
                "subnet": "10.77.0.0/24",
                "ground_station": {"netns": "gone-gcs-nowhere", "address": "10.77.0.1"},
                "robot_hosts": [{"netns": "gone-robots-a-nowhere", "address": "10.77.0.2"}],
                "impairment": {"delay_ms": 50, "jitter_ms": 10, "loss_percent": 5},
                "forwarder_pid": 0,
                "stats_file": str(tmp_path / "stats.json"),
            }
        )
    )
    result = CliRunner().invoke(sitl_command, ["--netlab", str(gone), "--out", str(tmp_path)])
    assert result.exit_code == 2, result.output
    expected = "no network namespace gone-gcs-nowhere" if os.geteuid() == 0 else "needs root"
    assert expected in result.output, result.output
    assert not (tmp_path / "pki").exists()  # refused before the run made anything


@pytest.mark.parametrize(
    ("overrides", "processes"),
    [
        ([], [(None, [0]), (None, [1]), (None, [2]), (None, [3])]),
        (["process.agents_per_process=3"], [(None, [0, 1, 2]), (None, [3])]),
        (["process.agents_per_process=10"], [(None, [0, 1, 2, 3])]),
        (  # never across hosts: an agent runs beside its vehicle
            [
                "process.agents_per_process=3",
                "process.zenoh_mode=router",
                f"process.hosts={HOSTS}",
            ],
            [("lab-robots-a", [0, 1]), ("lab-robots-b", [2, 3])],
        ),
    ],
)
def test_agents_per_process_hosts_consecutive_robots_of_one_host(
    overrides: list[str], processes: list[tuple[str | None, list[int]]]
) -> None:
    from sim_hil.sitl.plan import agent_processes

    scenario = load_for_processes(SCENARIOS[0].parent / "blimp_room.yaml", overrides)
    planned = agent_processes(scenario)
    assert [(h.netns if h else None, members) for h, members in planned] == processes


def test_agents_per_process_must_be_positive() -> None:
    from onboard.config import ConfigError
    from sim_hil.scenario import load_scenario

    with pytest.raises(ConfigError, match="agents_per_process"):
        load_scenario(SCENARIOS[0].parent / "blimp_room.yaml", ["process.agents_per_process=0"])
