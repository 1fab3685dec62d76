"""Gymnasium spaces as the protocol describes them: observations flattened to vectors
of floats, actions either an index (``Discrete``) or a flat vector (``Box``).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from . import protocol


class SpaceError(ValueError):
    """A space, an observation or an action the protocol cannot carry."""


def observation_bounds(space: gym.Space) -> tuple[np.ndarray, np.ndarray]:
    """The flattened observation's low and high bounds (possibly infinite)."""
    try:
        flat = gym.spaces.flatten_space(space)
    except NotImplementedError as e:
        raise SpaceError(f"observation space {space} cannot be flattened: {e}") from e
    if not isinstance(flat, gym.spaces.Box):
        raise SpaceError(f"observation space {space} does not flatten to a box")
    return flat.low.astype(np.float64).ravel(), flat.high.astype(np.float64).ravel()


def flatten_observation(space: gym.Space, observation: Any) -> list[float]:
    values = np.asarray(gym.spaces.flatten(space, observation), dtype=np.float64).ravel()
    if not np.all(np.isfinite(values)):
        bad = int(np.flatnonzero(~np.isfinite(values))[0])
        raise SpaceError(f"observation value {bad} is {values[bad]}, not a finite number")
    return values.tolist()


def action_space_message(space: gym.Space) -> Any:
    if isinstance(space, gym.spaces.Discrete):
        if int(space.start) != 0:
            raise SpaceError(f"action space {space}: only Discrete spaces starting at 0 are supported")
        return protocol.ActionSpace(discrete=int(space.n))
    if isinstance(space, gym.spaces.Box):
        low = space.low.astype(np.float64).ravel()
        high = space.high.astype(np.float64).ravel()
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise SpaceError(f"action space {space}: a continuous action space needs finite bounds")
        return protocol.ActionSpace(continuous=protocol.Bounds(low=low.tolist(), high=high.tolist()))
    raise SpaceError(f"action space {space}: only Discrete and Box action spaces are supported")


def encode_action(space: gym.Space, action: Any, who: str) -> Any:
    """``action`` (from ``who``, for the error) as a protocol message, checked against ``space``."""
    if isinstance(space, gym.spaces.Discrete):
        try:
            index = int(np.asarray(action).item())
        except (TypeError, ValueError) as e:
            raise SpaceError(f"{who} returned {action!r}, not an action of {space}") from e
        if not space.contains(np.int64(index)):
            raise SpaceError(f"{who} returned {index}, outside {space}")
        return protocol.Action(discrete=index)
    values = np.asarray(action, dtype=np.float64).ravel()
    if values.shape != (int(np.prod(space.shape)),) or not np.all(np.isfinite(values)):
        raise SpaceError(f"{who} returned {action!r}, not a finite action of {space}")
    low, high = space.low.ravel(), space.high.ravel()
    if np.any(values < low) or np.any(values > high):
        raise SpaceError(f"{who} returned {values.tolist()}, outside {space}")
    return protocol.Action(continuous=protocol.Vector(values=values.tolist()))


def decode_action(space: gym.Space, message: Any) -> Any:
    """The worker's action, in the form ``env.step`` takes; out of range is an error.

    A continuous action is clipped to the box, as Stable-Baselines3 does for Gaussian
    policies: the network's samples are unbounded.
    """
    kind = message.WhichOneof("kind")
    if isinstance(space, gym.spaces.Discrete):
        if kind != "discrete":
            raise SpaceError(f"step.action: expected a discrete action of {space}, got {kind or 'none'}")
        if message.discrete >= space.n:
            raise SpaceError(f"step.action: {message.discrete} is outside {space}")
        return int(message.discrete)
    if kind != "continuous":
        raise SpaceError(f"step.action: expected a continuous action of {space}, got {kind or 'none'}")
    values = np.asarray(message.continuous.values, dtype=np.float64)
    size = int(np.prod(space.shape))
    if values.shape != (size,):
        raise SpaceError(f"step.action: {values.size} values, the action space {space} takes {size}")
    if not np.all(np.isfinite(values)):
        raise SpaceError(f"step.action: {values.tolist()} has a non-finite value")
    return np.clip(values, space.low.ravel(), space.high.ravel()).reshape(space.shape).astype(space.dtype)
