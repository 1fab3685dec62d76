"""The server, spoken to as a worker speaks to it."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from metapolicy_env import protocol
from metapolicy_env.server import Environment, start

from .conftest import Client, Corridor, corridor_environment


def hello() -> dict:
    return {"hello": protocol.Hello(protocol_version=protocol.PROTOCOL_VERSION)}


def test_hello_answers_with_the_spec(client: Client) -> None:
    spec = client.send(**hello()).spec
    assert spec.protocol_version == protocol.PROTOCOL_VERSION
    assert list(spec.observation.low) == [0.0] and list(spec.observation.high) == [10.0]
    assert spec.action.WhichOneof("kind") == "discrete" and spec.action.discrete == 2
    assert list(spec.basis_policies) == ["right", "left"]
    assert spec.horizon == 30


def test_reset_is_determined_by_its_seed_and_offers_the_basis_actions(client: Client) -> None:
    client.send(**hello())
    first = client.send(reset=protocol.Reset(seed=7)).observation
    again = client.send(reset=protocol.Reset(seed=7)).observation
    assert list(first.values) == list(again.values)
    starts = {client.send(reset=protocol.Reset(seed=s)).observation.values[0] for s in range(20)}
    assert len(starts) > 1, "different seeds, different starts"
    assert [a.discrete for a in first.basis_actions] == [1, 0]
    assert first.reward == 0.0 and not first.terminated


def test_an_episode_runs_to_its_goal_with_success(client: Client) -> None:
    client.send(**hello())
    obs = client.send(reset=protocol.Reset(seed=3)).observation
    steps = 0
    while not (obs.terminated or obs.truncated):
        obs = client.send(step=protocol.Step(action=protocol.Action(discrete=1))).observation
        steps += 1
    assert obs.values[0] == 10.0 and obs.success and obs.reward == 1.0
    assert list(obs.basis_actions) == [], "no basis actions once the episode has ended"
    assert 6 <= steps <= 10
    # A step after the end is refused and ends the session.
    reply = client.send(step=protocol.Step(action=protocol.Action(discrete=1)))
    assert "episode has ended" in reply.error


@pytest.mark.parametrize(
    "action, message",
    [
        (protocol.Action(discrete=2), "step.action: 2 is outside Discrete(2)"),
        (protocol.Action(continuous=protocol.Vector(values=[0.5])), "expected a discrete action"),
        (protocol.Action(), "got none"),
    ],
)
def test_a_bad_action_is_an_error_naming_it(client: Client, action, message: str) -> None:
    client.send(**hello())
    client.send(reset=protocol.Reset(seed=0))
    reply = client.send(step=protocol.Step(action=action))
    assert reply.WhichOneof("body") == "error" and message in reply.error, reply.error


def test_a_wrong_protocol_version_or_a_step_before_hello_is_refused(corridor_server) -> None:
    c = Client(corridor_server.address)
    assert "protocol_version" in c.send(hello=protocol.Hello(protocol_version=99)).error
    c.close()
    c = Client(corridor_server.address)
    assert "before hello" in c.send(reset=protocol.Reset(seed=0)).error
    c.close()


def test_a_basis_policy_out_of_range_is_an_error_naming_it() -> None:
    running = start(corridor_environment(basis_policies={"broken": lambda env, obs: 5}))
    try:
        c = Client(running.address)
        c.send(**hello())
        reply = c.send(reset=protocol.Reset(seed=0))
        assert "basis policy 'broken' returned 5, outside Discrete(2)" in reply.error, reply.error
        c.close()
    finally:
        running.stop(0)


def test_sessions_are_separate_environments(corridor_server) -> None:
    a, b = Client(corridor_server.address), Client(corridor_server.address)
    a.send(**hello()), b.send(**hello())
    xa = a.send(reset=protocol.Reset(seed=11)).observation.values[0]
    b.send(reset=protocol.Reset(seed=12))
    for _ in range(3):
        b.send(step=protocol.Step(action=protocol.Action(discrete=1)))
    after = a.send(step=protocol.Step(action=protocol.Action(discrete=1))).observation.values[0]
    assert after == min(10.0, xa + 1.0)
    a.close(), b.close()


def test_continuous_actions_are_clipped_and_measures_reported() -> None:
    env = Environment(
        make_env=lambda: gym.make("Pendulum-v1"),
        basis_policies={"zero": lambda env, obs: np.zeros(1, dtype=np.float32)},
        measures={"cos": lambda env, info: float(np.cos(env.unwrapped.state[0]))},
    )
    running = start(env)
    try:
        c = Client(running.address)
        spec = c.send(**hello()).spec
        assert list(spec.action.continuous.low) == [-2.0] and spec.horizon == 200
        assert list(spec.measures) == ["cos"]
        c.send(reset=protocol.Reset(seed=1))
        obs = c.send(step=protocol.Step(action=protocol.Action(continuous=protocol.Vector(values=[50.0])))).observation
        assert len(obs.values) == 3 and len(obs.measures) == 1
        assert obs.basis_actions[0].continuous.values == [0.0]
        nan = c.send(step=protocol.Step(action=protocol.Action(continuous=protocol.Vector(values=[float("nan")]))))
        assert "non-finite" in nan.error
        c.close()
    finally:
        running.stop(0)


def test_an_environment_without_a_horizon_is_refused() -> None:
    with pytest.raises(ValueError, match="horizon"):
        Environment(make_env=Corridor).spec()
