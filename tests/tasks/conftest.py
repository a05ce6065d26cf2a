"""Shared fixtures for the MuJoCo task tests (the estimated T is built once per session)."""
import time

import pytest

from mce_irl_ros.tasks import default_discretiser, default_task, estimate_transitions


@pytest.fixture
def task():
    return default_task(seed=0)


@pytest.fixture(scope="session")
def disc():
    return default_discretiser()


@pytest.fixture(scope="session")
def estimated():
    """(task, disc, mdp, info, seconds) for the default 12x12 grid, 9 actions, 32 samples/pair."""
    task = default_task(seed=0)
    disc = default_discretiser()
    t0 = time.perf_counter()
    mdp, info = estimate_transitions(task, disc, samples_per_pair=32, seed=0, return_info=True)
    return task, disc, mdp, info, time.perf_counter() - t0
