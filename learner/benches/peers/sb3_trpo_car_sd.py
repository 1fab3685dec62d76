"""sb3-contrib's TRPO on Car-SD: the peer side of the new-policy speed comparison.

The same job as `learner --config configs/car_sd_new.toml` with `iterations = 50`:
TRPO over the 9 car actions, a 32 x 32 tanh MLP, batch 1000, 10 CG iterations,
step size 0.001, 50 iterations. The environment is a NumPy-free port of our Car-SD
(7 x 4 room, dt 0.3, split dynamics: slip (0, 0.05) within 1 m of the goal, a 30
degree steering bias elsewhere; +100 at the goal, -0.01 x distance a step, 500 steps),
so that episodes are as long as ours (~490 steps under the untrained policy) and the
environment's share of the time is small. SB3 fits its value network once a batch
(`n_critic_updates = 1`) where we fit a linear baseline in closed form.

Prints one line: `env_steps seconds steps_per_second` for the training call alone.
Run: python sb3_trpo_car_sd.py [iterations]
"""

import math
import random
import sys
import time

import gymnasium as gym
import numpy as np
import torch
from sb3_contrib import TRPO


class CarSd(gym.Env):
    observation_space = gym.spaces.Box(
        low=np.array([-3.5, -2.0, -0.3, -math.pi], dtype=np.float32),
        high=np.array([3.5, 2.0, 0.3, math.pi], dtype=np.float32),
    )
    action_space = gym.spaces.Discrete(9)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        r = random.Random(seed)
        self.s = [-1.5 + r.uniform(-0.1, 0.1), r.uniform(-0.1, 0.1), 0.0, r.uniform(-0.2, 0.2)]
        self.t = 0
        return np.array(self.s, dtype=np.float32), {}

    def step(self, a):
        x, y, v, th = self.s
        acc, turn = a % 3 - 1.0, a // 3 - 1.0
        near = math.hypot(x - 1.5, y) <= 1.0
        slip, bias = ((0.0, 0.05), 0.0) if near else ((0.0, 0.0), math.radians(30.0))
        dt = 0.3
        nx = min(max(x + v * math.cos(th) * dt + slip[0], -3.5), 3.5)
        ny = min(max(y + v * math.sin(th) * dt + slip[1], -2.0), 2.0)
        nv = min(max(v + acc * 0.1 * dt, -0.3), 0.3)
        nth = th + v / 0.3 * math.tan(turn * math.radians(30.0) + bias) * dt
        nth = (nth + math.pi) % (2 * math.pi) - math.pi
        if nx in (-3.5, 3.5) or ny in (-2.0, 2.0):
            nv = 0.0
        self.s = [nx, ny, nv, nth]
        self.t += 1
        d = math.hypot(nx - 1.5, ny)
        goal = d <= 0.2 and abs(nv) <= 0.2
        reward = 100.0 if goal else -0.01 * d
        return np.array(self.s, dtype=np.float32), reward, goal, self.t >= 500, {}


def main():
    iterations = int(sys.argv[1]) if len(sys.argv) > 1 else 50
    torch.manual_seed(0)
    model = TRPO(
        "MlpPolicy",
        CarSd(),
        n_steps=1000,
        batch_size=1000,
        cg_max_steps=10,
        target_kl=0.001,
        n_critic_updates=1,
        policy_kwargs=dict(net_arch=dict(pi=[32, 32], vf=[32, 32]), activation_fn=torch.nn.Tanh),
        device="cpu",
        seed=0,
        verbose=0,
    )
    start = time.perf_counter()
    model.learn(total_timesteps=iterations * 1000)
    seconds = time.perf_counter() - start
    steps = model.num_timesteps
    print(f"{steps} {seconds:.3f} {steps / seconds:.1f}")


if __name__ == "__main__":
    main()
