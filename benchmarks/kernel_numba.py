"""Experiment: the closed-loop game solve as one numba kernel, against the JAX solver.

docs/performance.md names a hand-written kernel as what issue #3's real-time factor (>= 50
for two agents) would need. This script measures what such a kernel buys before anyone builds
it into the package: it is the same algorithm as :func:`ipgsim.ilqr.make_solver` applied to
:data:`ipgsim.game.GAME` (augmented Lagrangian iLQR, Gauss-Newton constraint terms, clamped
controls, the same line search, regulariser schedule and stopping rules), written as plain
loops for games with circle obstacles and no external agents (the narrow way's IPG games).

Run ``python benchmarks/kernel_numba.py [--cases K] [--repeats R]`` (needs ``numba``, in the
``bench`` extra; numba caches its compiled kernel next to this file, in ``__pycache__``). It
runs K published narrow-way cases with the ``ipg`` planner, records every batched solve the
planner makes (parameters, warm start, budget; rescues are not recorded) and replays it three
ways, interleaved, best of R: each row with the JAX solver, the batch vmapped (as the planner
called it until 2026-12-18), and each row with the kernel. The last line of stdout is one JSON
object: seconds of each over all replayed solves and their ratios, ms per closed-loop step,
iterations of each, the share of solves whose iteration counts agree, the largest difference
between the JAX and the kernel's plans (metres), trial rollouts per iteration, and us per
iteration. The kernel differs from JAX by rounding only (its sums run in another order); a
solve on a knife edge (a line search accepting or not by 1e-12) could take another path, which
the agreement figures would show.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace

from ipgsim.executors import worker_setup

worker_setup("")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

try:
    import numba as nb
except ImportError:
    sys.exit("kernel_numba.py needs numba: .venv/bin/pip install -e '.[bench]'")
import numpy as np  # noqa: E402

from _meta import solver_overrides  # noqa: E402
from ipgsim import planners, scenarios  # noqa: E402
from ipgsim.sim import SimConfig, run  # noqa: E402

EPS = 1e-12
INACTIVE = -1.0


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- the kernel


@nb.njit(cache=True, inline="always", error_model="numpy")
def _cons(x, k, radius, v_min, v_max, active, bnd, circ, c):
    """Stage constraints ``c (nc,)`` at stage ``k``, in the game's order (velocity bounds,
    boundary, circles, pairs); switched-off ones held at ``INACTIVE``."""
    N = radius.shape[0]
    M = circ.shape[0]
    vel_on = k >= 1
    pos_on = k >= 2
    o = 0
    for i in range(N):
        on = active[i] > 0 and vel_on
        v = x[4 * i + 3]
        c[o] = v_min[i] - v if on else INACTIVE
        c[o + 1] = v - v_max[i] if on else INACTIVE
        o += 2
    for i in range(N):
        on = active[i] > 0 and pos_on
        px, py, r = x[4 * i], x[4 * i + 1], radius[i]
        c[o] = r - (px - bnd[0]) if on else INACTIVE
        c[o + 1] = r - (py - bnd[1]) if on else INACTIVE
        c[o + 2] = r - (bnd[2] - px) if on else INACTIVE
        c[o + 3] = r - (bnd[3] - py) if on else INACTIVE
        o += 4
    for i in range(N):
        on = active[i] > 0 and pos_on
        for q in range(M):
            if on:
                dx, dy = x[4 * i] - circ[q, 0], x[4 * i + 1] - circ[q, 1]
                c[o] = radius[i] - (math.sqrt(dx * dx + dy * dy + EPS) - circ[q, 2])
            else:
                c[o] = INACTIVE
            o += 1
    for i in range(N):
        for j in range(i + 1, N):
            if active[i] * active[j] > 0 and pos_on:
                dx, dy = x[4 * i] - x[4 * j], x[4 * i + 1] - x[4 * j + 1]
                c[o] = radius[i] + radius[j] - math.sqrt(dx * dx + dy * dy + EPS)
            else:
                c[o] = INACTIVE
            o += 1


@nb.njit(cache=True, error_model="numpy")
def _cons_jacobian(x, k, radius, active, circ, Jt):
    """Transposed Jacobian ``Jt (4N, nc)`` of :func:`_cons` (zero where switched off)."""
    N = radius.shape[0]
    M = circ.shape[0]
    Jt[:, :] = 0.0
    o = 0
    for i in range(N):
        if active[i] > 0 and k >= 1:
            Jt[4 * i + 3, o] = -1.0
            Jt[4 * i + 3, o + 1] = 1.0
        o += 2
    pos_on = k >= 2
    for i in range(N):
        if active[i] > 0 and pos_on:
            Jt[4 * i, o] = -1.0
            Jt[4 * i + 1, o + 1] = -1.0
            Jt[4 * i, o + 2] = 1.0
            Jt[4 * i + 1, o + 3] = 1.0
        o += 4
    for i in range(N):
        for q in range(M):
            if active[i] > 0 and pos_on:
                dx, dy = x[4 * i] - circ[q, 0], x[4 * i + 1] - circ[q, 1]
                d = math.sqrt(dx * dx + dy * dy + EPS)
                Jt[4 * i, o] = -dx / d
                Jt[4 * i + 1, o] = -dy / d
            o += 1
    for i in range(N):
        for j in range(i + 1, N):
            if active[i] * active[j] > 0 and pos_on:
                dx, dy = x[4 * i] - x[4 * j], x[4 * i + 1] - x[4 * j + 1]
                d = math.sqrt(dx * dx + dy * dy + EPS)
                Jt[4 * i, o] = -dx / d
                Jt[4 * i + 1, o] = -dy / d
                Jt[4 * j, o] = dx / d
                Jt[4 * j + 1, o] = dy / d
            o += 1


@nb.njit(cache=True, error_model="numpy")
def _dyn(x, u, ts, out):
    N = x.shape[0] // 4
    for i in range(N):
        px, py, th, v = x[4 * i], x[4 * i + 1], x[4 * i + 2], x[4 * i + 3]
        out[4 * i] = px + ts * v * math.cos(th)
        out[4 * i + 1] = py + ts * v * math.sin(th)
        out[4 * i + 2] = th + ts * u[2 * i + 1]
        out[4 * i + 3] = v + ts * u[2 * i]


@nb.njit(cache=True, error_model="numpy")
def _phr(c, lam, mu):
    s = 0.0
    for q in range(c.shape[0]):
        f = max(0.0, lam[q] + mu[q] * c[q])
        s += (f * f - lam[q] * lam[q]) / (2.0 * mu[q])
    return s


@nb.njit(cache=True, error_model="numpy")
def _merit(cost, C, ct, h, lam, mu, lam_t, mu_t, lam_eq, mu_eq):
    m = cost
    for k in range(C.shape[0]):
        m += _phr(C[k], lam[k], mu[k])
    m += _phr(ct, lam_t, mu_t)
    for q in range(h.shape[0]):
        m += lam_eq[q] * h[q] + 0.5 * mu_eq[q] * h[q] * h[q]
    return m


@nb.njit(cache=True, error_model="numpy")
def _derivs(X, U, C, ct, h, P, lam, mu, lam_t, mu_t, lam_eq, mu_eq, gz, Hz, Fc, vx, vxx, Jt):
    """Quadratic model of the merit: stage gradients ``gz (T, nz)`` and Hessians ``Hz (T, nz,
    nz)`` with the Gauss-Newton constraint terms, the dynamics' varying entries ``Fc (T, N,
    4)``, terminal ``vx, vxx``."""
    goal, Q, R, B, Qf, eq_on, radius, v_min, v_max = P[:9]
    u_min, u_max, active, d_safe, D, ts, bnd, circ = P[9:]
    T = U.shape[0]
    N = goal.shape[0]
    n = 4 * N
    nc = C.shape[1]
    for k in range(T):
        x, u = X[k], U[k]
        g, H, F = gz[k], Hz[k], Fc[k]
        g[:] = 0.0
        H[:, :] = 0.0
        for i in range(N):
            a = 1.0 if active[i] > 0 else 0.0
            for q in range(4):
                g[4 * i + q] = a * 2.0 * Q[i, q] * (x[4 * i + q] - goal[i, q])
                H[4 * i + q, 4 * i + q] = a * 2.0 * Q[i, q]
            v = x[4 * i + 3]
            sl = -1.0 if -v > 0 else (-0.5 if -v == 0 else 0.0)
            g[4 * i + 3] += a * B[i] * sl
            for q in range(2):
                g[n + 2 * i + q] = 2.0 * R[i, q] * u[2 * i + q]
                H[n + 2 * i + q, n + 2 * i + q] = 2.0 * R[i, q]
        p = 0
        for i in range(N):
            for j in range(i + 1, N):
                on = active[i] * active[j]
                dx, dy = x[4 * i] - x[4 * j], x[4 * i + 1] - x[4 * j + 1]
                d = math.sqrt(dx * dx + dy * dy + EPS)
                aa = d - d_safe[p]
                gap = min(aa, 0.0)
                gp = 1.0 if aa < 0 else (0.5 if aa == 0 else 0.0)
                nx, ny = dx / d, dy / d
                c1 = on * 2.0 * D[p] * gp * gap
                gxp, gyp = c1 * nx, c1 * ny
                c2 = on * 2.0 * D[p] * gp * gp
                c3 = on * 2.0 * D[p] * gp * gap / d
                hxx = c2 * nx * nx + c3 * (1.0 - nx * nx)
                hxy = c2 * nx * ny + c3 * (-nx * ny)
                hyy = c2 * ny * ny + c3 * (1.0 - ny * ny)
                g[4 * i] += gxp
                g[4 * i + 1] += gyp
                g[4 * j] -= gxp
                g[4 * j + 1] -= gyp
                for a_, b_, sgn in (
                    (4 * i, 4 * i, 1.0),
                    (4 * j, 4 * j, 1.0),
                    (4 * i, 4 * j, -1.0),
                    (4 * j, 4 * i, -1.0),
                ):
                    H[a_, b_] += sgn * hxx
                    H[a_, b_ + 1] += sgn * hxy
                    H[a_ + 1, b_] += sgn * hxy
                    H[a_ + 1, b_ + 1] += sgn * hyy
                p += 1
        for i in range(N):  # the entries of A that vary; the rest of [A B] is 1, ts or 0
            th, v = x[4 * i + 2], x[4 * i + 3]
            tv = ts * v
            F[i, 0] = -tv * math.sin(th)
            F[i, 1] = tv * math.cos(th)
            F[i, 2] = ts * math.cos(th)
            F[i, 3] = ts * math.sin(th)
        _cons(x, k, radius, v_min, v_max, active, bnd, circ, C[k])
        _cons_jacobian(x, k, radius, active, circ, Jt)
        for q in range(nc):
            f = max(0.0, lam[k, q] + mu[k, q] * C[k, q])
            if f > 0:
                w = mu[k, q]
                for a_ in range(n):
                    ja = Jt[a_, q]
                    if ja != 0.0:
                        g[a_] += ja * f
                        for b_ in range(n):
                            H[a_, b_] += ja * w * Jt[b_, q]
    xT = X[T]
    vx[:] = 0.0
    vxx[:, :] = 0.0
    for i in range(N):
        for q in range(4):
            w = active[i] * Qf[i, q]
            vx[4 * i + q] = 2.0 * w * (xT[4 * i + q] - goal[i, q])
            vxx[4 * i + q, 4 * i + q] = 2.0 * w
    _cons(xT, T, radius, v_min, v_max, active, bnd, circ, ct)
    _cons_jacobian(xT, T, radius, active, circ, Jt)
    for q in range(ct.shape[0]):
        f = max(0.0, lam_t[q] + mu_t[q] * ct[q])
        if f > 0:
            for a_ in range(n):
                ja = Jt[a_, q]
                if ja != 0.0:
                    vx[a_] += ja * f
                    for b_ in range(n):
                        vxx[a_, b_] += ja * mu_t[q] * Jt[b_, q]
    for i in range(N):
        on = eq_on[i] * active[i]
        for q in range(4):
            r = 4 * i + q
            vx[r] += on * (lam_eq[r] + mu_eq[r] * h[r])
            vxx[r, r] += on * mu_eq[r] * on
    for a_ in range(n):
        for b_ in range(a_ + 1, n):
            s = 0.5 * (vxx[a_, b_] + vxx[b_, a_])
            vxx[a_, b_] = s
            vxx[b_, a_] = s


@nb.njit(cache=True, inline="always", error_model="numpy")
def _ft_mul(Fc, ts, Min, Mout, L):
    """``Mout[:, :L] = [A B]^T Min[:, :L]`` for the unicycle (``Fc (N, 4)``: the entries of
    A that vary), its zeros skipped: per agent the rows are those of the dense product term
    by term (adding ``0 * x`` changes nothing)."""
    N = Fc.shape[0]
    n = 4 * N
    for i in range(N):
        f20, f21, f30, f31 = Fc[i, 0], Fc[i, 1], Fc[i, 2], Fc[i, 3]
        for c in range(L):
            r0, r1, r2, r3 = Min[4 * i, c], Min[4 * i + 1, c], Min[4 * i + 2, c], Min[4 * i + 3, c]
            Mout[4 * i, c] = r0
            Mout[4 * i + 1, c] = r1
            Mout[4 * i + 2, c] = f20 * r0 + f21 * r1 + r2
            Mout[4 * i + 3, c] = f30 * r0 + f31 * r1 + r3
            Mout[n + 2 * i, c] = ts * r3
            Mout[n + 2 * i + 1, c] = ts * r2


@nb.njit(cache=True, error_model="numpy")
def _backward(gz, Hz, Fc, ts, vx0, vxx0, reg, U, lo, hi, S, W):
    """Riccati pass with clamped controls (as :func:`ipgsim.ilqr.make_solver`'s): fills ``S
    (T, m, 1+n)`` = [k K]; returns the predicted decrease terms dv1, dv2 and ok."""
    T, m = U.shape
    n = vx0.shape[0]
    nz = n + m
    vx, vxx, qz, Qzz, FV, M, QS, SQS, SG, free, FVt, G = W
    vx[:] = vx0
    vxx[:, :] = vxx0
    dv1 = 0.0
    dv2 = 0.0
    ok = True
    for k in range(T - 1, -1, -1):
        fk = Fc[k]
        _ft_mul(fk, ts, vx.reshape((n, 1)), G, 1)
        for a in range(nz):
            qz[a] = gz[k, a] + G[a, 0]
        _ft_mul(fk, ts, vxx, FV, n)  # FV = Ft Vxx
        for a in range(nz):
            for c in range(n):
                FVt[c, a] = FV[a, c]
        _ft_mul(fk, ts, FVt, G, nz)  # G[b, a] = (FV Ft^T)[a, b]
        for a in range(nz):
            for b in range(nz):
                Qzz[a, b] = G[b, a]
        for a in range(nz):
            for b in range(nz):
                Qzz[a, b] += Hz[k, a, b]
        for a in range(nz):
            for b in range(a + 1, nz):
                v = 0.5 * (Qzz[a, b] + Qzz[b, a])
                Qzz[a, b] = v
                Qzz[b, a] = v
        for i in range(m):
            qu = qz[n + i]
            t = 1e-9 * (1.0 + abs(hi[i] - lo[i]))
            at_lo = lo[i] + t >= U[k, i]
            at_hi = hi[i] - t <= U[k, i]
            free[i] = not ((at_lo and qu > 0) or (at_hi and qu < 0))
        for i in range(m):  # [quu_f | G on free rows]
            for j in range(m):
                if free[i] and free[j]:
                    M[i, j] = Qzz[n + i, n + j] + (reg if i == j else 0.0)
                else:
                    M[i, j] = 1.0 if i == j else 0.0
            M[i, m] = qz[n + i] if free[i] else 0.0
            for b in range(n):
                M[i, m + 1 + b] = Qzz[n + i, b] if free[i] else 0.0
        for j in range(m):  # Gauss-Jordan without pivoting
            p = M[j, j]
            if not p > 0.0:
                ok = False
            for c in range(m + 1 + n):
                M[j, c] = M[j, c] / p
            for i in range(m):
                if i != j:
                    f = M[i, j]
                    for c in range(m + 1 + n):
                        M[i, c] -= f * M[j, c]
        Sk = S[k]
        for i in range(m):
            for c in range(1 + n):
                Sk[i, c] = -M[i, m + c]
                if not math.isfinite(Sk[i, c]):
                    ok = False
        QS[:, :] = 0.0  # QS = quu S
        for i in range(m):
            for j in range(m):
                f = Qzz[n + i, n + j]
                for c in range(1 + n):
                    QS[i, c] += f * Sk[j, c]
        SQS[:, :] = 0.0  # SQS = S^T quu S, SG = S^T [qu Qux]
        SG[:, :] = 0.0
        for a in range(1 + n):
            for i in range(m):
                f = Sk[i, a]
                if f != 0.0:
                    for b in range(1 + n):
                        SQS[a, b] += f * QS[i, b]
                    SG[a, 0] += f * qz[n + i]
                    for b in range(n):
                        SG[a, 1 + b] += f * Qzz[n + i, b]
        for b in range(n):
            vx[b] = qz[b] + SQS[1 + b, 0] + SG[1 + b, 0] + SG[0, 1 + b]
        for a in range(n):
            for b in range(n):
                FV[a, b] = Qzz[a, b] + SQS[1 + a, 1 + b] + SG[1 + a, 1 + b] + SG[1 + b, 1 + a]
        for a in range(n):
            for b in range(n):
                vxx[a, b] = 0.5 * (FV[a, b] + FV[b, a])
        dv1 += SG[0, 0]
        dv2 += 0.5 * SQS[0, 0]
    return dv1, dv2, ok


@nb.njit(cache=True, inline="always", error_model="numpy")
def _stage_fused(x, u, k, P, c, lam_k, mu_k):
    """Stage cost, constraints (into ``c``) and their PHR term."""
    goal, Q, R, B, Qf, eq_on, radius, v_min, v_max = P[:9]
    u_min, u_max, active, d_safe, D, ts, bnd, circ = P[9:]
    N = goal.shape[0]
    cost = 0.0
    for i in range(N):
        uu = R[i, 0] * u[2 * i] ** 2 + R[i, 1] * u[2 * i + 1] ** 2
        if active[i] > 0:
            t = 0.0
            for q in range(4):
                e = x[4 * i + q] - goal[i, q]
                t += Q[i, q] * e * e
            cost += t + uu + B[i] * max(-x[4 * i + 3], 0.0)
        else:
            cost += uu
    p = 0
    for i in range(N):
        for j in range(i + 1, N):
            if active[i] * active[j] > 0:
                dx, dy = x[4 * i] - x[4 * j], x[4 * i + 1] - x[4 * j + 1]
                gap = min(math.sqrt(dx * dx + dy * dy + EPS) - d_safe[p], 0.0)
                cost += D[p] * gap * gap
            p += 1
    _cons(x, k, radius, v_min, v_max, active, bnd, circ, c)
    phr = 0.0
    for q in range(c.shape[0]):
        lq = lam_k[q]
        f = max(0.0, lq + mu_k[q] * c[q])
        if f != 0.0 or lq != 0.0:
            phr += (f * f - lq * lq) / (2.0 * mu_k[q])
    return cost, phr


@nb.njit(cache=True, error_model="numpy")
def _trial(X, U, S, alpha, lo, hi, P, lam, mu, lam_t, mu_t, lam_eq, mu_eq, Xn, Un, Cn, ctn, hn, dx):
    """Forward pass at step ``alpha`` with its objective and merit, in one sweep."""
    goal, Q, R, B, Qf, eq_on, radius, v_min, v_max = P[:9]
    u_min, u_max, active, d_safe, D, ts, bnd, circ = P[9:]
    T, m = U.shape
    n = X.shape[1]
    N = n // 4
    Xn[0] = X[0]
    cost = 0.0
    phr = 0.0
    for k in range(T):
        xk = Xn[k]
        for b in range(n):
            dx[b] = xk[b] - X[k, b]
        for i in range(m):
            s = 0.0
            for b in range(n):
                s += S[k, i, 1 + b] * dx[b]
            u = U[k, i] + alpha * S[k, i, 0] + s
            Un[k, i] = min(max(u, lo[i]), hi[i])
        c, pk = _stage_fused(xk, Un[k], k, P, Cn[k], lam[k], mu[k])
        cost += c
        phr += pk
        _dyn(xk, Un[k], ts, Xn[k + 1])
    xT = Xn[T]
    for i in range(N):
        if active[i] != 0.0:
            t = 0.0
            for q in range(4):
                e = xT[4 * i + q] - goal[i, q]
                t += Qf[i, q] * e * e
            cost += active[i] * t
    _, pT = _stage_fused(xT, Un[0], T, P, ctn, lam_t, mu_t)  # the stage cost is not used
    eq = 0.0
    for i in range(N):
        on = eq_on[i] * active[i]
        for q in range(4):
            r = 4 * i + q
            hq = on * (xT[r] - goal[i, q])
            hn[r] = hq
            eq += lam_eq[r] * hq + 0.5 * mu_eq[r] * hq * hq
    return cost, cost + phr + pT + eq


@nb.njit(cache=True, error_model="numpy")
def solve(P, x0, U0, lam, mu, lam_t, mu_t, lam_eq, mu_eq, reg0, max_iter, cfg):
    """The closed-loop solve; ``cfg`` = (max_outer, max_outer_eq, rel_tol, abs_tol,
    constraint_tol, penalty_scale, penalty_max, penalty_max_eq, lam_max, lam_max_eq,
    reg_init, reg_min, reg_max, reg_scale, n_alphas, armijo). Returns X, U, cost, iterations,
    outer, duals, reg."""
    (
        max_outer,
        max_outer_eq,
        rel_tol,
        abs_tol,
        ctol,
        p_scale,
        p_max,
        p_max_eq,
        lam_max,
        lam_max_eq,
        reg_init,
        reg_min,
        reg_max,
        reg_scale,
        n_alphas,
        armijo,
    ) = cfg
    goal, Q, R, B, Qf, eq_on, radius, v_min, v_max = P[:9]
    u_min, u_max, active, d_safe, D, ts, bnd, circ = P[9:]
    T, m = U0.shape
    n = x0.shape[0]
    nz = n + m
    nc = lam.shape[1]
    lo = u_min.reshape(-1).copy()
    hi = u_max.reshape(-1).copy()
    lam, mu, lam_t, mu_t = lam.copy(), mu.copy(), lam_t.copy(), mu_t.copy()
    lam_eq, mu_eq = lam_eq.copy(), mu_eq.copy()
    U = np.empty((T, m))
    for k in range(T):
        for i in range(m):
            U[k, i] = min(max(U0[k, i], lo[i]), hi[i])
    C = np.empty((T, nc))
    ct = np.empty(nc)
    h = np.empty(n)
    Jt = np.zeros((n, nc))
    dx = np.empty(n)
    # the starting point: a trial with no step from a zero reference is the rollout of U
    S = np.zeros((T, m, 1 + n))
    Xn = np.zeros((T + 1, n))
    Xn[0] = x0
    X, Un = np.empty_like(Xn), np.empty_like(U)
    cost, merit = _trial(
        Xn, U, S, 0.0, lo, hi, P, lam, mu, lam_t, mu_t, lam_eq, mu_eq, X, Un, C, ct, h, dx
    )
    U, Un = Un, U
    # trial buffers
    Cn, ctn, hn = np.empty_like(C), np.empty_like(ct), np.empty_like(h)
    gz = np.empty((T, nz))
    Hz = np.empty((T, nz, nz))
    Fc = np.empty((T, n // 4, 4))
    vx = np.empty(n)
    vxx = np.empty((n, n))
    W = (
        np.empty(n),
        np.empty((n, n)),
        np.empty(nz),
        np.empty((nz, nz)),
        np.empty((nz, n)),
        np.empty((m, m + 1 + n)),
        np.empty((m, 1 + n)),
        np.empty((1 + n, 1 + n)),
        np.empty((1 + n, 1 + n)),
        np.empty(m, np.bool_),
        np.empty((n, nz)),
        np.empty((nz, nz)),
    )
    Cd, ctd = np.empty_like(C), np.empty_like(ct)
    reg = reg0
    it = 0
    trials = 0
    outer = 0
    stale = True
    done = False
    while not done:
        if stale:
            _derivs(
                X, U, Cd, ctd, h, P, lam, mu, lam_t, mu_t, lam_eq, mu_eq, gz, Hz, Fc, vx, vxx, Jt
            )
        dv1, dv2, ok = _backward(gz, Hz, Fc, ts, vx, vxx, reg, U, lo, hi, S, W)
        merit0 = merit
        accepted = False
        j = 0
        while ok and (not accepted) and j < n_alphas:
            a = 0.5**j
            cn, mn = _trial(
                X, U, S, a, lo, hi, P, lam, mu, lam_t, mu_t, lam_eq, mu_eq, Xn, Un, Cn, ctn, hn, dx
            )
            expected = -(a * dv1 + a * a * dv2)
            if math.isfinite(mn) and (merit0 - mn >= armijo * expected) and (mn <= merit0):
                accepted = True
            j += 1
        trials += j
        if accepted:
            X, Xn = Xn, X
            U, Un = Un, U
            C, Cn = Cn, C
            ct, ctn = ctn, ct
            h, hn = hn, h
            cost = cn
            merit = mn
        decrease = merit0 - merit
        tiny_model = ok and (-(dv1 + dv2) <= abs_tol)
        small_step = accepted and (decrease <= rel_tol * (abs(merit0) + 1e-12))
        reg_up = min(reg * reg_scale, reg_max * 10)
        reg = max(reg / reg_scale, reg_min) if accepted else reg_up
        stuck = (not accepted) and reg > reg_max
        inner_done = small_step or tiny_model or stuck
        it += 1
        last = it >= max_iter
        iv = 0.0
        for k in range(T):
            for q in range(nc):
                iv = max(iv, C[k, q])
        for q in range(nc):
            iv = max(iv, ct[q])
        viol = iv
        for q in range(n):
            viol = max(viol, abs(h[q]))
        feasible = viol <= ctol
        ineq_ok = iv <= ctol
        out_of_updates = (outer >= max_outer) or (ineq_ok and outer >= max_outer_eq)
        done = (inner_done and (feasible or out_of_updates)) or last
        do_update = inner_done and not done
        if do_update:
            for k in range(T):
                for q in range(nc):
                    cq = C[k, q]
                    lam[k, q] = min(max(lam[k, q] + mu[k, q] * cq, 0.0), lam_max)
                    if cq > ctol:
                        mu[k, q] = min(mu[k, q] * p_scale, p_max)
            for q in range(nc):
                cq = ct[q]
                lam_t[q] = min(max(lam_t[q] + mu_t[q] * cq, 0.0), lam_max)
                if cq > ctol:
                    mu_t[q] = min(mu_t[q] * p_scale, p_max)
            for q in range(n):
                lam_eq[q] = min(max(lam_eq[q] + mu_eq[q] * h[q], -lam_max_eq), lam_max_eq)
                if abs(h[q]) > ctol:
                    mu_eq[q] = min(mu_eq[q] * p_scale, p_max_eq)
            merit = _merit(cost, C, ct, h, lam, mu, lam_t, mu_t, lam_eq, mu_eq)
            reg = max(reg, reg_init)
            if stuck:
                reg = reg_init
            outer += 1
        stale = accepted or do_update
    return X, U, cost, it, outer, lam, mu, lam_t, mu_t, lam_eq, mu_eq, reg, trials


# ----------------------------------------------------------------------------- replay


def _np(a):
    return np.ascontiguousarray(np.asarray(a, dtype=float))


def params_tuple(p) -> tuple:
    """One row of :class:`ipgsim.game.GameParams` as the kernel's tuple of arrays."""
    if p.ext_traj.shape[1] or p.world.edges_a.shape[0]:
        raise ValueError("the kernel covers circle obstacles and no external agents only")
    return (
        _np(p.goal),
        _np(p.Q),
        _np(p.R),
        _np(p.B),
        _np(p.Qf),
        _np(p.eq_on),
        _np(p.radius),
        _np(p.v_min),
        _np(p.v_max),
        _np(p.u_min),
        _np(p.u_max),
        _np(p.active),
        _np(p.d_safe),
        _np(p.D),
        float(p.ts),
        _np(p.world.boundary),
        _np(p.world.circles).reshape(-1, 3),
    )


def cfg_tuple(c) -> tuple:
    meq = c.max_outer if c.max_outer_eq is None else c.max_outer_eq
    return (
        c.max_outer,
        meq,
        c.rel_tol,
        c.abs_tol,
        c.constraint_tol,
        c.penalty_scale,
        c.penalty_max,
        c.penalty_max_eq,
        c.lam_max,
        c.lam_max_eq,
        c.reg_init,
        c.reg_min,
        c.reg_max,
        c.reg_scale,
        c.n_alphas,
        c.armijo,
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", type=int, default=5, help="published cases to record")
    ap.add_argument("--repeats", type=int, default=3, help="timed replays (best is kept)")
    ap.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="replay with this SolverConfig field changed (both solvers; repeatable), e.g. "
        "penalty_max=1e5; recorded penalties above a lowered cap are clipped to it",
    )
    args = ap.parse_args()
    try:
        options = solver_overrides(args.option)
    except ValueError as e:
        sys.exit(f"--option {e}")

    from ipgsim import ilqr
    from ipgsim.game import GAME

    captured = []
    orig = planners.solve_rows

    def spy(params, x0, memory, config, *a, **k):
        captured.append((params, x0, memory, config))
        return orig(params, x0, memory, config, *a, **k)

    planners.solve_rows = spy
    cases = scenarios.paper_cases()[: args.cases]
    t = time.perf_counter()
    for sc in cases:
        run(sc.with_method("ipg"), SimConfig(max_time=10.0))
    planners.solve_rows = orig
    log(f"recorded {len(captured)} batched solves in {time.perf_counter() - t:.1f} s")

    config = captured[0][3]
    rec = config.solver  # the warm starts are the recorded ones
    cfg = replace(rec, **options)
    # the batch vectorised, as docs/performance.md measured it (the planner's default solves
    # the rows one after another since 2026-12-18, which "jax_rows" approximates)
    prepare = planners._batched(rec, config.warm_duals, "vmap")[0]
    vsolve = planners._batched(cfg, config.warm_duals, "vmap")[1]
    jsolve = ilqr.make_solver(GAME, cfg)
    ncfg = cfg_tuple(cfg)
    rows = []  # (jax inputs, numba inputs)
    batches = []
    for params, x0, memory, _ in captured:
        U0, d0, r0 = prepare(params, x0, memory)
        d0 = d0._replace(
            mu=jnp.minimum(d0.mu, cfg.penalty_max),
            mu_t=jnp.minimum(d0.mu_t, cfg.penalty_max),
            mu_eq=jnp.minimum(d0.mu_eq, cfg.penalty_max_eq),
        )
        batches.append((params, x0, U0, d0, r0))
        for r in range(x0.shape[0]):
            take = lambda tr: jax.tree.map(lambda a: a[r], tr)  # noqa: B023,E731
            jin = (take(params), x0[r], U0[r], take(d0), r0[r])
            d = take(d0)
            nin = (
                params_tuple(take(params)),
                _np(x0[r]),
                _np(U0[r]),
                _np(d.lam),
                _np(d.mu),
                _np(d.lam_t),
                _np(d.mu_t),
                _np(d.lam_eq),
                _np(d.mu_eq),
                float(r0[r]),
                cfg.max_iter,
                ncfg,
            )
            rows.append((jin, nin))

    def run_jax():
        return [jax.block_until_ready(jsolve(*j, cfg.max_iter)) for j, _ in rows]

    def run_vmap():
        return [jax.block_until_ready(vsolve(*b, cfg.max_iter)) for b in batches]

    def run_numba():
        return [solve(*n) for _, n in rows]

    t = time.perf_counter()
    run_numba()  # compile (cached on disk after the first run)
    run_jax()
    run_vmap()
    log(f"compiled / warmed in {time.perf_counter() - t:.1f} s")
    times = {"jax_rows": [], "jax_vmap": [], "numba": []}
    for _ in range(args.repeats):  # interleaved, best of
        for name, fn in (("jax_rows", run_jax), ("jax_vmap", run_vmap), ("numba", run_numba)):
            t = time.perf_counter()
            out = fn()
            times[name].append(time.perf_counter() - t)
            if name == "jax_rows":
                jout = out
            elif name == "numba":
                nout = out
    it_j = np.array([int(s.iterations) for s in jout])
    it_n = np.array([o[3] for o in nout])
    dU = np.array([np.max(np.abs(np.asarray(s.U) - o[1])) for s, o in zip(jout, nout, strict=True)])
    dX = np.array([np.max(np.abs(np.asarray(s.X) - o[0])) for s, o in zip(jout, nout, strict=True)])
    same = it_j == it_n
    best = {k: min(v) for k, v in times.items()}
    out = {
        "cases": args.cases,
        "options": options,
        "solves": len(rows),
        "steps": len(batches),
        "seconds_best_of": args.repeats,
        "jax_rows_s": round(best["jax_rows"], 4),
        "jax_vmap_s": round(best["jax_vmap"], 4),
        "numba_s": round(best["numba"], 4),
        "speedup_vs_jax_rows": round(best["jax_rows"] / best["numba"], 2),
        "speedup_vs_jax_vmap": round(best["jax_vmap"] / best["numba"], 2),
        "ms_per_step": {k: round(1e3 * v / len(batches), 3) for k, v in best.items()},
        "iterations_jax": int(it_j.sum()),
        "iterations_numba": int(it_n.sum()),
        "same_iterations_frac": round(float(same.mean()), 4),
        "max_abs_dX_same_iterations_m": float(dX[same].max()) if same.any() else None,
        "median_abs_dX_m": float(np.median(dX)),
        "max_abs_dU": float(dU.max()),
        "trials_per_iteration": round(sum(o[12] for o in nout) / max(it_n.sum(), 1), 3),
        "us_per_iteration_numba": round(1e6 * best["numba"] / max(it_n.sum(), 1), 2),
        "us_per_iteration_jax_rows": round(1e6 * best["jax_rows"] / max(it_j.sum(), 1), 2),
        "jax": jax.__version__,
        "numba": nb.__version__,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
