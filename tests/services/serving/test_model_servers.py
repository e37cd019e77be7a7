"""Policy, skills and value servers as real processes; clients with the models' interface."""

import threading
import time

import numpy as np
import pytest
from serving_helpers import HORIZON, SKILLS, observation

from services.learning import SkillLibrary, load_checkpoint
from services.serving.clients import PolicyClient, SkillLibraryClient, ValueClient
from services.serving.noise import EpisodeNoise
from shared.errors import RemoteError
from shared.messages import CheckpointAnnouncement, Command, Reply


def start(processes, module, run_id, port, *args):
    return processes.service(module, run_id, port, *args)


def test_policy_server_matches_the_local_model_and_names_its_checkpoint(processes, run_id, port, bus, checkpoints):
    start(processes, "services.policy", run_id, port, "--task", "stack3", "--checkpoint", checkpoints["policy"])
    client = PolicyClient(bus, bus.keys.policy("stack3"))
    assert client.wait_available(10)
    local = load_checkpoint(checkpoints["policy"], kind="policy")
    noise = np.random.default_rng(0).standard_normal((HORIZON, 7)).astype(np.float32)
    obs = observation(1)
    remote_chunk = client.sample(obs, noise)
    np.testing.assert_allclose(remote_chunk, local.sample(obs, noise), atol=1e-5)
    assert client.last_checkpoint == local.checkpoint_id
    assert remote_chunk.shape == (HORIZON, 7)
    episode = {**obs, "robot_id": "r0", "episode": 3, "seed": 17}  # no noise: the episode's stream, as local
    np.testing.assert_allclose(client.sample(episode), EpisodeNoise(local).sample(episode), atol=1e-5)
    info = bus.client(bus.keys.service_op("policy", "0", "info"), Reply, "policy").call(Command(name="info")).data
    served = info["model_latency"]  # the two requests' time in the model, apart from the bus's
    assert served["requests"] == 2 and 0 < served["p50_ms"] <= served["p99_ms"]


def test_spec_mismatch_is_named(processes, run_id, port, bus, checkpoints):
    start(processes, "services.policy", run_id, port, "--checkpoint", checkpoints["policy"])
    client = PolicyClient(bus, bus.keys.policy("stack3"))
    assert client.wait_available(10)
    with pytest.raises(RemoteError, match="observation.state") as err:
        client.sample(observation(0, proprio_dim=5))
    assert err.value.kind == "SpecMismatch"
    info = bus.client(bus.keys.service_op("policy", "0", "info"), Reply, "policy").call(Command(name="info")).data
    assert info["spec"]["proprio_dim"] == 9 and info["checkpoint"]
    assert info["model_latency"] == {"requests": 0}  # refused before it reached the model


def _robot_chunks(bus, robots, requests, side_by_side):
    """Each robot's chunks for the same observations, asked one robot after another or all at once."""
    clients = {robot: PolicyClient(bus, bus.keys.policy("stack3")) for robot in robots}
    assert clients[robots[0]].wait_available(10)
    chunks = {robot: [] for robot in robots}

    def ask(robot):
        for step in range(requests):
            chunks[robot].append(clients[robot].sample({**observation(step), "robot_id": robot, "step": step}))

    threads = [threading.Thread(target=ask, args=(robot,)) for robot in robots]
    for t in threads:
        t.start()
        if not side_by_side:
            t.join()
    for t in threads:
        t.join()
    return chunks


