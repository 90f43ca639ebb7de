"""The robots' wheelhouse: the agent's dependency closure (matplotlib left out), a lock that
pins every wheel by hash, and a push that refuses a wheelhouse not built for its wheel.
The real build and a clean install from it are in test_deploy_install.py."""

from __future__ import annotations

import hashlib

import pytest
from click.testing import CliRunner
from deploy_fakes import wheelhouse_for

from onboard.deploy.cli import deploy_command
from onboard.deploy.wheelhouse import (
    LOCK_NAME,
    Pin,
    Resolved,
    WheelhouseError,
    build_wheelhouse,
    check_wheelhouse,
    locked_hashes,
    robot_closure,
    write_lock,
)

PROJECT = "active-perception-swarm"
RESOLUTION = {
    PROJECT: Resolved(
        "0.2.0",
        (
            "numpy>=1.26",
            "filterpy>=1.4.5",
            'smbus2>=0.5; extra == "robot"',
            'rerun-sdk>=0.20; extra == "station"',
            'active-perception-swarm[robot,station]; extra == "dev"',
        ),
    ),
    "numpy": Resolved("2.4.6", ()),
    "filterpy": Resolved("2.0.0", ("numpy", "scipy", "matplotlib")),
    "scipy": Resolved("1.17.1", ("numpy<2.7,>=1.26",)),
    "matplotlib": Resolved("3.10.0", ("numpy>=1.23", "pillow>=8", "packaging>=20")),
    "pillow": Resolved("11.0.0", ()),
    "packaging": Resolved("26.4", ()),
    "smbus2": Resolved("0.6.1", ()),
    "rerun-sdk": Resolved("0.31.0", ("numpy", "pillow")),
}


def test_the_closure_is_the_agents_and_robot_extras_without_matplotlib_or_the_station():
    pins = robot_closure(RESOLUTION, PROJECT)
    assert [p.name for p in pins] == [PROJECT, "filterpy", "numpy", "scipy", "smbus2"]
    # What only matplotlib needs (pillow, packaging here) leaves with it; a package that
    # something else needs stays (numpy).
    assert Pin("numpy", "2.4.6") in pins


def test_a_requirement_missing_from_the_resolution_is_an_error_not_a_silent_gap():
    broken = dict(RESOLUTION)
    del broken["scipy"]
    with pytest.raises(WheelhouseError, match="scipy is required"):
        robot_closure(broken, PROJECT)


def make_wheel(tmp_path, name="active_perception_swarm-0.2.0-py3-none-any.whl", data=b"w"):
    wheel = tmp_path / name
    wheel.write_bytes(data)
    return wheel


def test_the_lock_pins_every_wheel_by_version_and_sha256(tmp_path):
    wheel = make_wheel(tmp_path)
    house = tmp_path / "wheels"
    house.mkdir()
    (house / "numpy-2.4.6-cp311-cp311-manylinux_2_28_x86_64.whl").write_bytes(b"numpy")
    (house / wheel.name).write_bytes(wheel.read_bytes())
    write_lock(house, [Pin(PROJECT, "0.2.0"), Pin("numpy", "2.4.6")])
    entries = locked_hashes(house / LOCK_NAME)
    assert entries["numpy"] == ("2.4.6", {hashlib.sha256(b"numpy").hexdigest()})
    assert entries[PROJECT] == ("0.2.0", {hashlib.sha256(b"w").hexdigest()})
    check_wheelhouse(house, wheel)  # consistent: no error
    with pytest.raises(WheelhouseError, match="no wheel of scipy"):
        write_lock(house, [Pin("scipy", "1.17.1")])


def test_a_wheelhouse_for_another_wheel_or_with_a_swapped_file_is_refused(tmp_path):
    wheel = make_wheel(tmp_path)
    house = wheelhouse_for(wheel, tmp_path / "wheels")
    (tmp_path / "other").mkdir()
    other = make_wheel(tmp_path / "other", data=b"another build of the same version")
    with pytest.raises(WheelhouseError, match="built for another wheel"):
        check_wheelhouse(house, other)
    (house / wheel.name).write_bytes(b"tampered")
    with pytest.raises(WheelhouseError, match="with its hash"):
        check_wheelhouse(house, wheel)
    (house / LOCK_NAME).unlink()
    with pytest.raises(WheelhouseError, match="swarm deploy wheelhouse --wheel"):
        check_wheelhouse(house, wheel)


def test_push_needs_a_wheelhouse_and_names_the_command_that_builds_it(tmp_path, example):
    wheel = make_wheel(tmp_path)
    without = CliRunner().invoke(
        deploy_command, ["push", "--inventory", str(example), "--wheel", str(wheel), "--dry-run"]
    )
    assert without.exit_code == 2
    assert "--wheelhouse" in without.output
    empty = tmp_path / "empty"
    empty.mkdir()
    refused = CliRunner().invoke(
        deploy_command,
        [
            "push",
            "--inventory",
            str(example),
            "--wheel",
            str(wheel),
            "--wheelhouse",
            str(empty),
            "--dry-run",
        ],
    )
    assert refused.exit_code == 1
    assert f"has no {LOCK_NAME}: build it with `swarm deploy wheelhouse" in refused.output


def test_a_wheel_of_another_distribution_is_refused(tmp_path, example):
    stranger = make_wheel(tmp_path, "swarm_seek-0.2.0-py3-none-any.whl")
    result = CliRunner().invoke(
        deploy_command,
        [
            "wheelhouse",
            "--wheel",
            str(stranger),
            "--out",
            str(tmp_path / "w"),
            "--constraints",
            str(stranger),
        ],
    )
    assert result.exit_code == 1
    assert "is not this project's wheel (active_perception_swarm-" in result.output


def test_the_wheelhouse_never_deletes_what_is_not_its_own(tmp_path):
    # It replaces an earlier wheelhouse; it refuses the folder holding the release wheel
    # (dist/), and a folder of other files, before resolving or downloading anything.
    dist = tmp_path / "dist"
    dist.mkdir()
    wheel = make_wheel(dist)
    constraints = tmp_path / "constraints.txt"
    constraints.write_text("numpy==2.4.6\n")
    with pytest.raises(WheelhouseError, match="holds the release wheel"):
        build_wheelhouse(wheel, dist, constraints, echo=lambda _line: None)
    assert wheel.exists()
    other = tmp_path / "other"
    other.mkdir()
    (other / "keep-1.0-py3-none-any.whl").write_bytes(b"someone's")
    with pytest.raises(WheelhouseError, match="holds other files"):
        build_wheelhouse(wheel, other, constraints, echo=lambda _line: None)
    assert (other / "keep-1.0-py3-none-any.whl").exists()


def test_a_misnamed_wheel_or_a_stray_file_is_a_clear_error(tmp_path, example):
    wheel = make_wheel(tmp_path)
    house = wheelhouse_for(wheel, tmp_path / "wheels")
    (house / "junk.whl").write_bytes(b"not a wheel")
    with pytest.raises(WheelhouseError, match=r"junk\.whl: not a wheel's file name"):
        check_wheelhouse(house, wheel)
    (house / "junk.whl").unlink()
    misnamed = make_wheel(tmp_path, "active_perception_swarm-0.2.0-x.whl")
    result = CliRunner().invoke(
        deploy_command,
        [
            "push",
            "--inventory",
            str(example),
            "--wheel",
            str(misnamed),
            "--wheelhouse",
            str(house),
            "--dry-run",
        ],
    )
    assert result.exit_code == 1, result.output
    assert "not a wheel's file name" in result.output
    assert "Traceback" not in result.output
