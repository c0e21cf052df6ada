"""The simulator: the MuJoCo planar biped, terrains, reference motion, rewards and envs.

Importing this package registers the Gymnasium ids ``plaid/Biped2D-<Terrain>-v0``.
No torch imports here (DESIGN.md: one-way imports).
"""

from .env import BipedEnv, register_envs

register_envs()

__all__ = ["BipedEnv", "register_envs"]
