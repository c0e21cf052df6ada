"""The batched env's step after the physics, compiled with numba: one call per step.

``VecBiped`` (``vec.py``) has two implementations of what follows the MuJoCo physics of a
control step, selected by its ``kernel`` argument: ``"numpy"``, vectorised numpy over the
N envs (the reference: ``observations.py``, ``rewards.py``, ``reference.py`` read one
stage at a time), and ``"compiled"`` (the default), this module: one loop over the envs
that reads MuJoCo's bound arrays in place and writes the observations, the reward terms,
the total, termination and truncation, the episode counters and returns, and (for the
resets of finished envs) their initial states and new observations. A step of the
compiled path is two calls into compiled code (the actions, the step), two more where
episodes ended (the initial states, the new observations), in place of some hundred
numpy calls, whose fixed cost of a few microseconds each was most of what the pipeline
spent beside the physics. What stays in Python: the terrains of new episodes (each env's
random stream), the episode records, and MuJoCo's own reset and forward calls.

Both paths do the same floating-point operations in the same order, so their results are
bit-identical (``tests/test_kernel.py`` steps both side by side over every terrain and
both reward presets): the elementwise arithmetic is written out as numpy evaluates it
(left to right, no fused multiply-add: numba compiles without fast-math), the sums of 11
or 12 terms use numpy's pairwise order (eight partial sums; ``_pairwise``), shorter sums
run left to right from 0 as numpy's do, and exp, sin and cos are the C library's, which
numpy's float64 loops call as well (on this project's x86-64 machines; a numpy build that
vectorises them differently would differ in the last bit, a test says so).

The functions are compiled on their first use and cached on disk (``cache=True``): in
the package's ``__pycache__`` beside this file, else (a read-only install) numba's own
per-user cache directory, else a directory in the system's temporary folder, unless
``NUMBA_CACHE_DIR`` names one.
"""

from __future__ import annotations

import math
import os
import tempfile

import numba
import numpy as np

# ----------------------------------------------------------------- integer parameters
RX, RZ, ROOT_BODY, PRESET, MAX_STEPS, LOOP, GRID = 0, 1, 2, 3, 4, 5, 6
O_RH, O_POS, O_VEL, O_SIN, O_COS, O_TER = 7, 8, 9, 10, 11, 12
C_POSE, C_POSE_VEL, C_EE, C_COMV, C_RZ = 13, 14, 15, 16, 17
#: where qpos, qvel and ctrl are in a row of the batch's state (offset, size)
Q0, NQ, V0, NV, U0, NU = 18, 19, 20, 21, 22, 23
#: the root's pitch (qpos) and its three velocities (qvel)
RP, RVX, RVZ, RVP = 24, 25, 26, 27
N_IP = 28
# ------------------------------------------------------------------- float parameters
Z0, X_MIN, DX, DURATION, DT, MAX_QVEL, X_TRUNC = 0, 1, 2, 3, 4, 5, 6
S_POSE, S_VEL, S_JVEL, S_TORQUE, S_EE, S_RH, S_COM, TARGET = 7, 8, 9, 10, 11, 12, 13, 14
SPEED = 15  # the clip's mean forward speed, m/s
N_FP = 16

#: the reward presets, as the kernel numbers them, and their terms in the order of the
#: rows of its ``terms`` output (the order ``rewards.compute`` builds its dict in)
PRESETS = ("paper", "terrainrl")
TERMS = {
    "paper": ("pose", "velocity", "joint_velocity", "torque"),
    "terrainrl": ("pose", "joint_velocity", "end_effector", "root_height", "com_velocity"),
}
_TWO_PI = 2.0 * np.pi
_DBL_MAX = float(np.finfo(np.float64).max)


