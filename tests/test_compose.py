"""compose.yaml is valid per the Compose Specification and agrees with shared/services.py."""

import importlib
import json
import os
import re
from pathlib import Path

import pytest
import yaml
from compose_spec import PyCompose

from shared.cli import SUBCOMMANDS
from shared.services import ROUTER, SERVICES

REPO = Path(__file__).resolve().parents[1]
_VARIABLE = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(?::?-([^}]*))?\}")


def interpolate(text: str, env: dict[str, str]) -> str:
    """Compose's ${VAR} / ${VAR:-default} substitution (what `docker compose` does before parsing)."""
    return _VARIABLE.sub(lambda m: env.get(m.group(1)) or (m.group(2) or ""), text)


def load(env: dict[str, str]):
    """Parse like `docker compose config`: interpolate, resolve YAML anchors and merge keys, validate."""
    data = yaml.safe_load(interpolate((REPO / "compose.yaml").read_text(), env))
    return PyCompose.from_json(json.dumps(data)).to_spec()


@pytest.fixture(scope="module")
def compose():
    return load(dict(os.environ))


def test_compose_validates_and_lists_exactly_the_services(compose):
    assert set(compose.services) == set(SERVICES)


def test_router_image_is_the_official_zenoh_1_10_and_overridable():
    assert load({}).services[ROUTER].image == "eclipse/zenoh:1.10.2"
    custom = load({"ZENOH_ROUTER_IMAGE": "localhost/zrouter"})
    assert custom.services[ROUTER].image == "localhost/zrouter"


def test_every_service_command_resolves_to_a_real_entry_point(compose):
    for name, service in compose.services.items():
        module = importlib.import_module(f"{SERVICES[name].module}.__main__")
        assert callable(module.main), f"{name}: {SERVICES[name].module}.__main__ has no main()"
        if name == ROUTER:
            continue
        command = list(service.command or [])
        assert command and command[0] == name, f"{name}: command {command} must start with `{name}`"
        assert command[0] not in SUBCOMMANDS
        expected = [*SERVICES[name].args, "--instance", SERVICES[name].instance]
        assert command[1:] == expected, f"{name}: compose runs {command[1:]}, the launcher {expected}"


def test_services_join_through_the_router_and_share_the_volumes(compose):
    for name, service in compose.services.items():
        if name == ROUTER:
            continue
        env = service.environment if isinstance(service.environment, dict) else dict(
            e.split("=", 1) for e in service.environment)
        assert env["SKILLSHOT_CONNECT"] == "tcp/router:7447"
        assert "router" in (service.depends_on or {})


def test_the_chunk_servers_sample_as_improve_runs_the_compose_task():
    """`skillshot improve --connect` refuses a stack whose policy or skills server samples at another noise scale;
    compose.yaml and `skillshot up` start them at the same one."""
    from services.improve.config import task_noise_scale

    spec = load({})
    for service, model in (("policy", "policy"), ("skills", "skills")):
        environment = spec.services[service].environment
        scale = environment.get("SKILLSHOT_NOISE_SCALE") if isinstance(environment, dict) else None
        assert scale is not None and float(scale) == task_noise_scale("stack3", model), (service, environment)
        assert dict(SERVICES[service].env)["SKILLSHOT_NOISE_SCALE"] == str(scale), service


def test_compose_defaults_every_setting_the_launcher_gives_a_service():
    spec = load({})
    for name, entry in SERVICES.items():
        environment = spec.services[name].environment or {}
        for variable, value in entry.env:
            assert str(environment.get(variable)) == value, (name, variable, environment)
