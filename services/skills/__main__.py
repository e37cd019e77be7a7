import sys

from services.skills.service import SkillsConfig, SkillsService
from shared.service import run_service


def main(argv: list[str] | None = None) -> int:
    return run_service(SkillsService, SkillsConfig, argv)


if __name__ == "__main__":
    sys.exit(main())