def _cache_dir() -> None:
    """Give numba a writable cache directory where its own choices have none.

    numba caches beside the source (``__pycache__``) or, where that is read-only, in the
    user's cache directory; with neither writable (a read-only install in a container
    without a home) ``cache=True`` would refuse to compile at all, so a per-user
    directory under the system's temporary folder is named instead.
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "__pycache__")
    candidates = [here, os.path.dirname(here)]
    try:
        from numba.misc.appdirs import user_cache_dir

        candidates.append(user_cache_dir("numba"))
    except Exception:  # pragma: no cover - numba's layout moved
        pass
    for d in candidates:
        probe = d
        while not os.path.isdir(probe) and os.path.dirname(probe) != probe:
            probe = os.path.dirname(probe)  # the nearest existing parent must be writable
        if os.access(probe, os.W_OK):
            return
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    numba.config.CACHE_DIR = os.path.join(tempfile.gettempdir(), f"plaid-numba-{uid}")


_cache_dir()
_jit = numba.njit(cache=True, nogil=True, error_model="numpy")


# ------------------------------------------------------------------------- helpers
@_jit
def _pairwise(a, n):
    """The sum of a[:n] in the order of numpy's pairwise summation for n <= 128 (the
    order ``np.add.reduce`` takes along a contiguous axis): from 0 below 8 terms, else 8
    partial sums combined as a tree, then the remainder left to right."""
    if n < 8:
        res = 0.0
        for k in range(n):
            res += a[k]
        return res
    r0, r1, r2, r3 = a[0], a[1], a[2], a[3]
    r4, r5, r6, r7 = a[4], a[5], a[6], a[7]
    k = 8
    top = n - n % 8
    while k < top:
        r0 += a[k]
        r1 += a[k + 1]
        r2 += a[k + 2]
        r3 += a[k + 3]
        r4 += a[k + 4]
        r5 += a[k + 5]
        r6 += a[k + 6]
        r7 += a[k + 7]
        k += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while k < n:
        res += a[k]
        k += 1
    return res


@_jit
def _mod1(p):
    """``np.mod(p, 1.0)`` (numpy's divmod: fmod, then the divisor's sign)."""
    m = np.fmod(p, 1.0)
    if m != 0.0:
        if m < 0.0:
            m += 1.0
    else:
        m = 0.0
    return m


@_jit
def _phase(i, clip_t0, steps, ip, fp):
    """``Clip.phase(clip_t0 + steps * dt)`` of env i."""
    p = (clip_t0[i] + steps[i] * fp[DT]) / fp[DURATION]
    if ip[LOOP]:
        p = _mod1(p)
        if p >= 1.0:
            p = 0.0
    else:
        if p < 0.0:
            p = 0.0
        if p > 1.0:
            p = 1.0
    return p


@_jit
def _ground(heights, i, x, x_min, dx):
    """``observations.ground_heights`` of env i at one x (NaN for a NaN x)."""
    k = heights.shape[1]
    u = (x - x_min) / dx
    if u != u:
        return np.nan
    if u < 0.0:
        u = 0.0
    top = k - 1.000001
    if u > top:
        u = top
    j = int(u)
    f = u - j
    return heights[i, j] * (1.0 - f) + heights[i, j + 1] * f


@_jit
def _features(i, q, xipos, cvel, scom, heights, phase, ip, fp, bodies, points, out, bvel):
    """The observation of env i before clipping (float64) into ``out``, its body
    velocities (12, 2) into ``bvel``; returns the ground height under the pelvis."""
    rx = q[i, ip[RX]]
    pz = q[i, ip[RZ]] + fp[Z0]
    root = ip[ROOT_BODY]
    cx, cz = scom[i, root, 0], scom[i, root, 2]
    o_pos, o_vel = ip[O_POS], ip[O_VEL]
    for k in range(bodies.shape[0]):
        b = bodies[k]
        # cvel is the spatial velocity at the root subtree's centre of mass: v + w x r
        wy = cvel[i, b, 1]
        bx = xipos[i, b, 0]
        bz = xipos[i, b, 2]
        vx = cvel[i, b, 3] + wy * (bz - cz)
        vz = cvel[i, b, 5] - wy * (bx - cx)
        bvel[k, 0] = vx
        bvel[k, 1] = vz
        out[o_pos + 2 * k] = bx - rx
        out[o_pos + 2 * k + 1] = bz - pz
        out[o_vel + 2 * k] = vx
        out[o_vel + 2 * k + 1] = vz
    ph = _TWO_PI * phase
    out[ip[O_SIN]] = math.sin(ph)
    out[ip[O_COS]] = math.cos(ph)
    x_min, dx = fp[X_MIN], fp[DX]
    under = _ground(heights, i, rx + points[0], x_min, dx)
    o_ter = ip[O_TER]
    for m in range(1, points.shape[0]):
        out[o_ter + m - 1] = _ground(heights, i, rx + points[m], x_min, dx) - under
    out[ip[O_RH]] = pz - under
    return under


@_jit
def _finalize(feats, low, high, out):
    """``vec._finalize`` of one row: NaN -> 0, inf -> the largest float, clipped into
    [low, high], float32."""
    for j in range(feats.shape[0]):
        x = feats[j]
        if x != x:
            x = 0.0
        elif x == np.inf:
            x = _DBL_MAX
        elif x == -np.inf:
            x = -_DBL_MAX
        if not x >= low[j]:
            x = low[j]
        if not x <= high[j]:
            x = high[j]
        out[j] = x


@_jit
def _ref_index(phase, ip):
    """``ReferenceCharacter.at_stacked``'s grid rows and weight at ``phase``."""
    g = ip[GRID]
    if ip[LOOP]:
        x = _mod1(phase) * g
        fl = math.floor(x)
        i0 = int(fl) % g
        return i0, (i0 + 1) % g, x - fl
    p = phase
    if p < 0.0:
        p = 0.0
    if p > 1.0:
        p = 1.0
    x = p * g
    i0 = min(int(math.floor(x)), g - 1)
    return i0, i0 + 1, x - i0


