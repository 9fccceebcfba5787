"""aviary for Python: Gymnasium vector environments of aviary's quadcopter tasks, checkpoint
loading and a client for an aviary server, built from the same Rust code as the server.

    import gymnasium as gym
    import aviary  # registers aviary/ArenaCage-v0, aviary/ArenaLarge-v0, aviary/Orchard-v0

    envs = gym.make_vec("aviary/Orchard-v0", num_envs=8, vectorization_mode="vector_entry_point")
    obs, info = envs.reset(seed=1)

Units and frames are aviary's: SI units, world ENU (x east, y north, z up), body FLU.
"""

from aviary._aviary import __version__
from aviary.checkpoint import Checkpoint, load_checkpoint
from aviary.client import AviaryError, Client
from aviary.envs import (
    ENV_IDS,
    AviaryEnv,
    AviaryVectorEnv,
    register_envs,
)

register_envs()

__all__ = [
    "ENV_IDS",
    "AviaryEnv",
    "AviaryError",
    "AviaryVectorEnv",
    "Checkpoint",
    "Client",
    "__version__",
    "load_checkpoint",
    "register_envs",
]
