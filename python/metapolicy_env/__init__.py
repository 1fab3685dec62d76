"""metapolicy-env: serve any Gymnasium environment, with basis policies of its own, to
metapolicy's rollout workers, so a meta-policy learns when to use which.

    from metapolicy_env import serve
    serve(lambda: gymnasium.make("CartPole-v1"), {"left": lambda env, obs: 0, "right": lambda env, obs: 1})

A config then names the server: ``[domain] kind = "external"`` with
``command = ["python", "serve_cartpole.py"]`` (each worker thread starts its own) or
``address = "HOST:PORT"`` (a server already running).
"""

from .protocol import PROTOCOL_VERSION
from .server import BasisPolicy, Environment, EnvironmentService, RunningServer, serve, start
from .spaces import SpaceError

__all__ = [
    "PROTOCOL_VERSION",
    "BasisPolicy",
    "Environment",
    "EnvironmentService",
    "RunningServer",
    "SpaceError",
    "serve",
    "start",
]
__version__ = "0.1.0"
