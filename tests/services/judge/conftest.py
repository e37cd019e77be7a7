"""Makes judge_helpers and fake_model_apis importable under pytest's importlib mode (no __init__ files)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
