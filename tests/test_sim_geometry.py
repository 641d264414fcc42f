import numpy as np

from gfc import geometry as gm


def _random_pose(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return gm.make(rng.uniform(-1, 1, 3), gm.quat_to_matrix(q))


def test_compose_inverse_roundtrip():
    rng = np.random.default_rng(0)
    X_AB, X_BC = _random_pose(rng), _random_pose(rng)
    X_AC = gm.compose(X_AB, X_BC)
    assert np.allclose(gm.compose(gm.inverse(X_AB), X_AC), X_BC)
    assert np.allclose(gm.inverse(X_AC) @ X_AC, np.eye(4))


def test_pybullet_roundtrip():
    rng = np.random.default_rng(1)
    for _ in range(20):
        X = _random_pose(rng)
        pos, quat = gm.to_pybullet(X)
        assert np.allclose(gm.from_pybullet(pos, quat), X)


def test_vec9_roundtrip_batched_and_scale():
    rng = np.random.default_rng(2)
    X = np.stack([_random_pose(rng) for _ in range(6)]).reshape(2, 3, 4, 4)
    v = gm.pose_to_vec9(X)
    assert v.shape == (2, 3, 9)
    assert np.allclose(v[..., :3] * gm.POS_SCALE, X[..., :3, 3])
    assert np.allclose(gm.vec9_to_pose(v), X)


def test_vec9_projects_noisy_vectors_to_so3():
    rng = np.random.default_rng(3)
    v = gm.pose_to_vec9(_random_pose(rng)) + rng.normal(scale=0.1, size=9)
    R = gm.vec9_to_pose(v)[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert np.isclose(np.linalg.det(R), 1.0)


def test_interpolate_endpoints_and_yaw():
    X0 = gm.make((0, 0, 0))
    X1 = gm.make((1, 0, 0), gm.rot_z(1.0))
    assert np.allclose(gm.interpolate(X0, X1, 0.0), X0)
    assert np.allclose(gm.interpolate(X0, X1, 1.0), X1)
    assert np.isclose(gm.yaw_of(gm.interpolate(X0, X1, 0.5)), 0.5)