def test_a_robots_chunks_do_not_depend_on_the_robots_beside_it(processes, run_id, checkpoints):
    """Noise from each robot's own episode stream, batches at a fixed size: robots asking side by side get, to the
    bit, the chunks each gets alone (a shared generator or a batch of another size would change them)."""
    from shared.bus import Bus, BusConfig
    from shared.ports import free_port

    robots, runs = ("r0", "r1", "r2", "r3"), []
    for side_by_side in (False, True):
        port = free_port()
        server = start(processes, "services.policy", run_id, port, "--checkpoint", checkpoints["policy"],
                       "--max-batch", "4", "--fixed-batch")
        with Bus(BusConfig(connect=(f"tcp/127.0.0.1:{port}",), listen=("tcp/127.0.0.1:0",)), run_id) as bus:
            runs.append(_robot_chunks(bus, robots, 40, side_by_side))
            info = bus.client(bus.keys.service_op("policy", "0", "info"), Reply, "policy").call(Command(name="info"))
        server.terminate()
        server.wait(timeout=10)
    alone, together = runs
    assert info.data["mean_batch"] > 1, info.data  # the robots did share batches
    for robot in robots:
        np.testing.assert_array_equal(np.stack(alone[robot]), np.stack(together[robot]))
    assert not np.array_equal(alone["r0"][0], alone["r1"][0])  # each robot its own noise


def test_a_seeded_episodes_chunks_depend_on_its_seed_not_its_robot_or_history(processes, run_id, port, bus,
                                                                              checkpoints):
    """A sim's observations carry their episode's seed: the server draws that episode's noise from a stream of
    the seed, so a resumed run or another robot plays the episode as an uninterrupted run did."""
    start(processes, "services.policy", run_id, port, "--checkpoint", checkpoints["policy"])
    client = PolicyClient(bus, bus.keys.policy("stack3"))
    assert client.wait_available(10)

    def episode(robot, index, seed):
        return np.stack([client.sample({**observation(step), "robot_id": robot, "episode": index, "seed": seed,
                                        "step": step}) for step in range(3)])

    first = episode("r0", 0, 42)
    other = episode("r1", 1, 5)  # another seed first, on the robot that plays seed 42 next
    np.testing.assert_array_equal(episode("r1", 2, 42), first)
    assert not np.array_equal(other, first)


def test_a_servers_noise_scale_sets_the_std_of_the_noise_it_draws_not_of_a_requests_own(processes, run_id, port,
                                                                                         bus, checkpoints):
    start(processes, "services.policy", run_id, port, "--checkpoint", checkpoints["policy"], "--noise-scale", "0.3")
    client = PolicyClient(bus, bus.keys.policy("stack3"))
    assert client.wait_available(10)
    local = load_checkpoint(checkpoints["policy"], kind="policy")
    episode = {**observation(1), "robot_id": "r0", "episode": 0, "seed": 5}
    np.testing.assert_allclose(client.sample(episode), EpisodeNoise(local, 0.3).sample(episode), atol=1e-5)
    assert not np.allclose(EpisodeNoise(local, 0.3).sample(episode), EpisodeNoise(local).sample(episode), atol=1e-3)
    noise = np.random.default_rng(0).standard_normal((HORIZON, 7)).astype(np.float32)
    np.testing.assert_allclose(client.sample(episode, noise), local.sample(episode, noise), atol=1e-5)
    info = bus.client(bus.keys.service_op("policy", "0", "info"), Reply, "policy").call(Command(name="info")).data
    assert info["noise_scale"] == 0.3


def test_noise_of_the_wrong_shape_is_refused_by_name(processes, run_id, port, bus, checkpoints):
    start(processes, "services.policy", run_id, port, "--checkpoint", checkpoints["policy"])
    client = PolicyClient(bus, bus.keys.policy("stack3"))
    assert client.wait_available(10)
    with pytest.raises(RemoteError, match="noise") as err:
        client.sample(observation(0), np.zeros((8, 7), np.float32))
    assert err.value.field == "noise"
    assert client.sample(observation(0)).shape == (HORIZON, 7)


