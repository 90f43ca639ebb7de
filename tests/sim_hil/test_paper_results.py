"""Derived results of the paper hold numerically in the simulator.

Lemma 'lambdaqdot is zero': with a complete graph, λ^q(t) = λ^q(t0) while λ^n varies.
The lemma holds on the slow manifold q̂ = q, i.e. as ε → 0. With ε > 0 the estimate q̂ lags the
true eigenvector by O(ε), and λq drifts by as much: measured over 1 s of Sim1 (left) with
dt = 1e-3, 0.61 % at ε = 0.01 and 0.067 % at ε = 0.001, while λn moves by 3.7 % of λq. So the
test asks for < 0.2 % at ε = 0.001, ten times more movement in λn, and the drift to shrink
at least five-fold when ε does ten-fold.

Lemma LemmaGeneralControl: under any velocities u_k the principal direction turns at
q̇ = κ n with κ = (1/(λq−λn)) Σ_k [⟨q, u_k⟩⟨r_k − r_c, n⟩ + ⟨q, r_k − r_c⟩⟨u_k, n⟩]. A finite
difference of the exact eigenvector over h = 1e-7 s must match κ to O(h) (relative 1e-4).
"""

from pathlib import Path

import numpy as np
import yaml

from onboard.core import local_covariance, principal_axes, rotate_plus_90
from sim_hil.lockstep import LockstepSimulation
from sim_hil.scenario import load_scenario, parse_scenario


def lambdas(positions: np.ndarray) -> tuple[float, float]:
    offsets = (positions[1:] - positions[0])[None]
    axes = principal_axes(local_covariance(offsets, np.ones(offsets.shape[:2], dtype=bool)))
    return float(axes.lambda_q[0]), float(axes.lambda_n[0])


def max_relative_changes(epsilon: float) -> tuple[float, float]:
    """Largest |λq(t) − λq(0)| and |λn(t) − λn(0)| over 1 s of Sim1 (left), relative to λq(0)."""
    doc = yaml.safe_load(Path("configs/scenarios/sim1_left.yaml").read_text())
    doc["run"] = {"dt_s": 0.001, "duration_s": 1.0}
    doc["controller"]["perception"] = {"epsilon": epsilon}
    sim = LockstepSimulation(parse_scenario(doc))
    lq0, ln0 = lambdas(sim.vehicles.positions_m)
    lq_dev = ln_dev = 0.0
    for _ in range(1000):
        sim.step()
        lq, ln = lambdas(sim.vehicles.positions_m)
        lq_dev = max(lq_dev, abs(lq - lq0) / lq0)
        ln_dev = max(ln_dev, abs(ln - ln0) / lq0)
    return lq_dev, ln_dev


def test_lambda_q_constant_under_complete_graph() -> None:
    lq_dev, ln_dev = max_relative_changes(epsilon=0.001)
    assert lq_dev < 0.002
    assert ln_dev > 10 * lq_dev  # λn does move: the lemma is about λq only
    # What is left is the singular-perturbation residual: it shrinks with ε.
    lq_dev_coarse, _ = max_relative_changes(epsilon=0.01)
    assert lq_dev < 0.2 * lq_dev_coarse


def test_body_frame_rate_of_lemma_general_control() -> None:
    rng = np.random.default_rng(5)
    for _ in range(10):
        r = rng.normal(size=(5, 2)) * np.array([2.0, 0.7])
        u = rng.normal(size=(5, 2))
        centred = r - r.mean(axis=0)
        axes = principal_axes(local_covariance((r[1:] - r[0])[None], np.ones((1, 4), bool)))
        q = axes.principal[0]
        n = rotate_plus_90(q[None])[0]
        gap = axes.lambda_q[0] - axes.lambda_n[0]
        kappa = ((u @ q) * (centred @ n) + (centred @ q) * (u @ n)).sum() / gap
        h = 1e-7
        r2 = r + h * u
        q2 = principal_axes(local_covariance((r2[1:] - r2[0])[None], np.ones((1, 4), bool)))
        q2 = q2.principal[0] * np.sign(q2.principal[0] @ q)
        rate = (q2 - q) / h
        assert abs(rate @ n - kappa) < 1e-4 * max(1.0, abs(kappa))
        assert abs(rate @ q) < 1e-4  # q̇ is along n only


def test_formation_along_q_and_n_turns_faster_than_along_q_only() -> None:
    """Fig. Sim3: the swarm keeping spacing along both axes reaches the source sooner."""
    from sim_hil.lockstep import run_lockstep

    left = run_lockstep(load_scenario("configs/scenarios/sim3_left.yaml")).metrics
    right = run_lockstep(load_scenario("configs/scenarios/sim3_right.yaml")).metrics
    assert left.time_to_goal_s is not None
    assert right.time_to_goal_s is not None
    assert right.time_to_goal_s < 0.5 * left.time_to_goal_s
