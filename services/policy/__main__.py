import sys

from services.policy.service import PolicyConfig, PolicyService
from shared.service import run_service


def main(argv: list[str] | None = None) -> int:
    return run_service(PolicyService, PolicyConfig, argv)


if __name__ == "__main__":
    sys.exit(main())
