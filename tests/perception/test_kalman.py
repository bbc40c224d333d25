import numpy as np

from swarmscan.perception.kalman import ConstantVelocityKF, KalmanConfig


def _run(velocity_std: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    v_true = np.array([1.0, -0.5, 0.2])
    kf = ConstantVelocityKF(np.zeros(3), KalmanConfig(velocity_obs_std_mps=max(velocity_std, 1e-3)))
    dt = 0.05
    for k in range(1, 201):
        kf.predict(dt)
        kf.update_velocity(v_true + velocity_std * rng.standard_normal(3))
        kf.update_height(v_true[2] * k * dt + 0.05 * rng.standard_normal())
    return kf, v_true * 200 * dt, v_true


def test_constant_velocity_filter_tracks_position_from_velocity_and_height():
    kf, p_true, v_true = _run(0.05)
    assert np.linalg.norm(kf.velocity - v_true) < 0.12  # one filtered sample, noise 0.05 per axis
    assert np.linalg.norm(kf.position - p_true) < 0.15  # 10 m travelled
    assert abs(kf.position[2] - p_true[2]) < 0.05  # height observed directly
    assert np.all(np.linalg.eigvalsh(kf.position_cov) > 0)


def test_innovation_gate_rejects_outliers_and_position_updates_pull():
    kf = ConstantVelocityKF(np.zeros(3))
    kf.predict(0.1)
    assert not kf.update_position(np.array([5.0, 0, 0]), np.eye(3) * 0.01**2)  # 5 m jump: gated
    assert kf.n_rejected == 1
    assert np.allclose(kf.position, 0.0, atol=1e-9)
    assert kf.update_position(np.array([0.03, 0, 0]), np.eye(3) * 0.01**2)
    assert 0.01 < kf.position[0] < 0.03