@_jit
def _weighted_error(x, i, idx, ref, i0, i1, w, c, weights, buf):
    """sum_j weights[j] * (x[i, idx[j]] - the reference's column c + j)^2, pairwise."""
    n = idx.shape[0]
    w1 = 1.0 - w
    for j in range(n):
        d = x[i, idx[j]] - (w1 * ref[i0, c + j] + w * ref[i1, c + j])
        buf[j] = d * d * weights[j]
    return _pairwise(buf, n)


@_jit
def _reward(i, q, v, xpos, force, phase, under, bvel, rx, pz, ip, fp, pose_q, pose_v, feet,
            pose_w, com_w, torque_lim, ref, term_w, term_order, terms, buf):
    """``rewards.compute`` for env i: its terms into ``terms[:, i]``; returns the total."""
    i0, i1, w = _ref_index(phase, ip)
    w1 = 1.0 - w
    pose_err = _weighted_error(q, i, pose_q, ref, i0, i1, w, ip[C_POSE], pose_w, buf)
    vel_err = _weighted_error(v, i, pose_v, ref, i0, i1, w, ip[C_POSE_VEL], pose_w, buf)
    nb = bvel.shape[0]
    for k in range(nb):
        buf[k] = bvel[k, 0] * com_w[k]
    com_x = _pairwise(buf, nb)
    for k in range(nb):
        buf[k] = bvel[k, 1] * com_w[k]
    com_z = _pairwise(buf, nb)

    terms[0, i] = math.exp(-fp[S_POSE] * pose_err)
    if ip[PRESET] == 0:  # paper
        dv = com_x - fp[TARGET]
        terms[1, i] = math.exp(-fp[S_VEL] * dv * dv)
        terms[2, i] = math.exp(-fp[S_JVEL] * vel_err)
        nu = force.shape[1]
        for j in range(nu):
            tau = force[i, j] / torque_lim[j]
            buf[j] = tau * tau
        terms[3, i] = math.exp(-fp[S_TORQUE] * (_pairwise(buf, nu) / nu))
    else:  # terrainrl
        terms[1, i] = math.exp(-fp[S_JVEL] * vel_err)
        c = ip[C_EE]
        s = 0.0
        for f in range(feet.shape[0]):
            b = feet[f]
            d = (xpos[i, b, 0] - rx) - (w1 * ref[i0, c + 2 * f] + w * ref[i1, c + 2 * f])
            s += d * d
            d = (xpos[i, b, 2] - pz) - (w1 * ref[i0, c + 2 * f + 1] + w * ref[i1, c + 2 * f + 1])
            s += d * d
        terms[2, i] = math.exp(-fp[S_EE] * s)
        c = ip[C_RZ]
        dh = (pz - under) - (w1 * ref[i0, c] + w * ref[i1, c])
        terms[3, i] = math.exp(-fp[S_RH] * dh * dh)
        c = ip[C_COMV]
        d0 = com_x - (w1 * ref[i0, c] + w * ref[i1, c])
        d1 = com_z - (w1 * ref[i0, c + 1] + w * ref[i1, c + 1])
        terms[4, i] = math.exp(-fp[S_COM] * ((0.0 + d0 * d0) + d1 * d1))
    total = 0.0
    for k in range(term_order.shape[0]):
        total += term_w[k] * terms[term_order[k], i]
    return total


