"""Makes recorder_helpers importable under pytest's importlib import mode (no __init__ files here)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
