import sys

from services.recorder.config import RecorderConfig
from services.recorder.service import RecorderService
from shared.service import run_service


def main(argv: list[str] | None = None) -> int:
    return run_service(RecorderService, RecorderConfig, argv)


if __name__ == "__main__":
    sys.exit(main())
