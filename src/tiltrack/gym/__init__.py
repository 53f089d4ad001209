"""The tracking task as a Gymnasium environment (the `gym` extra).

``import tiltrack.gym`` registers ``tiltrack/Track-v0``; ``gymnasium.make("tiltrack/Track-v0",
scenario="noisy")`` makes one robot, ``gymnasium.make_vec("tiltrack/Track-v0", num_envs=N)`` N
of them stepped together in the compiled loop, and ``gymnasium.make("tiltrack.gym:tiltrack/
Track-v0")`` imports this module first. `tiltrack.gym.env` documents the spaces, the reward and
the episode; `PaperPolicy` is the paper's law (the project's own controller step) as a policy.
"""

from tiltrack.gym.env import ENV_ID, TrackEnv, TrackVectorEnv
from tiltrack.gym.policy import PaperPolicy

__all__ = ["ENV_ID", "PaperPolicy", "TrackEnv", "TrackVectorEnv", "register"]


def register() -> None:
    """Register ``tiltrack/Track-v0`` with Gymnasium (done on import; again is harmless)."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(ENV_ID, entry_point="tiltrack.gym.env:TrackEnv",
                           vector_entry_point="tiltrack.gym.env:TrackVectorEnv")


register()
