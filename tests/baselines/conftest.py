"""Fixtures of the baselines' tests: the small synthetic dataset and a FORCE network
trained on it with tiny settings (per test module)."""

import pytest

from baselines.common.trainer import TrainConfig, train
from baselines.methods import method
from benchmark.data import Dataset

TINY = TrainConfig(epochs=1, samples_per_epoch=96, pae_epochs=1, seed=3)
"""training settings that run in seconds: the tests check plumbing and behaviour, not
the networks' accuracy"""


@pytest.fixture(scope="module")
def ds(bench_data):
    return Dataset(bench_data)


@pytest.fixture(scope="module")
def force_bundle(ds):
    return train(method("force"), ds, cfg=TINY)
