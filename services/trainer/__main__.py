import sys

from services.trainer.service import TrainerConfig, TrainerService
from shared.service import run_service


def main(argv: list[str] | None = None) -> int:
    return run_service(TrainerService, TrainerConfig, argv)


if __name__ == "__main__":
    sys.exit(main())
