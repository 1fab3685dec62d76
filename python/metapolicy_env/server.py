"""The environment server: any Gymnasium environment, and the basis policies that come
with it, served to metapolicy's rollout workers over proto/environment.proto.

One session (a bidirectional stream) is one environment instance: ``make_env()`` is
called when a worker says hello and the instance is closed when its stream ends. A
worker thread holds one session for as long as it runs, so episodes reuse the
instance, as Gymnasium's vector environments do.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Mapping
from concurrent import futures
from dataclasses import dataclass, field
from typing import Any

import grpc
import gymnasium as gym
import numpy as np

from . import protocol, spaces

#: ``(env, observation) -> action``: a basis policy that lives beside the environment
#: (a hand-written controller may read ``env.unwrapped``'s state as well).
BasisPolicy = Callable[[gym.Env, Any], Any]
#: ``(env, info, terminated, truncated) -> bool``: whether the episode reached its goal.
SuccessRule = Callable[[gym.Env, Mapping[str, Any], bool, bool], bool]
#: ``(env, info) -> float``: a measure of the episode reported with every observation.
Measure = Callable[[gym.Env, Mapping[str, Any]], float]
#: ``env -> (x, y)``: where the agent is, for switching maps.
Position = Callable[[gym.Env], tuple[float, float]]

#: The line the server prints (and flushes) on stdout once it listens; a worker that
#: started it reads the address from it.
READY_PREFIX = "metapolicy-env listening on "

#: Environment variables a worker sets when it starts the server as its child.
LISTEN_VARIABLE = "METAPOLICY_ENV_LISTEN"
PARENT_VARIABLE = "METAPOLICY_ENV_PARENT"


def _info_success(env: gym.Env, info: Mapping[str, Any], terminated: bool, truncated: bool) -> bool:
    return bool(info.get("is_success", False))


@dataclass
class Environment:
    """What one server offers: how to make the environment, and what comes with it."""

    make_env: Callable[[], gym.Env]
    basis_policies: Mapping[str, BasisPolicy] = field(default_factory=dict)
    success: SuccessRule = _info_success
    measures: Mapping[str, Measure] = field(default_factory=dict)
    position: Position | None = None
    horizon: int | None = None
    reward_bound: float = 0.0
    name: str | None = None

    def spec(self) -> Any:
        """The spec, from one instance made (and closed) for the purpose."""
        env = self.make_env()
        try:
            low, high = spaces.observation_bounds(env.observation_space)
            action = spaces.action_space_message(env.action_space)
            horizon = self.horizon
            if horizon is None and env.spec is not None:
                horizon = env.spec.max_episode_steps
            if horizon is None or horizon < 1:
                raise ValueError(
                    "the environment has no max_episode_steps: pass horizon= to serve()"
                )
            if not (np.isfinite(self.reward_bound) and self.reward_bound >= 0):
                raise ValueError(f"reward_bound must be a finite number >= 0, got {self.reward_bound}")
            name = self.name or (env.spec.id if env.spec is not None else type(env.unwrapped).__name__)
        finally:
            env.close()
        return protocol.Spec(
            protocol_version=protocol.PROTOCOL_VERSION,
            name=name,
            observation=protocol.Bounds(low=low.tolist(), high=high.tolist()),
            action=action,
            basis_policies=list(self.basis_policies),
            horizon=int(horizon),
            reward_bound=float(self.reward_bound),
            measures=list(self.measures),
        )


class _Session:
    """One worker's environment instance and the episode it is in."""

    def __init__(self, environment: Environment) -> None:
        self.environment = environment
        self.env = environment.make_env()
        self.ended = True

    def close(self) -> None:
        self.env.close()

    def reset(self, seed: int) -> Any:
        observation, info = self.env.reset(seed=seed)
        # A basis policy that samples a space must draw the same in every session
        # (episodes run wherever the scheduler puts them).
        self.env.action_space.seed(seed)
        self.env.observation_space.seed(seed)
        self.ended = False
        return self._observation(observation, info, 0.0, False, False)

    def step(self, message: Any) -> Any:
        if self.ended:
            raise spaces.SpaceError("step: the episode has ended (or was never reset)")
        action = spaces.decode_action(self.env.action_space, message.action)
        observation, reward, terminated, truncated, info = self.env.step(action)
        reward = float(reward)
        if not np.isfinite(reward):
            raise spaces.SpaceError(f"the environment's reward is {reward}, not a finite number")
        self.ended = bool(terminated or truncated)
        return self._observation(observation, info, reward, bool(terminated), bool(truncated))

    def _observation(self, observation: Any, info: Mapping[str, Any], reward: float, terminated: bool, truncated: bool) -> Any:
        environment, env = self.environment, self.env
        values = spaces.flatten_observation(env.observation_space, observation)
        basis_actions = []
        if not self.ended:
            for name, policy in environment.basis_policies.items():
                action = policy(env, observation)
                basis_actions.append(spaces.encode_action(env.action_space, action, f"basis policy {name!r}"))
        measures = []
        for name, measure in environment.measures.items():
            value = float(measure(env, info))
            if not np.isfinite(value):
                raise spaces.SpaceError(f"measure {name!r} is {value}, not a finite number")
            measures.append(value)
        position: list[float] = []
        if environment.position is not None:
            position = [float(x) for x in environment.position(env)]
            if len(position) != 2 or not all(np.isfinite(position)):
                raise spaces.SpaceError(f"position() returned {position}, not two finite numbers")
        success = self.ended and bool(environment.success(env, info, terminated, truncated))
        return protocol.Observation(
            values=values,
            reward=reward,
            terminated=terminated,
            truncated=truncated,
            success=success,
            basis_actions=basis_actions,
            measures=measures,
            position=position,
        )


