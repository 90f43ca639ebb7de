"""The z filter: equal to filterpy's KalmanFilter, better than raw readings, never NaN."""

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from onboard.core import FieldFilter, FilterParams, field_from_reading


def test_inverse_intensity_and_unusable_readings() -> None:
    z, usable = field_from_reading(
        np.array([4.0, 0.0, -1.0, np.nan, np.inf, 100.0]), "inverse_intensity", saturation=100.0
    )
    np.testing.assert_allclose(z, [0.25, 0, 0, 0, 0, 0])
    assert usable.tolist() == [True, False, False, False, False, False]
    assert np.all(np.isfinite(z))


def test_matches_filterpy_kalman_filter_step_by_step() -> None:
    dt, params = 0.05, FilterParams(gate_sigma=None, relative_noise=0.1, noise_floor=0.01)
    rng = np.random.default_rng(3)
    ours = FieldFilter(1, params)
    ref = KalmanFilter(dim_x=2, dim_z=1)
    ref.F = np.array([[1.0, dt], [0.0, 1.0]])
    ref.H = np.array([[1.0, 0.0]])
    ref.Q = Q_discrete_white_noise(dim=2, dt=dt, var=params.process_accel_std**2)
    truth = 2.0 + 0.5 * np.sin(np.arange(200) * dt)
    readings = truth * (1 + 0.1 * rng.standard_normal(200))
    for k, z in enumerate(readings):
        usable = k % 7 != 3  # some missing samples: predict only
        out = ours.step(np.array([z]), np.array([usable]), dt)
        if k == 0:
            ref.x = np.array([[z], [0.0]])
            ref.P = np.diag([ours.measurement_variance(np.array([z]))[0], 1.0])
            continue
        ref.predict()
        if usable:
            ref.R = np.array([[ours.measurement_variance(ref.x[0])[0]]])
            ref.update(np.array([[z]]))
        assert abs(out.z[0] - ref.x[0, 0]) < 1e-9
        np.testing.assert_allclose(ours.p[0], [ref.P[0, 0], ref.P[0, 1], ref.P[1, 1]], atol=1e-12)
        assert out.measured[0] == usable


def test_process_noise_is_filterpys_at_every_measured_dt() -> None:
    # Onboard, dt is measured and differs every tick: Q must still be filterpy's.
    params = FilterParams(process_accel_std=0.07)
    ours = FieldFilter(1, params)
    for dt in (1e-4, 0.0137, 0.05, 0.0502, 0.5, 3.0):
        ref = Q_discrete_white_noise(dim=2, dt=dt, var=params.process_accel_std**2)
        c = ours.constants(dt)
        np.testing.assert_allclose(
            [c.q00, c.q01, c.q11], [ref[0, 0], ref[0, 1], ref[1, 1]], rtol=1e-12, atol=0
        )
        assert c.dt == dt


def test_filter_lowers_error_under_noise() -> None:
    dt, n = 0.05, 400
    rng = np.random.default_rng(4)
    truth = 1.0 + 0.3 * np.sin(np.arange(n) * dt * 0.5)
    readings = truth * (1 + 0.1 * rng.standard_normal(n))
    f = FieldFilter(1, FilterParams(process_accel_std=0.2, relative_noise=0.1))
    est = np.array([f.step(np.array([r]), np.array([True]), dt).z[0] for r in readings])
    raw_rmse = np.sqrt(np.mean((readings[50:] - truth[50:]) ** 2))
    filt_rmse = np.sqrt(np.mean((est[50:] - truth[50:]) ** 2))
    assert filt_rmse < 0.5 * raw_rmse


def test_survives_every_bad_reading_and_flags_it() -> None:
    f = FieldFilter(1, FilterParams(max_prediction_s=0.2))
    first = f.step(np.array([0.0]), np.array([False]), 0.05)
    assert not first.valid[0]
    assert np.isfinite(first.z[0])
    f.step(np.array([1.0]), np.array([True]), 0.05)
    for bad in [0.0, -3.0, np.nan, np.inf]:
        z, usable = field_from_reading(np.array([bad]), "inverse_intensity")
        out = f.step(z, usable, 0.05)
        assert not out.measured[0]
        assert np.all(np.isfinite([out.z[0], out.variance[0], out.z_rate[0]]))
    # Four unusable samples at 0.05 s make 0.2 s = max_prediction_s: one more is too many.
    out = f.step(np.array([0.0]), np.array([False]), 0.05)
    assert not out.valid[0]  # 0.25 s without a sample


def test_outlier_gated_then_restart_after_persistent_disagreement() -> None:
    f = FieldFilter(
        1,
        FilterParams(
            gate_sigma=4.0, max_consecutive_rejections=3, noise_floor=0.01, relative_noise=0.01
        ),
    )
    for _ in range(20):
        f.step(np.array([1.0]), np.array([True]), 0.05)
    glitch = f.step(np.array([50.0]), np.array([True]), 0.05)
    assert glitch.rejected[0]
    assert abs(glitch.z[0] - 1.0) < 0.1
    for _ in range(2):
        f.step(np.array([5.0]), np.array([True]), 0.05)
    restarted = f.step(np.array([5.0]), np.array([True]), 0.05)
    assert restarted.measured[0]
    assert restarted.z[0] == 5.0
