"""Which loop parameters a shooter's ``collect`` runs by: the job's, when the request brings them."""

import pytest

from services.shooter.config import ShooterConfig
from services.shooter.loop import ShootingParams
from services.shooter.service import loop_params
from shared.messages import Command


def test_a_collect_runs_by_the_parameters_it_brings_not_the_shooters_own():
    job = ShootingParams(n_exec=4, verify_every=4, complete_check_every=2, audit=True, consecutive_ok=16)
    started_with = ShooterConfig()  # a compose stack's shooter: every setting at its default
    command = Command(name="collect", args={"seeds": [1], "params": job.to_wire()})
    assert loop_params(command, started_with, shoot=True) == job
    assert loop_params(command, started_with, shoot=False) == ShootingParams(**job.to_wire(), shoot=False)
    assert loop_params(Command(name="collect", args={"seeds": [1]}), started_with, True) == started_with.params()


@pytest.mark.parametrize(("params", "named"), [
    ({"verify_evry": 4}, "unknown loop parameters \\['verify_evry'\\]"),
    ({"n_exec": "8"}, "args.params.n_exec must be int"),
    ({"audit": 1}, "args.params.audit must be bool"),
    ({"n_exec": True}, "args.params.n_exec must be int"),
    ({"n_exec": 0}, "n_exec must be >= 1"),
    ([4], "must be a mapping"),
])
def test_bad_loop_parameters_in_a_request_are_refused_by_name(params, named):
    with pytest.raises(ValueError, match=named):
        loop_params(Command(name="collect", args={"seeds": [1], "params": params}), ShooterConfig(), True)


def test_a_float_parameter_takes_an_int():
    assert ShootingParams.from_wire({"tau": 0}, shoot=True).tau == 0
