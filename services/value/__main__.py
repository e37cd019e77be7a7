import sys

from services.value.service import ValueConfig, ValueService
from shared.service import run_service


def main(argv: list[str] | None = None) -> int:
    return run_service(ValueService, ValueConfig, argv)


if __name__ == "__main__":
    sys.exit(main())
