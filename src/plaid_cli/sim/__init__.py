"""The simulator: the MuJoCo planar biped, terrains, reference motion, rewards and envs.

Importing this package registers the Gymnasium ids ``plaid/Biped2D-<Terrain>-v0``.
No torch imports here (the packages import one way: the learners import the simulator,
never the reverse); the residual-action env mode imports torch when it first computes a
target, to share the policies' prior arithmetic (``actions.py``).
"""

from .env import BipedEnv, register_envs

register_envs()

__all__ = ["BipedEnv", "register_envs"]