# ---------------------------------------------------------------------- entry points
@_jit
def _fields(state, ip):
    """qpos, qvel and ctrl (N, ...) as views of the state rows. The entry points take the
    state array itself, C-contiguous at every N, rather than the bound views (contiguous
    at N = 1 only), so that one compiled version serves every batch size."""
    q = state[:, ip[Q0]:ip[Q0] + ip[NQ]]
    v = state[:, ip[V0]:ip[V0] + ip[NV]]
    u = state[:, ip[U0]:ip[U0] + ip[NU]]
    return q, v, u


@_jit
def apply_actions(a, low, high, state, ip):
    """Clip PD targets a (N, A) into [low, high] and write them to the state's ctrl;
    False (and nothing written) if any is NaN or inf."""
    ctrl = _fields(state, ip)[2]
    n, m = a.shape
    for i in range(n):
        for j in range(m):
            if not math.isfinite(a[i, j]):
                return False
    for i in range(n):
        for j in range(m):
            x = np.float64(a[i, j])
            if not x >= low[j]:
                x = low[j]
            if not x <= high[j]:
                x = high[j]
            ctrl[i, j] = x
    return True


@_jit
def step(state, xpos, xipos, cvel, scom, sensor, force, heights, clip_t0, steps, ep_return,
         failed, ip, fp, bodies, pose_q, pose_v, falls, feet, points, low, high, pose_w,
         com_w, torque_lim, ref, term_w, term_order, obs, reward, terms, flags):
    """Everything of a control step after the physics, for every env: steps += 1, the
    observations (``obs``, float32), the reward terms (``terms`` rows) and the total
    (``reward``, zero where terminated, added to ``ep_return``), and ``flags`` rows
    terminated, truncated, fall, unstable. Returns the number of finished envs."""
    q, v, _ = _fields(state, ip)
    n = q.shape[0]
    feats = np.empty(low.shape[0])
    bvel = np.empty((bodies.shape[0], 2))
    buf = np.empty(max(pose_q.shape[0], bodies.shape[0], force.shape[1]))
    done = 0
    for i in range(n):
        steps[i] += 1
        phase = _phase(i, clip_t0, steps, ip, fp)
        under = _features(i, q, xipos, cvel, scom, heights, phase, ip, fp, bodies, points,
                          feats, bvel)
        _finalize(feats, low, high, obs[i])
        unstable = failed[i]
        for j in range(q.shape[1]):
            if not math.isfinite(q[i, j]):
                unstable = True
        for j in range(v.shape[1]):
            if not abs(v[i, j]) < fp[MAX_QVEL]:
                unstable = True
        fall = False
        for j in range(falls.shape[0]):
            if sensor[i, falls[j]] > 0:
                fall = True
        fall = fall and not unstable
        rx = q[i, ip[RX]]
        pz = q[i, ip[RZ]] + fp[Z0]
        r = _reward(i, q, v, xpos, force, phase, under, bvel, rx, pz, ip, fp, pose_q, pose_v,
                    feet, pose_w, com_w, torque_lim, ref, term_w, term_order, terms, buf)
        terminated = fall or unstable
        if terminated:
            r = 0.0
        reward[i] = r
        ep_return[i] += r
        truncated = (not terminated) and (steps[i] >= ip[MAX_STEPS] or rx > fp[X_TRUNC])
        flags[0, i] = terminated
        flags[1, i] = truncated
        flags[2, i] = fall
        flags[3, i] = unstable
        if terminated or truncated:
            done += 1
    return done


