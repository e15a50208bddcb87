"""Rigid-body dynamics of the 6-axis arm with the mould: RNEA, CRBA, forward dynamics.

Equation of motion (world-frame vectors, joint space):
    M(q) q'' + c(q, q') + g(q) = tau + J_M(q)^T w,
w = (F, T) the powder's wrench on the mould (world axes, torque about M's origin),
J_M the geometric Jacobian at M's origin.  Body i (i = 1..6) is rigid with DH frame i;
body 6 carries the mould payload (merged into its inertia).

- ``rnea_kernel``: recursive Newton-Euler (Luh, Walker & Paul 1980) in world vectors;
  gravity enters as a base acceleration -g; the wrench as a force on body 6.
- ``crba_kernel``: composite-rigid-body algorithm (Walker & Orin 1982) with spatial
  inertias expressed about the WORLD origin, so composites add without transforms:
  M_ij = s_i^T I^c_max(i,j) s_j, s_i = (z_{i-1}, o_{i-1} x z_{i-1}).
- forward dynamics: q'' = M^-1 (tau + J^T w - c - g) by Cholesky.
All kernels are numba ``njit(cache=True)`` on plain arrays (a co-simulation calls them
~10^5 times); the wrappers take a RobotModel.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from robomould.robot.kinematics import fk_kernel, jacobian_kernel, mould_origin_kernel

__all__ = ["inverse_dynamics", "mass_matrix", "forward_dynamics", "gravity_torque", "energy",
           "rnea_kernel", "crba_kernel", "fd_kernel", "chol_solve"]


@njit(cache=True)
def rnea_kernel(R, p, mass, com, inertia, grav, offset, q_d, q_dd, wrench, use_gravity, tau):
    """Joint torques for (q', q'') at the pose (R, p) from fk_kernel, with the external wrench
    (6,) acting on the mould at M's origin.  tau = ID(q, q', q'') - J^T w."""
    w = np.zeros(3)
    al = np.zeros(3)
    acc = np.zeros(3)
    if use_gravity:
        for k in range(3):
            acc[k] = -grav[k]
    f = np.zeros((6, 3))
    n = np.zeros((6, 3))
    c = np.zeros((6, 3))
    rc = np.zeros(3)
    r = np.zeros(3)
    t1 = np.zeros(3)
    t2 = np.zeros(3)
    Iw = np.zeros((3, 3))
    for i in range(6):
        z = R[i, :, 2]
        # alpha_i = alpha_{i-1} + z q''_i + w_{i-1} x z q'_i ;  w_i = w_{i-1} + z q'_i
        t1[0] = w[1] * z[2] - w[2] * z[1]
        t1[1] = w[2] * z[0] - w[0] * z[2]
        t1[2] = w[0] * z[1] - w[1] * z[0]
        for k in range(3):
            al[k] += z[k] * q_dd[i] + t1[k] * q_d[i]
            w[k] += z[k] * q_d[i]
            r[k] = p[i + 1, k] - p[i, k]
        # acceleration of o_i (a point of body i; o_{i-1} is on the joint axis)
        t1[0] = al[1] * r[2] - al[2] * r[1]
        t1[1] = al[2] * r[0] - al[0] * r[2]
        t1[2] = al[0] * r[1] - al[1] * r[0]
        t2[0] = w[1] * r[2] - w[2] * r[1]
        t2[1] = w[2] * r[0] - w[0] * r[2]
        t2[2] = w[0] * r[1] - w[1] * r[0]
        for k in range(3):
            acc[k] += t1[k]
        acc[0] += w[1] * t2[2] - w[2] * t2[1]
        acc[1] += w[2] * t2[0] - w[0] * t2[2]
        acc[2] += w[0] * t2[1] - w[1] * t2[0]
        # centre of mass, world
        for k in range(3):
            rc[k] = R[i + 1, k, 0] * com[i, 0] + R[i + 1, k, 1] * com[i, 1] + R[i + 1, k, 2] * com[i, 2]
            c[i, k] = p[i + 1, k] + rc[k]
        t1[0] = al[1] * rc[2] - al[2] * rc[1]
        t1[1] = al[2] * rc[0] - al[0] * rc[2]
        t1[2] = al[0] * rc[1] - al[1] * rc[0]
        t2[0] = w[1] * rc[2] - w[2] * rc[1]
        t2[1] = w[2] * rc[0] - w[0] * rc[2]
        t2[2] = w[0] * rc[1] - w[1] * rc[0]
        f[i, 0] = mass[i] * (acc[0] + t1[0] + w[1] * t2[2] - w[2] * t2[1])
        f[i, 1] = mass[i] * (acc[1] + t1[1] + w[2] * t2[0] - w[0] * t2[2])
        f[i, 2] = mass[i] * (acc[2] + t1[2] + w[0] * t2[1] - w[1] * t2[0])
        # inertia in world axes: R I R^T
        for a in range(3):
            for b in range(3):
                s = 0.0
                for u in range(3):
                    for v in range(3):
                        s += R[i + 1, a, u] * inertia[i, u, v] * R[i + 1, b, v]
                Iw[a, b] = s
        for k in range(3):
            t1[k] = Iw[k, 0] * w[0] + Iw[k, 1] * w[1] + Iw[k, 2] * w[2]
            n[i, k] = Iw[k, 0] * al[0] + Iw[k, 1] * al[1] + Iw[k, 2] * al[2]
        n[i, 0] += w[1] * t1[2] - w[2] * t1[1]
        n[i, 1] += w[2] * t1[0] - w[0] * t1[2]
        n[i, 2] += w[0] * t1[1] - w[1] * t1[0]
    # backward: force F and moment N (about o_i) the distal chain needs from joint i+1
    F = np.zeros(3)
    N = np.zeros(3)
    # the environment's wrench on the mould: the chain must supply -w
    pm = np.zeros(3)
    for k in range(3):
        pm[k] = p[6, k] + offset * R[6, k, 2]
        F[k] = -wrench[k]
        N[k] = -wrench[3 + k]
    for k in range(3):
        r[k] = pm[k] - p[6, k]
    N[0] += -(r[1] * wrench[2] - r[2] * wrench[1])
    N[1] += -(r[2] * wrench[0] - r[0] * wrench[2])
    N[2] += -(r[0] * wrench[1] - r[1] * wrench[0])
    for i in range(5, -1, -1):
        # move N from o_{i+1} to o_i and add body i's own terms
        for k in range(3):
            r[k] = p[i + 1, k] - p[i, k]
            rc[k] = c[i, k] - p[i, k]
        N[0] += r[1] * F[2] - r[2] * F[1] + rc[1] * f[i, 2] - rc[2] * f[i, 1] + n[i, 0]
        N[1] += r[2] * F[0] - r[0] * F[2] + rc[2] * f[i, 0] - rc[0] * f[i, 2] + n[i, 1]
        N[2] += r[0] * F[1] - r[1] * F[0] + rc[0] * f[i, 1] - rc[1] * f[i, 0] + n[i, 2]
        for k in range(3):
            F[k] += f[i, k]
        tau[i] = R[i, 0, 2] * N[0] + R[i, 1, 2] * N[1] + R[i, 2, 2] * N[2]


@njit(cache=True)
def crba_kernel(R, p, mass, com, inertia, M):
    """Joint-space mass matrix (6,6) by the composite-rigid-body algorithm (world-origin spatial
    inertias, (angular; linear) ordering)."""
    Ic = np.zeros((6, 6))
    s = np.zeros((6, 6))       # s[:, i] motion subspace of joint i
    for i in range(6):
        for k in range(3):
            s[k, i] = R[i, k, 2]
        s[3, i] = p[i, 1] * R[i, 2, 2] - p[i, 2] * R[i, 1, 2]
        s[4, i] = p[i, 2] * R[i, 0, 2] - p[i, 0] * R[i, 2, 2]
        s[5, i] = p[i, 0] * R[i, 1, 2] - p[i, 1] * R[i, 0, 2]
    cw = np.zeros(3)
    Fv = np.zeros(6)
    for i in range(5, -1, -1):
        m = mass[i]
        for k in range(3):
            cw[k] = p[i + 1, k] + R[i + 1, k, 0] * com[i, 0] + R[i + 1, k, 1] * com[i, 1] \
                + R[i + 1, k, 2] * com[i, 2]
        cc = cw[0] * cw[0] + cw[1] * cw[1] + cw[2] * cw[2]
        for a in range(3):
            for b in range(3):
                v = 0.0
                for u in range(3):
                    for w_ in range(3):
                        v += R[i + 1, a, u] * inertia[i, u, w_] * R[i + 1, b, w_]
                # I_c + m (|c|^2 1 - c c^T)
                v += m * ((cc if a == b else 0.0) - cw[a] * cw[b])
                Ic[a, b] += v
        # m S(c) block (angular rows, linear cols) and its transpose; m 1 block
        Ic[0, 4] += -m * cw[2]
        Ic[0, 5] += m * cw[1]
        Ic[1, 3] += m * cw[2]
        Ic[1, 5] += -m * cw[0]
        Ic[2, 3] += -m * cw[1]
        Ic[2, 4] += m * cw[0]
        Ic[4, 0] += -m * cw[2]
        Ic[5, 0] += m * cw[1]
        Ic[3, 1] += m * cw[2]
        Ic[5, 1] += -m * cw[0]
        Ic[3, 2] += -m * cw[1]
        Ic[4, 2] += m * cw[0]
        for k in range(3, 6):
            Ic[k, k] += m
        for a in range(6):
            v = 0.0
            for b in range(6):
                v += Ic[a, b] * s[b, i]
            Fv[a] = v
        for j in range(i + 1):
            v = 0.0
            for a in range(6):
                v += s[a, j] * Fv[a]
            M[i, j] = v
            M[j, i] = v


@njit(cache=True)
def chol_solve(A, b, x):
    """Solve A x = b for symmetric positive-definite A (6x6) by Cholesky (A is not modified)."""
    n = b.shape[0]
    L = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    y = np.zeros(n)
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@njit(cache=True)
def fd_kernel(R, p, mass, com, inertia, grav, offset, q_d, tau, wrench, jadd, qdd):
    """Forward dynamics: q'' = (M + diag jadd)^-1 (tau - RNEA(q, q', 0; w)) (RNEA already holds
    -J^T w); jadd (6,) an inertia added on each joint's own axis (rigid rotors; zeros = none)."""
    M = np.zeros((6, 6))
    crba_kernel(R, p, mass, com, inertia, M)
    for i in range(6):
        M[i, i] += jadd[i]
    zero = np.zeros(6)
    b = np.zeros(6)
    rnea_kernel(R, p, mass, com, inertia, grav, offset, q_d, zero, wrench, True, b)
    rhs = np.zeros(6)
    for i in range(6):
        rhs[i] = tau[i] - b[i]
    chol_solve(M, rhs, qdd)


# --- wrappers --------------------------------------------------------------------------

def _pose(model, q):
    R = np.empty((7, 3, 3))
    p = np.empty((7, 3))
    fk_kernel(model.dh, np.asarray(q, dtype=float), R, p)
    return R, p


def _w(wrench):
    return np.zeros(6) if wrench is None else np.asarray(wrench, dtype=float)


def inverse_dynamics(model, q, qd, qdd, wrench=None) -> np.ndarray:
    """tau (6,) N m such that the arm moves with (q, q', q'') under gravity and the wrench on M."""
    R, p = _pose(model, q)
    tau = np.empty(6)
    rnea_kernel(R, p, model.mass, model.com, model.inertia, model.gravity, model.flange_offset_m,
                np.asarray(qd, dtype=float), np.asarray(qdd, dtype=float), _w(wrench), True, tau)
    return tau


def gravity_torque(model, q) -> np.ndarray:
    """Static holding torque g(q) (6,) N m (what the drives supply to hold the arm still)."""
    return inverse_dynamics(model, q, np.zeros(6), np.zeros(6))


def mass_matrix(model, q) -> np.ndarray:
    R, p = _pose(model, q)
    M = np.empty((6, 6))
    crba_kernel(R, p, model.mass, model.com, model.inertia, M)
    return M


def forward_dynamics(model, q, qd, tau, wrench=None) -> np.ndarray:
    R, p = _pose(model, q)
    qdd = np.empty(6)
    fd_kernel(R, p, model.mass, model.com, model.inertia, model.gravity, model.flange_offset_m,
              np.asarray(qd, dtype=float), np.asarray(tau, dtype=float), _w(wrench), np.zeros(6), qdd)
    return qdd


def energy(model, q, qd) -> float:
    """Kinetic + gravitational potential energy (J); potential zero at z = 0."""
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    R, p = _pose(model, q)
    ke = 0.5 * qd @ mass_matrix(model, q) @ qd
    pe = 0.0
    for i in range(6):
        c = p[i + 1] + R[i + 1] @ model.com[i]
        pe -= model.mass[i] * float(model.gravity @ c)
    return float(ke + pe)
