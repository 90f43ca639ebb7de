"""Consequences of the speed limit, tested rather than assumed away (docs/algorithm.md).

The swarm turns only because agents move along n at different speeds. Where every robot is
saturated those speeds are equal: with the hard clamp the shape stops rotating and the swarm
drives straight on; the smooth tanh profile keeps the speeds ordered and still turns.
"""

from sim_hil.lockstep import run_lockstep
from sim_hil.scenario import load_scenario

ARENA = "configs/scenarios/ground_arena.yaml"
# The arena's robots set down as a cluster rather than a line: the shape must turn a long
# way towards the source, which is where saturation matters.
CLUSTER = "swarm.positions_m=[[-1.2, -0.3], [-1.0, -0.6], [-0.8, -0.4], [-1.1, -0.8]]"


def test_saturated_clamp_loses_the_source_where_tanh_finds_it() -> None:
    tanh = run_lockstep(load_scenario(ARENA, [CLUSTER])).metrics
    clamp = run_lockstep(
        load_scenario(ARENA, [CLUSTER, "controller.speed_limit.profile=clamp"])
    ).metrics
    assert tanh.success
    assert not clamp.success
    # It drives straight on into the arena's edge, where the safety filter holds it ...
    assert clamp.final_center_distance > 1.5
    assert clamp.fence_violations == 0
    # ... and without the filter it leaves the 3 m x 2 m arena.
    unfenced = run_lockstep(
        load_scenario(
            ARENA, [CLUSTER, "controller.speed_limit.profile=clamp", "safety.filter=false"]
        )
    ).metrics
    assert unfenced.final_center_distance > 3.0
    assert unfenced.fence_violations > 0


def test_clamp_is_fine_when_gains_keep_speeds_under_the_limit() -> None:
    slow = run_lockstep(
        load_scenario(ARENA, ["controller.speed_limit.profile=clamp", "controller.mission.k1=0.1"])
    ).metrics
    assert slow.time_to_goal_s is not None
