import sys

from services.shooter.config import ShooterConfig
from services.shooter.service import ShooterService
from shared.service import run_service


def main(argv: list[str] | None = None) -> int:
    return run_service(ShooterService, ShooterConfig, argv)


if __name__ == "__main__":
    sys.exit(main())
