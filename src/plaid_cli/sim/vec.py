"""The batched biped env: N simulations stepped together on MuJoCo's thread pool.

This is the one implementation of the env's semantics; the Gymnasium env
(``plaid_cli.sim.env``) is this class with N = 1 and no auto-reset, so the two give the
same trajectories for the same seed (env i of a batch seeded s is the single env seeded
s + i).

Physics runs in ``mujoco.batch.Batch`` (persistent, one MjData per simulation, each on its
own MjModel because each env's terrain heightfield lives in its model). A control step
writes the PD targets, advances ``SUBSTEPS`` physics steps and computes the position and
velocity stages at the new state (``mjSTAGE_VEL``, free on a persistent batch), so the
observations, the reward and the fall sensors all describe the state the policy acts on
next. Everything after the physics runs in one call of compiled code (``kernel.py``,
numba; ``kernel="compiled"``, the default) or, as its reference, as vectorised numpy over
the N envs (``kernel="numpy"``); the two give bit-identical results.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Sequence

import mujoco
import mujoco.batch
import numpy as np

from ..errors import ConfigError, SimulationError
from . import biped, observations as obs_mod, rewards, terrain as terrain_mod
from .reference import _HERMITE, reference_character, walk_clip
from .tasks import TaskSpec, get_task

_VEL_STAGE = int(mujoco.mjtStage.mjSTAGE_VEL)
_NONE_STAGE = int(mujoco.mjtStage.mjSTAGE_NONE)
#: a state this far out (m/s or rad/s) is an exploded simulation, not a fast biped
MAX_QVEL = 100.0
#: stop before the end of the terrain heightfield (m)
TERRAIN_END_MARGIN = 5.0
#: the implementations of the step after the physics (``VecBiped(kernel=...)``)
KERNELS = ("compiled", "numpy")
#: the environment variable that picks the implementation when the caller does not
KERNEL_ENV = "PLAID_STEP_KERNEL"


def resolve_kernel(kernel: str | None = None) -> str:
    """The step implementation to use: ``kernel``, else ``$PLAID_STEP_KERNEL``, else
    ``compiled``."""
    name = kernel if kernel is not None else (os.environ.get(KERNEL_ENV) or "compiled")
    if name not in KERNELS:
        where = "kernel" if kernel is not None else f"${KERNEL_ENV}"
        raise ConfigError(
            f"{where} = {name!r} is not a step implementation; use 'compiled' (numba, the "
            f"default) or 'numpy' (the vectorised reference it is tested against)"
        )
    return name


def _finalize(feats: np.ndarray) -> np.ndarray:
    """The observation as the policy gets it: float32, each entry clipped into its bounds
    (``observations.LOW`` / ``HIGH``); NaN and inf (an exploded simulation, terminated)
    become finite first. ``feats`` is overwritten."""
    if not np.isfinite(feats).all():
        np.nan_to_num(feats, copy=False)
    out = np.empty(feats.shape, dtype=np.float32)
    # maximum then minimum is np.clip on finite numbers, without its Python wrapper
    np.minimum(np.maximum(feats, obs_mod.LOW, out=feats), obs_mod.HIGH, out=out)
    return out


@dataclass
class StepResult:
    """One control step of N envs. ``final_obs`` rows are valid where ``done``."""

    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    terms: dict[str, np.ndarray]
    fall: np.ndarray
    unstable: np.ndarray
    final_obs: np.ndarray | None = None
    #: per finished episode: env index, return, length (steps), distance (m)
    episodes: list[dict] = field(default_factory=list)

    @property
    def done(self) -> np.ndarray:
        return self.terminated | self.truncated


def _span(idx) -> slice | np.ndarray:
    """An ascending run of consecutive indices as a slice (basic indexing gives views, not
    copies), any other index array unchanged."""
    idx = np.asarray(idx)
    if idx.ndim == 1 and idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return slice(int(idx[0]), int(idx[0]) + idx.size)
    return idx


def _cells(rows: np.ndarray, cols: slice | np.ndarray):
    """The index of the (rows x cols) block of a 2-D array, for reading or assigning."""
    return (rows, cols) if isinstance(cols, slice) else np.ix_(rows, cols)


def _state_columns(view: np.ndarray, state: np.ndarray) -> tuple[int, int]:
    """(first column, number of columns) of a bound state field (``Batch.bind``: a view of
    columns of the batch's state rows) in the state array."""
    offset, rest = divmod(view.__array_interface__["data"][0]
                          - state.__array_interface__["data"][0], state.itemsize)
    cols = int(np.prod(view.shape[1:]))
    if (rest or view.strides[0] != state.strides[0] or not 0 <= offset <= state.shape[1] - cols
            or view.dtype != state.dtype):
        raise SimulationError("a bound state field is not a view of the batch's state rows")
    return int(offset), cols


def default_threads(num_envs: int) -> int:
    return max(1, min(num_envs, os.cpu_count() or 1))


class VecBiped:
    """N bipeds on their tasks' terrains, stepped in lockstep.

    Args:
        num_envs: number of simulations.
        tasks: a task (name or TaskSpec) for all envs, or a sequence with one per env
            (multi-task training splits envs across tasks this way).
        reward: reward settings (default: the ``paper`` preset).
        max_steps: episode time limit in control steps (training default 256 actions;
            evaluation uses seconds * CONTROL_HZ).
        seed: env i draws its terrains and initial phases from ``default_rng(seed + i)``.
        autoreset: reset finished envs inside ``step`` (training); off for the Gym env.
        random_init: start each episode at a random phase of the clip (else phase 0).
        nthread: MuJoCo batch threads (default: min(N, CPU count)).
        kernel: the step after the physics: ``"compiled"`` (numba, ``kernel.py``) or
            ``"numpy"`` (the vectorised reference); default ``$PLAID_STEP_KERNEL``, else
            ``"compiled"``. Both give bit-identical results.
    """

    def __init__(
        self,
        num_envs: int,
        tasks: str | TaskSpec | Sequence[str | TaskSpec] = "flat",
        reward: rewards.RewardConfig | None = None,
        max_steps: int = 256,
        seed: int = 0,
        autoreset: bool = True,
        random_init: bool = True,
        nthread: int | None = None,
        kernel: str | None = None,
    ):
        if num_envs < 1:
            raise SimulationError(f"num_envs must be >= 1, got {num_envs}")
        if max_steps < 1:
            raise SimulationError(f"max_steps must be >= 1, got {max_steps}")
        self.num_envs = n = int(num_envs)
        if isinstance(tasks, (str, TaskSpec)):
            tasks = [tasks] * n
        if len(tasks) != n:
            raise SimulationError(f"got {len(tasks)} tasks for {n} envs")
        self.tasks: list[TaskSpec] = [get_task(t) for t in tasks]
        self._terrain_params = [t.terrain_params() for t in self.tasks]
        self._pending: dict[int, TaskSpec] = {}
        self.reward_cfg = reward or rewards.RewardConfig()
        self.max_steps = int(max_steps)
        self.autoreset = autoreset
        self.random_init = random_init
        self.kernel = resolve_kernel(kernel)

        self.models = [biped.load_model() for _ in range(n)]
        terrain_mod.check_model(self.models[0])
        self.ids = biped.Ids(self.models[0])
        self.batch = mujoco.batch.Batch(
            self.models[0], nsim=n, nthread=nthread or default_threads(n), persistent=True
        )
        self.batch.set_models(self.models)
        b = self.batch
        self._qpos, self._qvel, self._ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        self._xpos, self._xipos, self._cvel = b.bind("xpos"), b.bind("xipos"), b.bind("cvel")
        self._subtree_com, self._sensor = b.bind("subtree_com"), b.bind("sensordata")
        self._force = b.bind("actuator_force")

        self.clip = walk_clip()
        self.ref = reference_character(self.clip)
        self._prepare_step()
        self.dt = 1.0 / biped.CONTROL_HZ
        self.action_low, self.action_high = biped.JOINT_LOW.copy(), biped.JOINT_HIGH.copy()
        self.obs_dim = obs_mod.OBS_DIM
        self.act_dim = len(biped.JOINTS)

        self.heights = np.zeros((n, terrain_mod.NCOL))
        self.terrains: list[terrain_mod.Terrain | None] = [None] * n
        self.steps = np.zeros(n, dtype=np.int64)
        self.clip_t0 = np.zeros(n)
        self.ep_return = np.zeros(n)
        self.rngs = [np.random.default_rng(seed + i) for i in range(n)]
        self._com_weights = self.ids.body_mass / self.ids.body_mass.sum()
        self._k = self._prepare_kernel() if self.kernel == "compiled" else None
        self.reset_all()

    def _prepare_step(self) -> None:
        """What every step reuses: the reference tables the reward reads, its weights, and
        index runs of the state, as slices where they are consecutive (views, no copies)."""
        # the reference's pose (root pitch, then the joints) and its rates come first, in
        # the order of the simulated pose the reward compares them with
        self._ref_keys = ("root_pitch", "joints", "root_vpitch", "joint_vel")
        if self.reward_cfg.preset == "terrainrl":
            self._ref_keys += ("end_effector", "com_vel", "root_z")
        cols = self.ref.columns(self._ref_keys)
        self._ref_pose = slice(cols["root_pitch"].start, cols["joints"].stop)
        self._ref_pose_vel = slice(cols["root_vpitch"].start, cols["joint_vel"].stop)
        self._ref_cols = cols
        self._weights = self.reward_cfg.resolved_weights()
        ids = self.ids
        self._pose_q = _span(np.r_[ids.root_pitch, ids.joint_qpos])
        self._pose_v = _span(np.r_[ids.root_vpitch, ids.joint_dof])
        self._joint_q, self._joint_v = _span(ids.joint_qpos), _span(ids.joint_dof)
        self._bodies, self._falls = _span(ids.body), _span(ids.fall_sensor)

    def _prepare_kernel(self):
        """The compiled step's module and its constant arguments (``kernel.py``): the
        indices, the constants and the reward settings as arrays, bound once."""
        from . import kernel as K

        ids, cfg, cols = self.ids, self.reward_cfg, self._ref_cols
        preset = cfg.preset
        ip = np.zeros(K.N_IP, dtype=np.int64)
        ip[[K.RX, K.RZ]] = ids.root_x, ids.root_z
        ip[K.ROOT_BODY] = 1  # the torso, the tree's root: cvel is taken at its subtree com
        ip[K.PRESET] = K.PRESETS.index(preset)
        ip[K.MAX_STEPS] = self.max_steps
        ip[K.LOOP] = int(self.clip.loop)
        ip[K.GRID] = self.ref.grid
        state = self.batch.state
        for (off, size), view in zip(((K.Q0, K.NQ), (K.V0, K.NV), (K.U0, K.NU)),
                                     (self._qpos, self._qvel, self._ctrl)):
            ip[off], ip[size] = _state_columns(view, state)
        ip[K.RP], ip[K.RVX] = ids.root_pitch, ids.root_vx
        ip[K.RVZ], ip[K.RVP] = ids.root_vz, ids.root_vpitch
        at, sl = obs_mod.INDEX, obs_mod.SLICES
        ip[K.O_RH], ip[K.O_SIN], ip[K.O_COS] = at["root_height"], at["phase.sin"], at["phase.cos"]
        ip[K.O_POS], ip[K.O_VEL] = sl["body_pos"].start, sl["body_vel"].start
        ip[K.O_TER] = sl["terrain"].start
        ip[K.C_POSE], ip[K.C_POSE_VEL] = self._ref_pose.start, self._ref_pose_vel.start
        if preset == "terrainrl":
            ip[K.C_EE] = cols["end_effector"].start
            ip[K.C_COMV], ip[K.C_RZ] = cols["com_vel"].start, cols["root_z"].start
        fp = self._kernel_floats(K)
        names = K.TERMS[preset]
        as_i = lambda a: np.ascontiguousarray(a, dtype=np.int64)  # noqa: E731
        f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
        self._term_names = names
        self._kargs = dict(
            ip=ip, fp=fp, bodies=as_i(ids.body),
            pose_q=as_i(np.r_[ids.root_pitch, ids.joint_qpos]),
            pose_v=as_i(np.r_[ids.root_vpitch, ids.joint_dof]),
            falls=as_i(ids.fall_sensor), feet=as_i(ids.feet),
            points=f64(obs_mod._GROUND_POINTS), low=f64(obs_mod.LOW), high=f64(obs_mod.HIGH),
            pose_w=f64(rewards.POSE_WEIGHTS), com_w=f64(self._com_weights),
            torque_lim=f64(biped.TORQUE_LIMIT), ref=f64(self.ref._stacked(self._ref_keys)[0]),
            # rewards.compute sums weight x term in the order of the weights
            term_w=f64(list(self._weights.values())),
            term_order=as_i([names.index(k) for k in self._weights]),
            # the clip's cubic (reference._Cubic: knot times, segment lengths, p0 m0 p1 m1)
            # and the Hermite basis, for the initial states of resets
            curve=(f64(self.clip._curve.start), f64(self.clip._curve.h),
                   f64(self.clip._curve._knots), f64(_HERMITE)),
            joint_q=as_i(ids.joint_qpos), joint_v=as_i(ids.joint_dof),
            low_u=f64(self.action_low), high_u=f64(self.action_high),
        )
        return K

    def _kernel_floats(self, K) -> np.ndarray:
        """The compiled step's float parameters (``kernel.py``'s float indices)."""
        cfg, preset = self.reward_cfg, self.reward_cfg.preset
        fp = np.zeros(K.N_FP)
        fp[K.Z0], fp[K.X_MIN], fp[K.DX] = biped.PELVIS_Z0, terrain_mod.X_MIN, terrain_mod.DX
        fp[K.DURATION], fp[K.DT] = self.clip.duration, 1.0 / biped.CONTROL_HZ
        fp[K.MAX_QVEL], fp[K.X_TRUNC] = MAX_QVEL, terrain_mod.X_MAX - TERRAIN_END_MARGIN
        fp[K.S_POSE], fp[K.S_VEL], fp[K.S_TORQUE] = (
            cfg.pose_scale, cfg.velocity_scale, cfg.torque_scale)
        fp[K.S_JVEL] = (cfg.joint_velocity_scale if preset == "paper"
                        else cfg.terrainrl_joint_velocity_scale)
        fp[K.S_EE], fp[K.S_RH], fp[K.S_COM] = (
            cfg.end_effector_scale, cfg.root_height_scale, cfg.com_velocity_scale)
        fp[K.TARGET] = cfg.target_speed
        fp[K.SPEED] = self.clip.forward_speed
        return fp

    # ------------------------------------------------------------------ reset
    def seed(self, i: int, seed: int) -> None:
        """Restart env i's random stream (the Gym env's ``reset(seed=...)``)."""
        self.rngs[i] = np.random.default_rng(seed)

    def set_task(self, i: int, task: str | TaskSpec) -> None:
        """Give env i another task from its next reset on.

        Until then ``tasks[i]`` keeps naming the task whose terrain env i is on, so a
        caller that labels observations by ``tasks`` (distillation) never pairs a task's
        expert with another task's ground. A second call before the reset replaces the
        first; asking for the current task cancels a pending change.
        """
        spec = get_task(task)
        if spec == self.tasks[i]:
            self._pending.pop(i, None)
        else:
            self._pending[i] = spec

    @property
    def pending_tasks(self) -> dict[int, TaskSpec]:
        """Env index -> the task it takes at its next reset (set by :meth:`set_task`)."""
        return dict(self._pending)

    def reset_all(self, seed: int | None = None) -> np.ndarray:
        """Start a new episode in every env; with seed, restart env i's stream at seed + i.

        The constructor already did this once (with its seed), so the env is ready to step.
        """
        if seed is not None:
            for i in range(self.num_envs):
                self.seed(i, seed + i)
        self._reset(np.arange(self.num_envs, dtype=np.int32))
        return self.observe()

    def _reset(self, ids: np.ndarray) -> None:
        """New terrain and a clip-sampled initial state for the envs in ids."""
        b, q, v = self.batch, self._qpos, self._qvel
        b.reset(ids, stage=_NONE_STAGE)
        ji, jd = self._joint_q, self._joint_v
        for i in ids:
            if i in self._pending:  # a task change asked for by set_task starts now
                self.tasks[i] = self._pending.pop(i)
                self._terrain_params[i] = self.tasks[i].terrain_params()
            rng = self.rngs[i]
            t = self.tasks[i]
            ter = terrain_mod.generate(t.terrain, self._terrain_params[i], rng)
            old = self.terrains[i]
            # the same heights (the shared flat profile, say) are already in the model
            if old is None or (old is not ter and not np.array_equal(old.heights, ter.heights)):
                ter.apply(self.models[i])
            self.terrains[i] = ter
            self.heights[i] = ter.heights
            self.clip_t0[i] = rng.uniform(0.0, self.clip.duration) if self.random_init else 0.0
        if self._k is not None:
            k = self._kargs
            self._k.reset_state(ids, b.state, self.clip_t0, self.steps, self.ep_return,
                                k["ip"], k["fp"], *k["curve"], k["joint_q"], k["joint_v"],
                                k["low_u"], k["high_u"])
            b.forward(ids, stage=_VEL_STAGE)
            return
        s = self.clip.sample(self.clip_t0[ids])
        r = self.ids
        q[ids, r.root_x] = 0.0
        q[ids, r.root_z] = s.root_z - biped.PELVIS_Z0  # flat start zone: ground at z = 0
        q[ids, r.root_pitch] = s.root_pitch
        q[_cells(ids, ji)] = s.joints
        v[ids, r.root_vx] = s.root_vx
        v[ids, r.root_vz] = s.root_vz
        v[ids, r.root_vpitch] = s.root_vpitch
        v[_cells(ids, jd)] = s.joint_vel
        self._ctrl[ids] = np.clip(s.joints, self.action_low, self.action_high)
        b.forward(ids, stage=_VEL_STAGE)
        self.steps[ids] = 0
        self.ep_return[ids] = 0.0

    # ------------------------------------------------------------------- step
    def _check_action(self, actions) -> np.ndarray:
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, self.act_dim):
            raise SimulationError(
                f"action has shape {a.shape}; expected ({self.num_envs}, {self.act_dim}): "
                f"one PD target angle (rad) per joint {list(biped.JOINTS)} for each env"
            )
        if not np.isfinite(a).all():
            bad = sorted({int(r) for r in np.argwhere(~np.isfinite(a))[:, 0]})
            raise SimulationError(f"action contains NaN or inf (env rows {bad[:8]})")
        return a

    def step(self, actions) -> StepResult:
        """Apply PD targets (N, 11) for one control step (1/30 s)."""
        if self._k is None:
            a = self._check_action(actions)  # finite, so maximum then minimum is np.clip
            np.minimum(np.maximum(a, self.action_low, out=self._ctrl), self.action_high,
                       out=self._ctrl)
        else:
            a = actions
            if not (isinstance(a, np.ndarray) and a.dtype.char in "fd"
                    and a.shape == (self.num_envs, self.act_dim)):
                a = self._check_action(actions)  # a clear error, or float64 PD targets
            if not self._k.apply_actions(a, self.action_low, self.action_high,
                                         self.batch.state, self._kargs["ip"]):
                self._check_action(a)  # not finite: says which rows
        return self._finish(self._physics())

    def _physics(self) -> np.ndarray:
        failed = np.zeros(self.num_envs, dtype=bool)
        try:
            self.batch.step(nstep=biped.SUBSTEPS, stage=_VEL_STAGE)
        except mujoco.batch.SimulationError as exc:  # kept their last state; reset below
            failed[exc.ids] = True
        return failed

    def _finish(self, failed: np.ndarray) -> StepResult:
        if self._k is None:
            return self._finish_numpy(failed)
        n, k = self.num_envs, self._kargs
        obs = np.empty((n, self.obs_dim), dtype=np.float32)
        reward = np.empty(n)
        terms = np.empty((len(self._term_names), n))
        flags = np.empty((4, n), dtype=bool)
        done = self._k.step(
            self.batch.state, self._xpos, self._xipos, self._cvel, self._subtree_com,
            self._sensor, self._force, self.heights, self.clip_t0, self.steps,
            self.ep_return, failed, k["ip"], k["fp"], k["bodies"], k["pose_q"], k["pose_v"],
            k["falls"], k["feet"], k["points"], k["low"], k["high"], k["pose_w"], k["com_w"],
            k["torque_lim"], k["ref"], k["term_w"], k["term_order"], obs, reward, terms, flags)
        terminated, truncated, fall, unstable = flags
        res = StepResult(obs, reward, terminated, truncated,
                         dict(zip(self._term_names, terms)), fall, unstable)
        if done:
            self._end_episodes(res, terminated | truncated)
        return res

    def _finish_numpy(self, failed: np.ndarray) -> StepResult:
        self.steps += 1

        phase = self.clip.phase(self.clip_time())  # shared by the observation and reward
        feats, body_vel = self._features(phase=phase)
        q, v = self._qpos, self._qvel
        unstable = failed | ~np.isfinite(q).all(1) | ~(np.abs(v) < MAX_QVEL).all(1)
        fall = (self._sensor[:, self._falls] > 0).any(1) & ~unstable
        reward, terms = self._reward(body_vel, phase)
        obs = _finalize(feats)
        terminated = fall | unstable
        reward = np.where(terminated, 0.0, reward)
        self.ep_return += reward
        root_x = q[:, self.ids.root_x]
        truncated = ~terminated & (
            (self.steps >= self.max_steps)
            | (root_x > terrain_mod.X_MAX - TERRAIN_END_MARGIN)
        )
        res = StepResult(obs, reward, terminated, truncated, terms, fall, unstable)
        done = terminated | truncated
        if done.any():
            self._end_episodes(res, done)
        return res

    def _end_episodes(self, res: StepResult, done: np.ndarray) -> None:
        """Record the finished envs' episodes and, with autoreset, restart them: ``obs``
        becomes ``final_obs`` and ``res.obs`` a copy with the new episodes' rows."""
        # int32 ids are what mujoco.batch takes without converting them
        ids = np.flatnonzero(done).astype(np.int32)
        obs = res.final_obs = res.obs
        root_x = self._qpos[ids, self.ids.root_x]
        # plain Python numbers, read once per array rather than once per episode
        rows = zip(ids.tolist(), self.ep_return[ids].tolist(), self.steps[ids].tolist(),
                   root_x.tolist(), res.fall[ids].tolist(), res.unstable[ids].tolist())
        for i, ret, length, x, fell, exploded in rows:
            res.episodes.append(
                {
                    "env": i,
                    "task": self.tasks[i].name,
                    "return": ret,
                    "length": length,
                    "max_steps": self.max_steps,
                    # every episode starts at x = 0
                    "distance": x if not exploded else 0.0,
                    "fall": fell,
                    "unstable": exploded,
                }
            )
        if self.autoreset:
            self._reset(ids)
            res.obs = obs.copy()
            if self._k is None:
                res.obs[ids] = self.observe(ids)
            else:
                self._observe_into(ids, ids, res.obs)

    # ------------------------------------------------------------ observation
    def clip_time(self) -> np.ndarray:
        return self.clip_t0 + self.steps * self.dt

    def _body_velocities(self, rows=slice(None)) -> np.ndarray:
        """(n, 12, 2) x/z linear velocity of each body's centre of mass (world frame).

        cvel is the spatial velocity at the subtree centre of mass of the body's root
        (the torso's, for every body of this single tree): v_p = v + w x (p - c). The
        model is planar (w = (0, w_y, 0)), so w x r = (w_y r_z, 0, -w_y r_x).
        """
        bi = self._bodies
        cv = self._cvel[rows][:, bi]
        r = self._xipos[rows][:, bi] - self._subtree_com[rows][:, 1:2]
        wy = cv[..., 1]
        out = np.empty(cv.shape[:2] + (2,))
        out[..., 0] = cv[..., 3] + wy * r[..., 2]
        out[..., 1] = cv[..., 5] - wy * r[..., 0]
        return out

    def observe(self, rows=None, phase: np.ndarray | None = None) -> np.ndarray:
        """The full observation (n, OBS_DIM) of the envs in rows (default all), float32:
        every feature group, in GROUP_ORDER (layout: ``observations.py``). ``phase`` (the
        clip phases of those rows) skips recomputing it (numpy path; the compiled one
        computes it in passing)."""
        if self._k is None:
            return _finalize(self._features(rows, phase)[0])
        ids = np.arange(self.num_envs, dtype=np.int32)
        if rows is not None:
            ids = ids[rows]  # numpy's indexing rules and errors (slices, masks, negatives)
        ids = np.atleast_1d(ids)
        out = np.empty((ids.shape[0], self.obs_dim), dtype=np.float32)
        self._observe_into(ids, np.arange(ids.shape[0], dtype=np.int32), out)
        return out

    def _observe_into(self, rows: np.ndarray, dest: np.ndarray, out: np.ndarray) -> None:
        """The compiled observations of envs ``rows`` (int32) into ``out[dest]``."""
        k = self._kargs
        self._k.observe(rows, dest, self.batch.state, self._xipos, self._cvel, self._subtree_com,
                        self.heights, self.clip_t0, self.steps, k["ip"], k["fp"], k["bodies"],
                        k["points"], k["low"], k["high"], out)

    def _features(self, rows=None, phase: np.ndarray | None = None):
        """The observation of rows before its clipping (float64), and the body velocities
        (n, 12, 2) in it, which the reward uses as well."""
        r = slice(None) if rows is None else rows
        ids = self.ids
        q = self._qpos[r]
        n = q.shape[0]
        pelvis = q[:, [ids.root_x, ids.root_z]]  # (n, 2): x, and z made a height
        pelvis[:, 1] += biped.PELVIS_Z0
        root_x, pelvis_z = pelvis[:, 0], pelvis[:, 1]
        # x and z of each body's centre of mass, relative to the pelvis
        pos = self._xipos[r][:, self._bodies, ::2] - pelvis[:, None, :]
        vel = self._body_velocities(r)
        if phase is None:
            phase = self.clip.phase(self.clip_time()[r])
        ph = 2.0 * np.pi * phase
        under, ahead = obs_mod.terrain_features(
            self.heights[r], terrain_mod.X_MIN, terrain_mod.DX, root_x)
        out = np.empty((n, obs_mod.OBS_DIM))
        at, sl = obs_mod.INDEX, obs_mod.SLICES
        np.subtract(pelvis_z, under, out=out[:, at["root_height"]])
        out[:, sl["body_pos"]] = pos.reshape(n, -1)
        out[:, sl["body_vel"]] = vel.reshape(n, -1)
        np.sin(ph, out=out[:, at["phase.sin"]])
        np.cos(ph, out=out[:, at["phase.cos"]])
        out[:, sl["terrain"]] = ahead
        return out, vel

    # ----------------------------------------------------------------- reward
    def _reward(
        self, bvel: np.ndarray, phase: np.ndarray
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        q, v, ids = self._qpos, self._qvel, self.ids
        ref, cols = self.ref.at_stacked(phase, self._ref_keys), self._ref_cols
        # (n, 2): the mass-weighted mean of the body velocities, each component summed in
        # numpy's pairwise order (as the compiled step does; a matrix product's order is
        # the BLAS kernel's)
        w = self._com_weights
        com_vel = np.stack([np.add.reduce(bvel[..., 0] * w, axis=1),
                            np.add.reduce(bvel[..., 1] * w, axis=1)], axis=1)
        x = rewards.RewardInputs(
            pose=q[:, self._pose_q], pose_vel=v[:, self._pose_v],
            ref_pose=ref[:, self._ref_pose], ref_pose_vel=ref[:, self._ref_pose_vel],
            com_vel=com_vel, torque=self._force,
        )
        if self.reward_cfg.preset == "terrainrl":
            x.ref_com_vel = ref[:, cols["com_vel"]]
            root_x, pelvis_z = q[:, ids.root_x], q[:, ids.root_z] + biped.PELVIS_Z0
            pelvis = np.stack([root_x, pelvis_z], axis=1)
            # foot frame origins (the ankles) relative to the pelvis, as the reference's
            x.feet = self._xpos[:, ids.feet][..., [0, 2]] - pelvis[:, None, :]
            x.ref_feet = ref[:, cols["end_effector"]].reshape(-1, len(ids.feet), 2)
            under = obs_mod.ground_heights(
                self.heights, terrain_mod.X_MIN, terrain_mod.DX, root_x[:, None])[:, 0]
            x.root_height = pelvis_z - under
            x.ref_root_height = ref[:, cols["root_z"].start]
        return rewards.compute(self.reward_cfg, x, self._weights)

    # ------------------------------------------------------------------ state
    # Read-only copies of the simulated state, for callers outside the env (evaluation,
    # playback, tests); the env's own arithmetic reads MuJoCo's bound arrays directly.
    @property
    def root_x(self) -> np.ndarray:
        """(n,) forward position of each root (the pelvis), m; every episode starts at 0."""
        return self._qpos[:, self.ids.root_x].copy()

    @property
    def root_z(self) -> np.ndarray:
        """(n,) the root's height coordinate, m: the pelvis height minus ``PELVIS_Z0``."""
        return self._qpos[:, self.ids.root_z].copy()

    @property
    def root_vx(self) -> np.ndarray:
        """(n,) forward velocity of each root, m/s."""
        return self._qvel[:, self.ids.root_vx].copy()

    @property
    def joint_angles(self) -> np.ndarray:
        """(n, 11) joint angles in ``biped.JOINTS`` order, rad."""
        return self._qpos[:, self.ids.joint_qpos]

    @property
    def targets(self) -> np.ndarray:
        """(n, 11) the PD targets being applied (the last actions, clipped), rad."""
        return self._ctrl.copy()

    # ------------------------------------------------------------------ misc
    def geom_frames(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(geom_xpos, geom_xmat) of env i at the current state, for rendering."""
        d = self.batch.get_data(i)
        mujoco.mj_kinematics(self.models[i], d)
        return d.geom_xpos.copy(), d.geom_xmat.copy()

    def close(self) -> None:
        self.batch = None
