"""A small Gymnasium environment served with metapolicy_env, for the external-domain
tests: a walk on a 10 x 10 grid from a seeded start to the corner (9, 9), with three
basis policies of its own (east, north, and a greedy one that is right half the time).

WALK_CRASH_MARKER / WALK_CRASH_AT: the first server process to take its
WALK_CRASH_AT-th step creates the marker file and dies (os._exit), mid-episode: the
fault the tests inject.

WALK_HORIZON: the horizon the server states (40); WALK_ENDLESS_MARKER: once that file
exists, no episode reaches the corner (for the tests of stops in long episodes).
"""

import os

import gymnasium as gym
import numpy as np

from metapolicy_env import serve

MOVES = [(1, 0), (0, 1), (-1, 0), (0, -1)]


class Walk(gym.Env):
    observation_space = gym.spaces.Box(low=0.0, high=9.0, shape=(2,), dtype=np.float64)
    action_space = gym.spaces.Discrete(4)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.p = self.np_random.integers(0, 6, size=2).astype(np.float64)
        return self.p.copy(), {}

    def step(self, action):
        crash_once()
        dx, dy = MOVES[int(action)]
        self.p = np.clip(self.p + (dx, dy), 0.0, 9.0)
        done = bool(self.p[0] == 9.0 and self.p[1] == 9.0) and not endless()
        return self.p.copy(), 5.0 if done else -0.1, done, False, {"is_success": done}


steps = 0


def crash_once():
    global steps
    steps += 1
    marker, at = os.environ.get("WALK_CRASH_MARKER"), os.environ.get("WALK_CRASH_AT")
    if marker and at and steps == int(at):
        try:
            os.close(os.open(marker, os.O_CREAT | os.O_EXCL))
        except FileExistsError:
            return
        os._exit(3)


def endless():
    marker = os.environ.get("WALK_ENDLESS_MARKER")
    return bool(marker) and os.path.exists(marker)


def greedy(env, obs):
    # East until the column, then north; a coin flip (the env's own seeded rng) when both.
    x, y = obs
    if x < 9 and y < 9:
        return int(env.unwrapped.np_random.integers(0, 2))
    return 0 if x < 9 else 1


if __name__ == "__main__":
    serve(
        Walk,
        {"east": lambda env, obs: 0, "north": lambda env, obs: 1, "greedy": greedy},
        horizon=int(os.environ.get("WALK_HORIZON", "40")),
        reward_bound=5.0,
        measures={"distance": lambda env, info: float(np.abs(9.0 - env.unwrapped.p).sum())},
        position=lambda env: (float(env.unwrapped.p[0]), float(env.unwrapped.p[1])),
    )
