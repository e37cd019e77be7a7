"""The one list of skillshot's services: the launcher, the CLI and compose.yaml's test read it."""

from __future__ import annotations

# service name -> (python package that runs it with `python -m`, one-line role)
SERVICE_MODULES: dict[str, tuple[str, str]] = {
}
