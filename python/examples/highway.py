"""highway-env's ``highway-fast-v0`` served to metapolicy, with four hand-written
basis controllers over its discrete meta-actions (0 LANE_LEFT, 1 IDLE, 2 LANE_RIGHT,
3 FASTER, 4 SLOWER). Each is competent somewhere and fails somewhere:

- ``keep-lane``: holds its lane at a safe time gap: it does not crash into the car
  in front, but stays behind it;
- ``overtake-left`` / ``overtake-right``: pass on their side when the car ahead is
  close and that side is free; where it is not (no lane there, or a car ahead there
  too) they hold their speed and brake late: fast, and a crash risk;
- ``slow-down``: brakes: safe, and the slowest.

Run: ``python python/examples/highway.py [--vehicles N] [--duration S]`` (a worker
starts it when the config's ``[domain] command`` names it; configs/highway_meta.toml
does). The defaults are highway-fast-v0's own (20 vehicles, 30 s); the example's
configs use 10 vehicles and 20 s, which this machine steps about twice as fast.
Each episode reports two measures: ``crashed`` (0 or 1) and ``distance`` (metres the
ego car travelled).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import highway_env  # noqa: F401  (registers the environments)
import numpy as np

from metapolicy_env import serve

LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER = range(5)
#: Seconds of headway below which a controller will not follow closer.
SAFE_GAP_S = 1.5
#: Seconds of headway at which an overtaking controller that cannot pass brakes.
LATE_GAP_S = 1.0


class Odometer(gym.Wrapper):
    """Remembers where the ego car started, for the distance it travels."""

    start_x = 0.0

    def reset(self, **kwargs):
        out = super().reset(**kwargs)
        self.start_x = float(self.unwrapped.vehicle.position[0])
        return out


def make_env(vehicles: int, duration: int) -> gym.Env:
    return Odometer(
        gym.make(
            "highway-fast-v0",
            config={"vehicles_count": vehicles, "duration": duration},
        )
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
    """Passes on one side when blocked, and presses on when it cannot (no lane on
    that side, or the car ahead there is close too): fast where that side is open,
    a crash risk where it is not."""

    def controller(env: gym.Env, obs) -> int:
        ego = _ego(env)
        if _gap_s(env, ego.lane_index) < 2 * SAFE_GAP_S:
            side = _side_lane(env, offset)
            if side is not None and _gap_s(env, side) > 2 * SAFE_GAP_S:
                return action
            # Brakes late: only once the gap is below a second.
            return SLOWER if _gap_s(env, ego.lane_index) < LATE_GAP_S else IDLE
        return FASTER

    return controller


def slow_down(env: gym.Env, obs) -> int:
    return SLOWER


def _position(env: gym.Env) -> tuple[float, float]:
    x, y = _ego(env).position
    return float(x), float(y)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", type=int, default=20, help="other vehicles")
    parser.add_argument("--duration", type=int, default=30, help="episode seconds")
    args = parser.parse_args()
    serve(
        lambda: make_env(args.vehicles, args.duration),
        {
            "keep-lane": keep_lane,
            "overtake-left": _overtake(-1, LANE_LEFT),
            "overtake-right": _overtake(+1, LANE_RIGHT),
            "slow-down": slow_down,
        },
        # highway-fast-v0: 1 decision a second for `duration` seconds.
        horizon=args.duration,
        reward_bound=1.0,
        success=lambda env, info, terminated, truncated: not info["crashed"],
        # An episode's measure is its value after the last step.
        measures={
            "crashed": lambda env, info: float(info["crashed"]),
            "distance": lambda env, info: float(_ego(env).position[0]) - env.start_x,
        },
        position=_position,
    )
