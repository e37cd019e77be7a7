import sys

from services.judge.config import JudgeConfig
from services.judge.service import JudgeService
from shared.service import run_service


def main(argv: list[str] | None = None) -> int:
    return run_service(JudgeService, JudgeConfig, argv)


if __name__ == "__main__":
    sys.exit(main())
