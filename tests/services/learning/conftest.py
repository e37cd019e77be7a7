"""Test-wide settings for the learning tests; makes learning_helpers importable under pytest's importlib
import mode (no __init__ files here)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))


@pytest.fixture(autouse=True)
def _few_threads():
    # The machine is shared; these tests measure behaviour, not speed.
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)
