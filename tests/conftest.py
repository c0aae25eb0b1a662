"""Shared fixtures: models are built once per test session (compiled libraries are cached on disk)."""
import numpy as np
import pytest

from rabbit_hzd import RabbitModel, RabbitParams


@pytest.fixture(scope="session")
def model() -> RabbitModel:
    return RabbitModel(RabbitParams())


@pytest.fixture(scope="session")
def heavy_model() -> RabbitModel:
    return RabbitModel(RabbitParams().scaled(1.5))


def random_state(rng: np.random.Generator, model: RabbitModel, speed: float = 1.0) -> np.ndarray:
    """A random walking-like state with the stance foot at the origin."""
    q = np.array([0.0, 0.0,
                  np.pi + rng.uniform(-0.5, 0.5), np.pi + rng.uniform(-0.5, 0.5),
                  rng.uniform(0.0, 0.8), rng.uniform(0.0, 0.8), rng.uniform(-0.3, 0.3)])
    stance, _ = model.foot_positions(q)
    q[0] -= stance[0]
    q[1] -= stance[1]
    dq = rng.normal(scale=speed, size=7)
    return np.concatenate([q, dq])