@_jit
def observe(rows, dest, state, xipos, cvel, scom, heights, clip_t0, steps, ip, fp, bodies,
            points, low, high, out):
    """The observations (float32) of envs ``rows`` into ``out[dest]``."""
    q = _fields(state, ip)[0]
    feats = np.empty(low.shape[0])
    bvel = np.empty((bodies.shape[0], 2))
    for k in range(rows.shape[0]):
        i = rows[k]
        phase = _phase(i, clip_t0, steps, ip, fp)
        _features(i, q, xipos, cvel, scom, heights, phase, ip, fp, bodies, points, feats, bvel)
        _finalize(feats, low, high, out[dest[k]])


@_jit
def _clip_at(t, ip, fp, start, seg_h, knots, hermite, both):
    """``Clip.sample`` at time t: the cubic's values into ``both[0]`` and its time
    derivatives into ``both[1]`` (zero outside a non-looping clip, as the forward
    speed, which is returned), evaluated as ``reference._Cubic`` does."""
    duration = fp[DURATION]
    moving = True
    if ip[LOOP]:
        tau = np.fmod(t, duration)  # np.mod(t, duration), numpy's divmod
        if tau != 0.0:
            if tau < 0.0:
                tau += duration
        else:
            tau = 0.0
    else:
        tau = min(max(t, 0.0), duration)
        moving = t >= 0.0 and t <= duration
    seg = np.searchsorted(start, tau, side="right") - 1
    seg = min(max(seg, 0), start.shape[0] - 1)
    h = seg_h[seg]
    x = (tau - start[seg]) / h
    if not x >= 0.0:
        x = 0.0
    if not x <= 1.0:
        x = 1.0
    x2 = x * x
    x3 = x2 * x
    basis = np.empty(8)  # the value's basis for p0 m0 p1 m1, then the slope's
    for b in range(8):
        basis[b] = ((hermite[0, b] * x3 + hermite[1, b] * x2) + hermite[2, b] * x) + hermite[3, b]
    for r in range(2):
        for c in range(knots.shape[2]):
            acc = 0.0
            for m in range(4):
                g = knots[seg, m, c]
                if m % 2 == 1:  # the tangents, scaled by the segment's duration
                    g = g * h
                acc += basis[4 * r + m] * g
            both[r, c] = acc
    for c in range(knots.shape[2]):
        both[1, c] = both[1, c] / h if moving else 0.0
    return fp[SPEED] if moving else 0.0


@_jit
def reset_state(ids, state, clip_t0, steps, ep_return, ip, fp, start, seg_h, knots, hermite,
                joint_q, joint_v, low, high):
    """The initial states of envs ``ids``: the clip's pose and velocities at ``clip_t0``
    into qpos, qvel and ctrl (the joints clipped to their limits), and their episode
    counters zeroed. The caller runs the batch's reset before and its forward stages
    after."""
    q, v, u = _fields(state, ip)
    nj = joint_q.shape[0]
    both = np.empty((2, knots.shape[2]))
    for k in range(ids.shape[0]):
        i = ids[k]
        speed = _clip_at(clip_t0[i], ip, fp, start, seg_h, knots, hermite, both)
        q[i, ip[RX]] = 0.0
        q[i, ip[RZ]] = both[0, nj] - fp[Z0]  # flat start zone: ground at z = 0
        q[i, ip[RP]] = both[0, nj + 1]
        for j in range(nj):
            q[i, joint_q[j]] = both[0, j]
            v[i, joint_v[j]] = both[1, j]
            x = both[0, j]
            if not x >= low[j]:
                x = low[j]
            if not x <= high[j]:
                x = high[j]
            u[i, j] = x
        v[i, ip[RVX]] = speed + both[1, nj + 2]
        v[i, ip[RVZ]] = both[1, nj]
        v[i, ip[RVP]] = both[1, nj + 1]
        steps[i] = 0
        ep_return[i] = 0.0
