"""Shared fixtures: one state-only env per task per test module (building a model takes ~50 ms)."""

from __future__ import annotations

import pytest

from sim.env import Env
from sim.registry import TASKS


@pytest.fixture(scope="module", params=sorted(TASKS))
def state_env(request):
    env = Env(request.param, cameras=())
    yield env
    env.close()
