import sys

from services.sim.config import SimConfig
from services.sim.service import SimService
from shared.service import run_service


def main(argv: list[str] | None = None) -> int:
    return run_service(SimService, SimConfig, argv)


if __name__ == "__main__":
    sys.exit(main())
