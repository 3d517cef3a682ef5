"""The reusable conformance checks, run against our Sim — and shown to catch a broken one."""

from __future__ import annotations

import pytest

from worldsim.conformance import check_api, check_seed
from worldsim.generate import generate_world
from worldsim.sim import Sim, SimConfig


def make_sim(seed: int) -> Sim:
    world = generate_world(size_m=19.2, obstacle_density=0.10, bog_fraction=0.05, seed=seed)
    return Sim(world, SimConfig(range_noise_std_m=0.02), seed=seed)


def test_api_conformance() -> None:
    check_api(make_sim)


@pytest.mark.parametrize("seed", [0, 42])
def test_seed_conformance(seed: int) -> None:
    check_seed(make_sim, seed=seed)


def test_api_check_catches_a_zombie() -> None:
    class Zombie(Sim):
        def kill(self, name: str) -> None:  # "kills" without stopping the body
            self.sensor_fault(name)

    with pytest.raises(AssertionError, match="killed"):
        check_api(lambda s: Zombie(make_sim(s).world))


def test_seed_check_catches_hidden_randomness() -> None:
    import numpy as np

    counter = iter(range(1_000_000))

    class Leaky(Sim):
        def reset(self, seed: int) -> None:  # ignores the seed for its noise
            super().reset(seed)
            self.rng = np.random.default_rng(next(counter))

    with pytest.raises(AssertionError, match="same seed"):
        check_seed(lambda s: Leaky(make_sim(s).world, SimConfig(range_noise_std_m=0.02), seed=s))