def test_hot_reload_under_concurrent_requests_drops_nothing(processes, run_id, port, bus, checkpoints):
    start(processes, "services.policy", run_id, port, "--checkpoint", checkpoints["policy"], "--max-batch", "4")
    clients = [PolicyClient(bus, bus.keys.policy("stack3"), timeout=20) for _ in range(4)]
    assert clients[0].wait_available(10)
    seen: dict[int, list[str]] = {i: [] for i in range(len(clients))}  # per client: its replies in order
    errors, stop = [], threading.Event()

    def hammer(client, index):
        while not stop.is_set():
            try:
                client.sample(observation(index))
                seen[index].append(client.last_checkpoint)
            except Exception as exc:  # the test's point: there must be none
                errors.append(exc)

    threads = [threading.Thread(target=hammer, args=(c, i)) for i, c in enumerate(clients)]
    for t in threads:
        t.start()
    time.sleep(0.5)
    new = load_checkpoint(checkpoints["policy_b"], kind="policy").checkpoint_id
    announcer = bus.latched_publisher(bus.keys.checkpoint("policy/stack3"))
    announcer.put(CheckpointAnnouncement(model="policy/stack3", checkpoint_id=new, path=checkpoints["policy_b"]))
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and not all(s and s[-1] == new for s in seen.values()):
        time.sleep(0.05)
    time.sleep(0.3)
    stop.set()
    for t in threads:
        t.join()
    assert errors == []
    for replies in seen.values():
        # each client saw the old checkpoint, then (once the reload landed) only the new one
        assert replies[0] != new and replies[-1] == new
        switched = replies.index(new)
        assert all(c == new for c in replies[switched:])


def test_server_without_checkpoint_loads_the_announced_one(processes, run_id, port, bus, checkpoints):
    announcer = bus.latched_publisher(bus.keys.checkpoint("policy/stack3"))
    start(processes, "services.policy", run_id, port)
    client = PolicyClient(bus, bus.keys.policy("stack3"))
    assert client.wait_available(10)
    with pytest.raises(RemoteError, match="no policy checkpoint loaded yet"):
        client.sample(observation())
    announcer.put(CheckpointAnnouncement(model="policy/stack3", checkpoint_id="x", path=checkpoints["policy"]))
    deadline = time.monotonic() + 20
    while True:
        try:
            client.sample(observation())
            break
        except RemoteError:
            assert time.monotonic() < deadline
            time.sleep(0.1)


def test_skills_server_lists_and_serves_each_skill(processes, run_id, port, bus, checkpoints):
    start(processes, "services.skills", run_id, port, "--checkpoint", checkpoints["skills"])
    library = SkillLibraryClient(bus)
    assert library.wait_available(10)
    assert library.descriptions() == SKILLS
    local = load_checkpoint(checkpoints["skills"], kind="skill")
    noise = np.zeros((HORIZON, 7), np.float32)
    obs = observation(2)
    np.testing.assert_allclose(library.sample("pick_red", obs, noise),
                               local.for_skill("pick_red").sample(obs, noise), atol=1e-5)
    assert library.sample("place_red_on_green", obs).shape == (HORIZON, 7)
    in_process = SkillLibrary(local)  # the shooter's SkillLibrary interface without a network
    assert in_process.descriptions() == library.descriptions()
    np.testing.assert_allclose(in_process.sample("pick_red", obs, noise), library.sample("pick_red", obs, noise),
                               atol=1e-5)


def test_value_server_scores_like_the_local_model(processes, run_id, port, bus, checkpoints):
    start(processes, "services.value", run_id, port, "--checkpoint", checkpoints["value"])
    critic = ValueClient(bus, "stack3")
    assert critic.wait_available(10)
    obs = observation(3)
    chunk = np.zeros((HORIZON, 7), np.float32)
    score = critic.score(obs, chunk)
    assert np.isfinite(score.value) and score.predicted_state.shape == (9,) and score.checkpoint
    local = load_checkpoint(checkpoints["value"], kind="value")
    assert np.isfinite(local.value(obs, chunk)) and isinstance(local.value(obs, chunk), float)  # the Critic side
    with pytest.raises(RemoteError, match="actions: shape"):
        critic.value(obs, np.zeros((8, 7), np.float32))
