"""The control layer: eq:controllaw, the formation spring and the speed limit."""

import numpy as np
import pytest

from onboard.core import control_law, formation_term, limit_speed


def test_control_law_hand_worked() -> None:
    # q = (1, 0) so n = R q = (0, 1): u = k1 (z − zd) n + k2 q = 2 (3 − 1)(0, 1) + 0.5 (1, 0).
    u = control_law(np.array([3.0]), 1.0, np.array([[1.0, 0.0]]), k1=2.0, k2=0.5)
    np.testing.assert_allclose(u, [[0.5, 4.0]])


def test_formation_term_is_a_spring_on_both_sides() -> None:
    axis = np.array([[1.0, 0.0]])
    valid = np.array([[True]])

    def v(offset: list[float]) -> np.ndarray:
        return formation_term(np.array([[offset]]), valid, axis, 1.0)

    # Neighbour ahead beyond the spacing: pulled towards it, (|p| − d) p = (2 − 1)·2 = 2.
    np.testing.assert_allclose(v([2.0, 5.0]), [[2.0, 0.0]])
    # Behind beyond the spacing: pulled backwards, (2 − 1)(−2) = −2.
    np.testing.assert_allclose(v([-2.0, 0.0]), [[-2.0, 0.0]])
    # Behind inside the spacing: pushed forwards (away), (0.5 − 1)(−0.5) = 0.25.
    np.testing.assert_allclose(v([-0.5, 0.0]), [[0.25, 0.0]])
    # Masked slots contribute nothing.
    np.testing.assert_allclose(
        formation_term(np.array([[[9.0, 0.0]]]), np.array([[False]]), axis, 1.0), [[0.0, 0.0]]
    )


@pytest.mark.parametrize("profile", ["clamp", "tanh"])
def test_speed_limit_keeps_direction_and_bound(profile: str) -> None:
    u = np.array([[3.0, 4.0], [0.03, 0.04], [0.0, 0.0]])
    out, limited = limit_speed(u, 0.5, profile)  # type: ignore[arg-type]
    speeds = np.hypot(out[:, 0], out[:, 1])
    assert np.all(speeds <= 0.5 + 1e-12)
    np.testing.assert_allclose(out[0] / speeds[0], [0.6, 0.8])
    np.testing.assert_allclose(out[2], [0.0, 0.0])
    if profile == "clamp":
        np.testing.assert_allclose(out[1], u[1])
        assert limited.tolist() == [True, False, False]


def test_tanh_profile_keeps_the_ordering_of_speeds_that_clamp_erases() -> None:
    u = np.array([[2.0, 0.0], [3.0, 0.0]])
    clamped, _ = limit_speed(u, 0.2, "clamp")
    smooth, _ = limit_speed(u, 0.2, "tanh")
    assert clamped[0, 0] == clamped[1, 0]
    assert smooth[1, 0] > smooth[0, 0]


def test_no_limit_is_identity() -> None:
    u = np.array([[30.0, 40.0]])
    out, limited = limit_speed(u, None)
    np.testing.assert_array_equal(out, u)
    assert not limited.any()
