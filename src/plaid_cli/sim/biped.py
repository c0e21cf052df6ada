"""The planar biped: names, physical constants and the MuJoCo model.

Numbers are those of the paper's character, "pd-biped": the torque limits are the paper's
(appendix, "Agent design"); the masses (49 kg in all), lengths, joint limits, PD gains and
control rates are those of the original TerrainRLSim character file ``biped2D_full.txt``
(the paper says only "the dimensions and masses of the average adult"). The MJCF beside this
module (``assets/biped2d.xml``) is the single source of geometry and is looked up by name.
Joint order here is the action order, the clip order and the TerrainRLSim order
(right leg, left leg, right arm, left arm, neck).
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

MODEL_PATH = Path(str(resources.files("plaid_cli.sim") / "assets" / "biped2d.xml"))

#: actuated joints, in action order
JOINTS = (
    "hip_r", "knee_r", "ankle_r",
    "hip_l", "knee_l", "ankle_l",
    "shoulder_r", "elbow_r",
    "shoulder_l", "elbow_l",
    "neck",
)
#: the planar root's three degrees of freedom: forward x, height z, pitch (read them
#: through ``Ids.root_x`` / ``root_z`` / ``root_pitch``, not by position)
ROOT_JOINTS = ("rootx", "rootz", "rooty")
#: all 12 bodies; "torso" is the root
BODIES = (
    "torso",
    "thigh_r", "shin_r", "foot_r",
    "thigh_l", "shin_l", "foot_l",
    "upperarm_r", "forearm_r",
    "upperarm_l", "forearm_l",
    "head",
)
#: bodies whose contact with the ground ends an episode (everything but shins and feet)
FALL_BODIES = (
    "torso", "thigh_r", "thigh_l", "upperarm_r", "upperarm_l", "forearm_r", "forearm_l", "head",
)
FEET = ("foot_r", "foot_l")

# Per-joint PD gains (kp N·m/rad, kd N·m·s/rad; the original code's) and torque limits
# (N·m; the paper's appendix, "Agent design", and the code agree).
KP = np.array([200, 200, 100, 200, 200, 100, 150, 100, 150, 100, 100], dtype=np.float64)
KD = np.array([20, 20, 10, 20, 20, 10, 15, 10, 15, 10, 10], dtype=np.float64)
TORQUE_LIMIT = np.array([150, 125, 100, 150, 125, 100, 100, 75, 100, 75, 50], dtype=np.float64)
#: joint limits (rad); also the action bounds (PD targets outside them are clipped)
JOINT_LOW = np.array([-0.5, -3.0, -1.57, -0.5, -3.0, -1.57, -1.2, 0.0, -1.2, 0.0, -0.57])
JOINT_HIGH = np.array([2.57, 0.0, 1.57, 2.57, 0.0, 1.57, 3.0, 2.8, 3.0, 2.8, 0.57])

CONTROL_HZ = 30.0  # policy rate (original code)
PHYSICS_HZ = 600.0  # PD / physics rate (original code); the MJCF timestep
SUBSTEPS = int(round(PHYSICS_HZ / CONTROL_HZ))
#: height of the pelvis (torso frame) above z = 0 in the MJCF's default pose
PELVIS_Z0 = 0.78


@lru_cache(maxsize=1)
def _xml() -> str:
    return MODEL_PATH.read_text()


def load_model() -> mujoco.MjModel:
    """A fresh MjModel of the biped (each env owns one: its terrain lives in it)."""
    return mujoco.MjModel.from_xml_string(_xml())


class Ids:
    """Indices of the named elements of a compiled model, looked up once by name.

    ``root_x``, ``root_z`` and ``root_pitch`` are the qpos indices of the root's forward
    position, height (the pelvis's offset from ``PELVIS_Z0``) and pitch; ``root_vx``,
    ``root_vz`` and ``root_vpitch`` the qvel indices of their velocities. ``root_qpos`` /
    ``root_dof`` hold the same three indices as arrays, in ``ROOT_JOINTS`` order.
    """

    def __init__(self, model: mujoco.MjModel):
        self.joint_qpos = np.array([model.joint(j).qposadr[0] for j in JOINTS])
        self.joint_dof = np.array([model.joint(j).dofadr[0] for j in JOINTS])
        self.root_qpos = np.array([model.joint(j).qposadr[0] for j in ROOT_JOINTS])
        self.root_dof = np.array([model.joint(j).dofadr[0] for j in ROOT_JOINTS])
        self.root_x, self.root_z, self.root_pitch = (int(i) for i in self.root_qpos)
        self.root_vx, self.root_vz, self.root_vpitch = (int(i) for i in self.root_dof)
        self.actuator = np.array([model.actuator(j).id for j in JOINTS])
        self.body = np.array([model.body(b).id for b in BODIES])
        self.feet = np.array([model.body(b).id for b in FEET])
        self.terrain_geom = model.geom("terrain").id
        self.terrain_hfield = model.hfield("terrain").id
        self.fall_sensor = np.array(
            [model.sensor(f"fall_{b}").adr[0] for b in FALL_BODIES]
        )
        self.body_mass = model.body_mass[self.body].copy()
