import sys

from services.router.service import RouterConfig, RouterService
from shared.service import run_service


def main(argv: list[str] | None = None) -> int:
    return run_service(RouterService, RouterConfig, argv)


if __name__ == "__main__":
    sys.exit(main())
