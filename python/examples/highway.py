"""highway-env's ``highway-fast-v0`` served to metapolicy, with four hand-written
basis controllers over its discrete meta-actions (0 LANE_LEFT, 1 IDLE, 2 LANE_RIGHT,
3 FASTER, 4 SLOWER). Each is competent somewhere and fails somewhere:

- ``keep-lane``: holds its lane at a safe time gap: never crashes into the car in
  front, but crawls behind it;
- ``overtake-left`` / ``overtake-right``: change lane towards a free side lane when the
  car ahead is close, else speed up: fast, but blind to cars coming up the other lane;
- ``slow-down``: brakes: safe, and slow.

Run: ``python python/examples/highway.py`` (a worker starts it when the config's
``[domain] command`` names it). ``HIGHWAY_VEHICLES`` and ``HIGHWAY_DURATION`` shrink
the scene (defaults 20 vehicles, 30 s: highway-fast-v0's own).
"""

from __future__ import annotations

import os

import gymnasium as gym
import highway_env  # noqa: F401  (registers the environments)
import numpy as np

from metapolicy_env import serve

LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER = range(5)
#: Seconds of headway below which a controller will not follow closer.
SAFE_GAP_S = 1.5


def make_env() -> gym.Env:
    return gym.make(
        "highway-fast-v0",
        config={
            "vehicles_count": int(os.environ.get("HIGHWAY_VEHICLES", "20")),
            "duration": int(os.environ.get("HIGHWAY_DURATION", "30")),
        },
    )


def _ego(env: gym.Env):
    return env.unwrapped.vehicle


def _gap_s(env: gym.Env, lane_index) -> float:
    """Seconds of headway to the car in front in ``lane_index`` (inf when none)."""
    ego = _ego(env)
    front, _ = env.unwrapped.road.neighbour_vehicles(ego, lane_index)
    if front is None:
        return float("inf")
    distance = front.position[0] - ego.position[0] - ego.LENGTH
    return distance / max(ego.speed, 1.0)


def _side_lane(env: gym.Env, offset: int):
    ego = _ego(env)
    lanes = env.unwrapped.road.network.all_side_lanes(ego.lane_index)
    index = ego.lane_index[2] + offset
    if 0 <= index < len(lanes):
        return (ego.lane_index[0], ego.lane_index[1], index)
    return None


def keep_lane(env: gym.Env, obs) -> int:
    gap = _gap_s(env, _ego(env).lane_index)
    if gap < SAFE_GAP_S:
        return SLOWER
    return FASTER if gap > 2 * SAFE_GAP_S else IDLE


def _overtake(offset: int, action: int):
    def controller(env: gym.Env, obs) -> int:
        ego = _ego(env)
        if _gap_s(env, ego.lane_index) < 2 * SAFE_GAP_S:
            side = _side_lane(env, offset)
            if side is not None and _gap_s(env, side) > 2 * SAFE_GAP_S:
                return action
            return SLOWER
        return FASTER

    return controller


def slow_down(env: gym.Env, obs) -> int:
    return SLOWER


def _position(env: gym.Env) -> tuple[float, float]:
    x, y = _ego(env).position
    return float(x), float(y)


if __name__ == "__main__":
    serve(
        make_env,
        {
            "keep-lane": keep_lane,
            "overtake-left": _overtake(-1, LANE_LEFT),
            "overtake-right": _overtake(+1, LANE_RIGHT),
            "slow-down": slow_down,
        },
        # highway-fast-v0: 1 decision a second for `duration` seconds.
        horizon=int(os.environ.get("HIGHWAY_DURATION", "30")),
        reward_bound=1.0,
        success=lambda env, info, terminated, truncated: not info["crashed"],
        measures={
            "crashed": lambda env, info: float(info["crashed"]),
            "distance": lambda env, info: float(_ego(env).position[0]),
            "speed": lambda env, info: float(info["speed"]),
        },
        position=_position,
    )
