"""The biped model: named elements, the paper's table, torque limits, the root's indices."""

from __future__ import annotations

import mujoco
import numpy as np

from plaid_cli.sim import biped, terrain as terrain_mod


def test_model_elements_are_named_and_match_the_table():
    m = biped.load_model()
    assert m.nbody == 13 and m.nu == 11 and m.nq == 14
    for name in biped.BODIES:
        assert m.body(name).id > 0
    ids = biped.Ids(m)
    assert np.allclose(m.actuator_gainprm[ids.actuator, 0], biped.KP)
    assert np.allclose(-m.actuator_biasprm[ids.actuator, 2], biped.KD)
    assert np.allclose(m.actuator_forcerange[ids.actuator, 1], biped.TORQUE_LIMIT)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert abs(m.opt.timestep * biped.PHYSICS_HZ - 1) < 1e-9
    assert abs(m.body_subtreemass[m.body("torso").id] - 49.0) < 1e-9  # code's 49 kg
    for g in range(m.ngeom):
        assert m.geom(g).name, f"geom {g} has no name"


def test_root_indices_name_the_root_joints():
    m = biped.load_model()
    ids = biped.Ids(m)
    for (q, v), joint in zip(
        [(ids.root_x, ids.root_vx), (ids.root_z, ids.root_vz), (ids.root_pitch, ids.root_vpitch)],
        biped.ROOT_JOINTS,
    ):
        assert q == m.joint(joint).qposadr[0] and v == m.joint(joint).dofadr[0]
    assert [ids.root_x, ids.root_z, ids.root_pitch] == ids.root_qpos.tolist()
    # moving the root's x and z coordinates moves the torso along world x and z
    d = mujoco.MjData(m)
    d.qpos[ids.root_x], d.qpos[ids.root_z] = 1.5, -0.25
    mujoco.mj_kinematics(m, d)
    x0, z0 = m.body("torso").pos[[0, 2]]
    assert np.allclose(d.xpos[m.body("torso").id][[0, 2]], [x0 + 1.5, z0 - 0.25])
    assert z0 == biped.PELVIS_Z0


def test_torque_never_exceeds_its_limit_at_any_substep():
    m = biped.load_model()
    terrain_mod.generate("steps", None, np.random.default_rng(0)).apply(m)
    d = mujoco.MjData(m)
    ids = biped.Ids(m)
    mujoco.mj_forward(m, d)
    rng = np.random.default_rng(0)
    peak = np.zeros(len(biped.JOINTS))
    for _ in range(60):
        # bang-bang targets at the joint limits ask for far more than the limits
        d.ctrl[ids.actuator] = np.where(rng.random(11) < 0.5, biped.JOINT_LOW, biped.JOINT_HIGH)
        for _ in range(biped.SUBSTEPS):
            mujoco.mj_step(m, d)
            f = np.abs(d.actuator_force[ids.actuator])
            assert (f <= biped.TORQUE_LIMIT + 1e-9).all()
            peak = np.maximum(peak, f)
    # the limits were actually reached (the test would pass vacuously otherwise)
    assert (peak >= biped.TORQUE_LIMIT - 1e-6).sum() >= 6