class EnvironmentService:
    """The ``Environment`` gRPC service over one :class:`Environment`."""

    def __init__(self, environment: Environment) -> None:
        self.environment = environment
        self.spec = environment.spec()

    def session(self, requests: Iterator[Any], context: grpc.ServicerContext) -> Iterator[Any]:
        session: _Session | None = None
        try:
            for request in requests:
                kind = request.WhichOneof("body")
                try:
                    if kind == "hello":
                        if request.hello.protocol_version != protocol.PROTOCOL_VERSION:
                            raise ValueError(
                                f"hello.protocol_version: the worker speaks version "
                                f"{request.hello.protocol_version}, this server {protocol.PROTOCOL_VERSION}"
                            )
                        if session is None:
                            session = _Session(self.environment)
                        yield protocol.EnvironmentReply(spec=self.spec)
                    elif session is None:
                        raise ValueError(f"{kind or 'an empty message'} before hello")
                    elif kind == "reset":
                        yield protocol.EnvironmentReply(observation=session.reset(request.reset.seed))
                    elif kind == "step":
                        yield protocol.EnvironmentReply(observation=session.step(request.step))
                    else:
                        raise ValueError("a request with no body")
                except Exception as e:  # the worker learns what went wrong; the session ends
                    yield protocol.EnvironmentReply(error=f"{type(e).__name__}: {e}")
                    return
        finally:
            if session is not None:
                session.close()


@dataclass
class RunningServer:
    """A started server: its address, and how to stop it."""

    address: str
    server: grpc.Server

    def stop(self, grace: float | None = 1.0) -> None:
        self.server.stop(grace).wait()

    def wait(self) -> None:
        self.server.wait_for_termination()


def start(environment: Environment, address: str = "127.0.0.1:0", max_sessions: int = 8) -> RunningServer:
    """Starts serving ``environment`` on ``address`` (port 0: any free port)."""
    service = EnvironmentService(environment)
    options = [
        ("grpc.max_send_message_length", protocol.MAX_MESSAGE_BYTES),
        ("grpc.max_receive_message_length", protocol.MAX_MESSAGE_BYTES),
    ]
    server = grpc.server(
        futures.ThreadPoolExecutor(max_workers=max_sessions),
        options=options,
        maximum_concurrent_rpcs=max_sessions,
    )
    handler = grpc.method_handlers_generic_handler(
        f"{protocol.PACKAGE}.Environment",
        {
            "Session": grpc.stream_stream_rpc_method_handler(
                service.session,
                request_deserializer=protocol.EnvironmentRequest.FromString,
                response_serializer=protocol.EnvironmentReply.SerializeToString,
            )
        },
    )
    server.add_generic_rpc_handlers((handler,))
    port = server.add_insecure_port(address)
    if port == 0:
        raise OSError(f"cannot listen on {address}")
    server.start()
    host = address.rsplit(":", 1)[0]
    return RunningServer(address=f"{host}:{port}", server=server)


def serve(
    make_env: Callable[[], gym.Env],
    basis_policies: Mapping[str, BasisPolicy] | None = None,
    *,
    success: SuccessRule | None = None,
    measures: Mapping[str, Measure] | None = None,
    position: Position | None = None,
    horizon: int | None = None,
    reward_bound: float = 0.0,
    name: str | None = None,
    address: str | None = None,
    max_sessions: int = 8,
) -> None:
    """Serves ``make_env``'s environments until SIGTERM or SIGINT.

    ``basis_policies`` maps names to ``(env, observation) -> action`` callables,
    offered to the meta-policy in this order. ``success`` says whether an ended
    episode reached its goal (default: ``info["is_success"]``), ``measures`` are
    reported per step (e.g. ``{"crashed": lambda env, info: info["crashed"]}``),
    ``horizon`` caps episodes (default: the env's ``max_episode_steps``).

    ``address`` defaults to ``$METAPOLICY_ENV_LISTEN`` or ``127.0.0.1:0``; the
    server prints ``metapolicy-env listening on HOST:PORT`` once it listens. Started
    by a worker (``$METAPOLICY_ENV_PARENT`` set), it also stops when that worker is
    gone, so no environment outlives the run.
    """
    environment = Environment(
        make_env=make_env,
        basis_policies=dict(basis_policies or {}),
        success=success or _info_success,
        measures=dict(measures or {}),
        position=position,
        horizon=horizon,
        reward_bound=reward_bound,
        name=name,
    )
    running = start(environment, address or os.environ.get(LISTEN_VARIABLE, "127.0.0.1:0"), max_sessions)
    print(f"{READY_PREFIX}{running.address}", flush=True)
    stopped = threading.Event()

    def stop(*_: Any) -> None:
        if not stopped.is_set():
            stopped.set()
            running.server.stop(0.5)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    if os.environ.get(PARENT_VARIABLE) is not None:
        # The process that started us: the worker, or a wrapper it started (bash,
        # uv run) that does not exec us.
        threading.Thread(target=_watch_parent, args=(os.getppid(), stop), daemon=True).start()
    running.wait()
    sys.stdout.flush()


def _watch_parent(parent: int, stop: Callable[[], None]) -> None:
    """Stops the server once the worker that started it has gone (its child is re-parented)."""
    while os.getppid() == parent:
        threading.Event().wait(0.5)
    stop()
