"""A small deterministic environment and a client that speaks the protocol."""

from __future__ import annotations

from typing import Any

import grpc
import gymnasium as gym
import numpy as np
import pytest

from metapolicy_env import protocol
from metapolicy_env.server import Environment, start


class Corridor(gym.Env):
    """A walk on 0..10 from a seeded start: action 1 steps right, 0 left; 10 is the goal."""

    observation_space = gym.spaces.Box(low=0.0, high=10.0, shape=(1,), dtype=np.float64)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.x = float(self.np_random.integers(0, 5))
        return np.array([self.x]), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.x = min(10.0, max(0.0, self.x + (1.0 if action == 1 else -1.0)))
        done = self.x >= 10.0
        return np.array([self.x]), (1.0 if done else -0.1), done, False, {"is_success": done}


def corridor_environment(**kwargs: Any) -> Environment:
    return Environment(
        make_env=Corridor,
        basis_policies=kwargs.pop("basis_policies", {"right": lambda env, obs: 1, "left": lambda env, obs: 0}),
        horizon=kwargs.pop("horizon", 30),
        **kwargs,
    )


class Client:
    """One session, request by request."""

    def __init__(self, address: str) -> None:
        self.channel = grpc.insecure_channel(address)
        self.requests: list[Any] = []
        self._queue: "queue.Queue[Any]" = __import__("queue").Queue()
        call = self.channel.stream_stream(
            protocol.SESSION_METHOD,
            request_serializer=protocol.EnvironmentRequest.SerializeToString,
            response_deserializer=protocol.EnvironmentReply.FromString,
        )
        self.replies = call(iter(self._queue.get, None))

    def send(self, **body: Any) -> Any:
        self._queue.put(protocol.EnvironmentRequest(**body))
        return next(self.replies)

    def close(self) -> None:
        self._queue.put(None)
        self.channel.close()


@pytest.fixture
def corridor_server():
    running = start(corridor_environment())
    yield running
    running.stop(0)


@pytest.fixture
def client(corridor_server):
    c = Client(corridor_server.address)
    yield c
    c.close()
