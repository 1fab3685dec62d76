"""The environment protocol's per-step overhead: a Gymnasium environment stepped
directly in Python, against the same environment stepped by metapolicy (its Rust
client, through `worker simulate`) over the protocol, each step answered with every
basis policy's action as a server always does.

    python python/tools/step_overhead.py [--steps 5000] [--repeats 5] [--worker target/release/worker]

Prints min / median microseconds per step of each, interleaved. The metapolicy figure
is (time for N+1 steps - time for 1 step) / N, so the server's start-up (imports,
listening) is not counted. Needs metapolicy-env installed (``pip install ./python``)
and a built worker (``cargo build --release``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

import gymnasium as gym
import numpy as np


class Endless(gym.Env):
    """Four observation values, two actions, no end: only the stepping is timed."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (4,), dtype=np.float64)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = np.zeros(4)
        return self.x, {}

    def step(self, action):
        self.x = np.clip(self.x + (0.01 if action else -0.01), -1.0, 1.0)
        return self.x, 0.0, False, False, {}


BASIS = {"left": lambda env, obs: 0, "right": lambda env, obs: 1}


def direct(steps: int) -> float:
    """Microseconds per step in Python, the basis policies asked at each step."""
    env = Endless()
    obs, _ = env.reset(seed=0)
    start = time.perf_counter()
    for t in range(steps):
        _ = [policy(env, obs) for policy in BASIS.values()]
        obs, *_ = env.step(t % 2)
    return 1e6 * (time.perf_counter() - start) / steps


def through_metapolicy(worker: str, config: str, steps: int) -> float:
    def timed(n: int) -> float:
        actions = ",".join(str(t % 2) for t in range(n))
        start = time.perf_counter()
        subprocess.run(
            [worker, "simulate", "--domain", config, "--actions", actions],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        return time.perf_counter() - start

    return 1e6 * (timed(steps + 1) - timed(1)) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--worker", default="target/release/worker")
    parser.add_argument("--serve", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.serve:
        from metapolicy_env import serve

        serve(Endless, BASIS, horizon=10**7)
        return
    with tempfile.TemporaryDirectory() as tmp:
        config = os.path.join(tmp, "endless.toml")
        with open(config, "w") as f:
            f.write(
                '[domain]\nkind = "external"\n'
                f"command = [{sys.executable!r}, {os.path.abspath(__file__)!r}, '--serve']\n"
            )
        ours, theirs = [], []
        for _ in range(args.repeats):
            theirs.append(direct(args.steps))
            ours.append(through_metapolicy(args.worker, config, args.steps))
    for name, values in [("direct in Python", theirs), ("through metapolicy", ours)]:
        print(f"{name:20s} min {min(values):8.1f} us/step, median {statistics.median(values):8.1f}")
    print(f"round trip over the protocol: {statistics.median(ours) - statistics.median(theirs):.1f} us/step (medians)")


if __name__ == "__main__":
    main()
