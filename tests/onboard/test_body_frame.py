"""The perception layer: closed-form covariance eigen-analysis and the exact Oja flow."""

import numpy as np
import pytest

from onboard.core import (
    initial_principal_direction,
    local_covariance,
    oja_flow,
    principal_axes,
    rotate_plus_90,
)


def covariance_of(points: np.ndarray):
    """C of eq:covariancematrix for one agent at points[0] seeing points[1:]."""
    offsets = (points[1:] - points[0])[None]
    return local_covariance(offsets, np.ones(offsets.shape[:2], dtype=bool))


def oja_rhs(q: np.ndarray, c: np.ndarray) -> np.ndarray:
    cq = c @ q
    return cq - q * (q @ cq)


def rk4_flow(q0: np.ndarray, c: np.ndarray, tau: float, steps: int) -> np.ndarray:
    q, h = q0.copy(), tau / steps
    for _ in range(steps):
        k1 = oja_rhs(q, c)
        k2 = oja_rhs(q + 0.5 * h * k1, c)
        k3 = oja_rhs(q + 0.5 * h * k2, c)
        k4 = oja_rhs(q + h * k3, c)
        q = q + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return q / np.linalg.norm(q)


def test_covariance_matches_hand_worked_square() -> None:
    # Agent at (0,0) with neighbours (2,0), (0,2), (2,2): centre (1,1), each point contributes
    # (±1, ±1) outer products: C = [[4, 0], [0, 4]].
    cov = covariance_of(np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0], [2.0, 2.0]]))
    np.testing.assert_allclose(cov.matrix()[0], [[4.0, 0.0], [0.0, 4.0]])
    assert cov.points[0] == 4


def test_covariance_ignores_masked_slots_even_nan() -> None:
    offsets = np.array([[[1.0, 0.0], [np.nan, np.nan]]])
    cov = local_covariance(offsets, np.array([[True, False]]))
    # Points 0 and (1, 0): centre (0.5, 0), C = [[0.5, 0], [0, 0]].
    np.testing.assert_allclose(cov.matrix()[0], [[0.5, 0.0], [0.0, 0.0]])


def test_closed_form_eigen_matches_numpy() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        cov = covariance_of(rng.normal(size=(6, 2)))
        axes = principal_axes(cov)
        w, v = np.linalg.eigh(cov.matrix()[0])
        np.testing.assert_allclose([axes.lambda_n[0], axes.lambda_q[0]], w, atol=1e-12)
        assert abs(abs(axes.principal[0] @ v[:, 1]) - 1.0) < 1e-12


def test_flow_converges_to_principal_eigenvector_keeping_warm_start_sign() -> None:
    # Agents on a line along (1, 1): q = ±(1, 1)/√2. From q̂0 near −q the flow must give −q.
    points = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.1], [3.0, 2.9]])
    cov = covariance_of(points)
    q = principal_axes(cov).principal[0]
    q0 = -q + 0.3 * rotate_plus_90(q[None])[0]
    q0 /= np.linalg.norm(q0)
    out = oja_flow(q0[None], principal_axes(cov), tau=50.0)[0]
    np.testing.assert_allclose(out, -q, atol=1e-9)
    out_plus = oja_flow(-q0[None], principal_axes(cov), tau=50.0)[0]
    np.testing.assert_allclose(out_plus, q, atol=1e-9)


@pytest.mark.parametrize("tau", [0.01, 0.3, 1.0, 5.0])
def test_closed_form_matches_fine_rk4_of_eq_pcaflow(tau: float) -> None:
    rng = np.random.default_rng(1)
    for _ in range(6):
        cov = covariance_of(rng.normal(size=(5, 2)))
        q0 = rng.normal(size=2)
        q0 /= np.linalg.norm(q0)
        exact = oja_flow(q0[None], principal_axes(cov), tau)[0]
        numeric = rk4_flow(q0, cov.matrix()[0], tau, steps=4000)
        angle = np.arctan2(exact[0] * numeric[1] - exact[1] * numeric[0], exact @ numeric)
        assert abs(angle) < 1e-9  # the accuracy bound per step, in radians


def test_degenerate_shape_keeps_previous_frame() -> None:
    # Agents on a square: λq = λn, the frame is undefined; the warm start must be kept.
    cov = covariance_of(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]))
    q0 = np.array([[np.cos(0.7), np.sin(0.7)]])
    np.testing.assert_allclose(oja_flow(q0, principal_axes(cov), 1.0), q0, atol=1e-12)


def test_no_neighbours_keeps_frame_and_no_nan() -> None:
    cov = local_covariance(np.zeros((1, 3, 2)), np.zeros((1, 3), dtype=bool))
    q0 = np.array([[0.6, 0.8]])
    out = oja_flow(q0, principal_axes(cov), 1.0)
    np.testing.assert_allclose(out, q0)


def test_unstable_equilibrium_is_kept_not_nan() -> None:
    # q̂ exactly along the minor axis with a huge gap: the flow stays there (no 0/0).
    cov = covariance_of(np.array([[0.0, 0.0], [1e3, 0.0]]))
    q0 = np.array([[0.0, 1.0]])
    out = oja_flow(q0, principal_axes(cov), 10.0)
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(np.abs(out), [[0.0, 1.0]])


def test_initial_direction_sign_rule_and_fallback() -> None:
    line = covariance_of(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]))
    for heading in ([0.0, 1.0], [0.3, -1.0]):
        q0 = initial_principal_direction(principal_axes(line), np.array(heading))
        assert abs(abs(q0[0, 0]) - 1.0) < 1e-12  # along the line
        assert rotate_plus_90(q0)[0] @ np.array(heading) >= 0.0
    alone = local_covariance(np.zeros((1, 1, 2)), np.zeros((1, 1), dtype=bool))
    q0 = initial_principal_direction(principal_axes(alone), np.array([0.0, 2.0]))
    np.testing.assert_allclose(rotate_plus_90(q0)[0], [0.0, 1.0])
    with pytest.raises(ValueError, match="heading"):
        initial_principal_direction(principal_axes(alone), np.array([0.0, 0.0]))
