import numpy as np
import pytest
import torch

from bridge.config import ModelConfig
from bridge.learner import StepInput
from bridge.network import init_parameters


def random_input(n=6, k=0, seed=0, spread=600.0, dtype=torch.float64, same_heading=False):
    """A random snapshot of n learners (and k sensed bodies) near each other."""
    rng = np.random.default_rng(seed)
    W, b = init_parameters(rng, n)
    v = rng.normal(0, 0.4, (n, 2))
    heading = v / np.linalg.norm(v, axis=1, keepdims=True)
    t = lambda a: torch.tensor(a, dtype=dtype)  # noqa: E731
    return StepInput(
        W=t(W),
        b=t(b),
        h=t(np.abs(rng.normal(0, 0.3, (n, 24)))),
        r=t(rng.uniform(0, spread, (n, 2))),
        v=t(v),
        heading=t(heading),
        dest=t(rng.uniform(-2000, 2000, (n, 2))),
        sensed_r=t(rng.uniform(0, spread, (k, 2))),
        sensed_v=t(rng.normal(0, 0.4, (k, 2))),
    )


@pytest.fixture
def snapshot():
    return random_input()


@pytest.fixture
def cfg():
    return ModelConfig()


@pytest.fixture(scope="session")
def ray_local():
    """One small local Ray (2 CPUs) for every test that runs trials; the sweep engine
    joins it instead of starting its own."""
    import logging

    import ray

    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False,
             logging_level=logging.WARNING, object_store_memory=200 * 1024**2)  # fmt: skip
    yield ray
    ray.shutdown()


@pytest.fixture
def spec_file(tmp_path):
    """Writes a sweep spec's text to a file in tmp_path; its path."""

    def write(text: str, name: str = "spec.toml"):
        p = tmp_path / name
        p.write_text(text)
        return p

    return write
