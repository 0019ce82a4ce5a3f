"""Constrained iLQR in JAX: augmented Lagrangian around a regularised iLQR, one jitted loop.

The problem is

    min_U  sum_{k<T} l(x_k, u_k, k) + l_T(x_T)
    s.t.   x_{k+1} = f(x_k, u_k),  c(x_k, u_k, k) <= 0,  c_T(x_T) <= 0,  h_T(x_T) = 0

with user functions of a parameter pytree ``params`` (any pytree; it is traced, so problems of
equal shape share one compiled solver and can be ``vmap``-ed). Derivatives come from
``jax`` autodiff, so user-defined cost terms need no hand-written derivatives.

Method (see google/trajax and ALTRO for the same structure):

* The inner problem minimises the augmented Lagrangian (PHR form for inequalities) with iLQR:
  exact Hessians of the stage merit, Gauss-Newton dynamics, Cholesky of ``Q_uu + rho I`` with an
  adaptive regulariser ``rho`` (raised on a failed factorisation or a failed line search,
  lowered after a successful step).
* The line search tries the step sizes ``1, 1/2, 1/4, ...`` in one batched forward pass and
  takes the largest that satisfies the Armijo condition; a NaN or inf merit counts as failure.
* When the inner iLQR stalls (relative decrease below ``rel_tol``) the multipliers are updated
  and penalties raised where a constraint is still violated, until every constraint holds to
  ``constraint_tol`` or ``max_outer`` updates are spent.
* Everything, outer and inner, runs in one ``lax.while_loop`` capped at ``max_iter`` iLQR
  iterations, so a receding-horizon caller can bound the work per step.

Shapes: ``x0 (n,)``, ``U (T, m)``, ``X (T+1, n)``; stage constraints ``(T, nc)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

PyTree = Any
Dynamics = Callable[[jax.Array, jax.Array, PyTree], jax.Array]
StageFn = Callable[[jax.Array, jax.Array, jax.Array, PyTree], jax.Array]
TerminalFn = Callable[[jax.Array, PyTree], jax.Array]


@dataclass(frozen=True)
class SolverConfig:
    """Solver settings (hashable: it is a static argument of the compiled solver).

    Attributes:
        max_iter: cap on iLQR iterations in one solve, over all multiplier updates.
        rel_tol: inner stop when the merit decreases by less than ``rel_tol * |merit|``.
        abs_tol: inner stop when the predicted decrease is below this (absolute) value.
        constraint_tol: a solve has converged when no constraint is violated by more.
        max_outer: cap on augmented-Lagrangian multiplier updates.
        penalty_init: initial penalty ``mu`` of the inequality constraints.
        penalty_init_eq: initial penalty ``mu`` of the terminal equality constraints.
        penalty_scale: factor by which ``mu`` grows where a constraint stays violated.
        penalty_max: upper bound on ``mu`` of the inequality constraints.
        penalty_max_eq: upper bound on ``mu`` of the terminal equality constraints. A bound
            below ``penalty_max`` lets the inequalities (safety) win when the terminal equality
            cannot be met within the horizon.
        lam_max, lam_max_eq: bounds on the multipliers' magnitudes (the safeguard of a
            safeguarded augmented Lagrangian, Birgin & Martinez 2014): with an infeasible
            equality, e.g. a goal out of reach within the horizon, the multipliers stay bounded
            and the method settles on the least-violating plan.
        reg_init, reg_min, reg_max, reg_scale: the ``Q_uu`` regulariser schedule.
        n_alphas: number of line-search step sizes ``2^-j``.
        armijo: sufficient-decrease fraction of the predicted decrease.
    """

    max_iter: int = 200
    rel_tol: float = 1e-6
    abs_tol: float = 1e-9
    constraint_tol: float = 1e-4
    max_outer: int = 12
    penalty_init: float = 1.0
    penalty_init_eq: float = 1.0
    penalty_scale: float = 10.0
    penalty_max: float = 1e7
    penalty_max_eq: float = 1e2
    lam_max: float = 1e8
    lam_max_eq: float = 1e3
    reg_init: float = 1e-6
    reg_min: float = 1e-8
    reg_max: float = 1e8
    reg_scale: float = 10.0
    n_alphas: int = 10
    armijo: float = 1e-4


class Duals(NamedTuple):
    """Multipliers ``lam`` and penalties ``mu``: stage ``(T, nc)``, terminal ``(nct,)``,
    terminal equality ``(neq,)``."""

    lam: jax.Array
    mu: jax.Array
    lam_t: jax.Array
    mu_t: jax.Array
    lam_eq: jax.Array
    mu_eq: jax.Array


class Solution(NamedTuple):
    """Result of :func:`solve`.

    Attributes:
        X: states ``(T+1, n)``; U: controls ``(T, m)``.
        cost: objective without constraint terms.
        converged: inner iLQR converged and every constraint holds to ``constraint_tol``.
        iterations: iLQR iterations used.
        outer: multiplier updates used.
        max_violation: largest constraint violation (inequality excess or ``|h|``).
        duals: multipliers and penalties, for a warm start.
        reg: final regulariser, for a warm start.
        failed: the regulariser hit ``reg_max`` (no descent direction could be found).
    """

    X: jax.Array
    U: jax.Array
    cost: jax.Array
    converged: jax.Array
    iterations: jax.Array
    outer: jax.Array
    max_violation: jax.Array
    duals: Duals
    reg: jax.Array
    failed: jax.Array


@dataclass(frozen=True)
class Problem:
    """An optimal control problem as functions of ``params``.

    Attributes:
        dynamics: ``f(x, u, params) -> x_next``.
        stage_cost: ``l(x, u, k, params) -> scalar`` for ``k = 0..T-1``.
        terminal_cost: ``l_T(x, params) -> scalar``.
        stage_ineq: ``c(x, u, k, params) -> (nc,)`` with ``c <= 0`` (optional).
        terminal_ineq: ``c_T(x, params) -> (nct,)`` (optional).
        terminal_eq: ``h_T(x, params) -> (neq,)`` with ``h = 0`` (optional).
        control_bounds: ``params -> (u_lo (m,), u_hi (m,))`` box on every control (optional).
            Boxes are kept exactly: the forward pass projects onto them and the backward pass
            solves for the free controls only (the clamped set of Tassa et al. 2014).
    """

    dynamics: Dynamics
    stage_cost: StageFn
    terminal_cost: TerminalFn
    stage_ineq: StageFn | None = None
    terminal_ineq: TerminalFn | None = None
    terminal_eq: TerminalFn | None = None
    control_bounds: Callable[[PyTree], tuple[jax.Array, jax.Array]] | None = None


def _mm(a: jax.Array, b: jax.Array) -> jax.Array:
    """Small matrix product as a broadcast multiply-and-sum.

    XLA on CPU fuses this into one loop, whereas a ``dot`` on tiny matrices pays a kernel call
    each time; inside the backward pass that was 5x slower.
    """
    if b.ndim == 1:
        return jnp.sum(a * b[None, :], axis=1)
    return jnp.sum(a[:, :, None] * b[None, :, :], axis=1)


def _phr(c: jax.Array, lam: jax.Array, mu: jax.Array) -> jax.Array:
    """Powell-Hestenes-Rockafellar term for ``c <= 0``: smooth, exact at the optimum."""
    return jnp.sum((jnp.maximum(0.0, lam + mu * c) ** 2 - lam**2) / (2.0 * mu))


def _eq_term(h: jax.Array, lam: jax.Array, mu: jax.Array) -> jax.Array:
    return jnp.sum(lam * h + 0.5 * mu * h * h)


class _Fns(NamedTuple):
    stage_ineq: StageFn
    terminal_ineq: TerminalFn
    terminal_eq: TerminalFn
    control_bounds: Callable[[PyTree], tuple[jax.Array, jax.Array]] | None


def _complete(problem: Problem) -> _Fns:
    def none_stage(x, u, k, p):
        return jnp.zeros((0,), x.dtype)

    def none_term(x, p):
        return jnp.zeros((0,), x.dtype)

    return _Fns(
        problem.stage_ineq or none_stage,
        problem.terminal_ineq or none_term,
        problem.terminal_eq or none_term,
        problem.control_bounds,
    )


def rollout(problem: Problem, params: PyTree, x0: jax.Array, U: jax.Array) -> jax.Array:
    """States ``(T+1, n)`` from ``x0`` under ``U (T, m)``."""

    def step(x, u):
        xn = problem.dynamics(x, u, params)
        return xn, xn

    _, xs = jax.lax.scan(step, x0, U)
    return jnp.concatenate([x0[None], xs], axis=0)


def objective(problem: Problem, params: PyTree, X: jax.Array, U: jax.Array) -> jax.Array:
    """Objective ``sum_k l(x_k, u_k, k) + l_T(x_T)`` of a trajectory (no constraint terms)."""
    ks = jnp.arange(U.shape[0])
    stage = jax.vmap(problem.stage_cost, in_axes=(0, 0, 0, None))(X[:-1], U, ks, params)
    return jnp.sum(stage) + problem.terminal_cost(X[-1], params)


def constraint_values(problem: Problem, params: PyTree, X: jax.Array, U: jax.Array):
    """``(stage (T, nc), terminal (nct,), equality (neq,))`` constraint values."""
    fns = _complete(problem)
    ks = jnp.arange(U.shape[0])
    c = jax.vmap(fns.stage_ineq, in_axes=(0, 0, 0, None))(X[:-1], U, ks, params)
    return c, fns.terminal_ineq(X[-1], params), fns.terminal_eq(X[-1], params)


def max_violation(problem: Problem, params: PyTree, X: jax.Array, U: jax.Array) -> jax.Array:
    """Largest constraint violation of a trajectory (0 when feasible)."""
    c, ct, h = constraint_values(problem, params, X, U)
    parts = [jnp.zeros(())]
    for v in (c.reshape(-1), ct):
        if v.size:
            parts.append(jnp.max(jnp.maximum(v, 0.0)))
    if h.size:
        parts.append(jnp.max(jnp.abs(h)))
    return jnp.max(jnp.stack(parts))


def init_duals(
    problem: Problem, params: PyTree, X: jax.Array, U: jax.Array, config: SolverConfig | None = None
) -> Duals:
    """Zero multipliers; initial penalties ``config.penalty_init`` (inequalities) and
    ``config.penalty_init_eq`` (terminal equalities), shaped for this problem."""
    config = config or SolverConfig()
    c, ct, h = constraint_values(problem, params, X, U)
    z = jnp.zeros_like
    return Duals(
        z(c),
        jnp.full_like(c, config.penalty_init),
        z(ct),
        jnp.full_like(ct, config.penalty_init),
        z(h),
        jnp.full_like(h, config.penalty_init_eq),
    )


def shift_warm_start(sol: Solution) -> tuple[jax.Array, Duals]:
    """Previous solution shifted one step for the next receding-horizon solve.

    The last control is repeated; stage multipliers shift with their time steps.
    """
    U = jnp.concatenate([sol.U[1:], sol.U[-1:]], axis=0)
    d = sol.duals
    lam = jnp.concatenate([d.lam[1:], d.lam[-1:]], axis=0)
    mu = jnp.concatenate([d.mu[1:], d.mu[-1:]], axis=0)
    return U, d._replace(lam=lam, mu=mu)


class _Derivs(NamedTuple):
    lx: jax.Array
    lu: jax.Array
    lxx: jax.Array
    luu: jax.Array
    lux: jax.Array
    A: jax.Array
    B: jax.Array
    vx: jax.Array
    vxx: jax.Array


class _State(NamedTuple):
    X: jax.Array
    U: jax.Array
    duals: Duals
    merit: jax.Array
    derivs: _Derivs
    stale: jax.Array  # merit and derivs must be recomputed (new point or new multipliers)
    reg: jax.Array
    it: jax.Array
    outer: jax.Array
    done: jax.Array
    converged: jax.Array
    failed: jax.Array
    violation: jax.Array


def _make_merit_fns(problem: Problem):
    fns = _complete(problem)

    def stage_merit(x, u, k, lam, mu, params):
        return problem.stage_cost(x, u, k, params) + _phr(fns.stage_ineq(x, u, k, params), lam, mu)

    def terminal_merit(x, duals, params):
        return (
            problem.terminal_cost(x, params)
            + _phr(fns.terminal_ineq(x, params), duals.lam_t, duals.mu_t)
            + _eq_term(fns.terminal_eq(x, params), duals.lam_eq, duals.mu_eq)
        )

    def merit(X, U, duals, params):
        ks = jnp.arange(U.shape[0])
        s = jax.vmap(stage_merit, in_axes=(0, 0, 0, 0, 0, None))(
            X[:-1], U, ks, duals.lam, duals.mu, params
        )
        return jnp.sum(s) + terminal_merit(X[-1], duals, params)

    return fns, stage_merit, terminal_merit, merit


def make_solver(problem: Problem, config: SolverConfig = SolverConfig()):
    """Compile-ready solver ``solve(params, x0, U0, duals0=None, reg0=None, max_iter=None)``.

    Returns a :class:`Solution`. The function is jitted; ``max_iter`` (default
    ``config.max_iter``) is a traced argument, so budgets can change without recompiling.
    Wrap it in ``jax.vmap`` to solve a batch of problems of equal shape.
    """
    fns, stage_merit, terminal_merit, merit = _make_merit_fns(problem)
    cfg = config
    alphas = 0.5 ** jnp.arange(cfg.n_alphas, dtype=jnp.float64)

    def derivatives(X, U, duals, params) -> _Derivs:
        """Quadratic model of the merit along ``(X, U)``.

        Cost terms: exact gradient and Hessian (autodiff). Constraint terms: exact gradient
        and the Gauss-Newton Hessian ``J^T diag(mu on the active set) J``, which drops the
        constraints' own curvature: for concave constraints such as ``r_i + r_j - d <= 0``
        that curvature is negative and, multiplied by a large multiplier, wrecks the model.
        """
        n = X.shape[1]
        ks = jnp.arange(U.shape[0])

        def cost_z(z, k):
            return problem.stage_cost(z[:n], z[n:], k, params)

        def ineq_z(z, k):
            return fns.stage_ineq(z[:n], z[n:], k, params)

        Z = jnp.concatenate([X[:-1], U], axis=1)
        g = jax.vmap(jax.grad(cost_z))(Z, ks)
        H = jax.vmap(jax.hessian(cost_z))(Z, ks)
        c = jax.vmap(ineq_z)(Z, ks)
        if c.shape[1]:
            J = jax.vmap(jax.jacfwd(ineq_z))(Z, ks)  # (T, nc, n+m)
            force = jnp.maximum(0.0, duals.lam + duals.mu * c)
            w = jnp.where(force > 0, duals.mu, 0.0)
            g = g + jnp.einsum("tcz,tc->tz", J, force)
            H = H + jnp.einsum("tcz,tc,tcy->tzy", J, w, J)
        A = jax.vmap(jax.jacfwd(problem.dynamics, 0), in_axes=(0, 0, None))(X[:-1], U, params)
        B = jax.vmap(jax.jacfwd(problem.dynamics, 1), in_axes=(0, 0, None))(X[:-1], U, params)

        xT = X[-1]
        vx = jax.grad(problem.terminal_cost)(xT, params)
        vxx = jax.hessian(problem.terminal_cost)(xT, params)
        ct = fns.terminal_ineq(xT, params)
        if ct.shape[0]:
            Jt = jax.jacfwd(fns.terminal_ineq)(xT, params)
            force = jnp.maximum(0.0, duals.lam_t + duals.mu_t * ct)
            w = jnp.where(force > 0, duals.mu_t, 0.0)
            vx = vx + Jt.T @ force
            vxx = vxx + (Jt.T * w) @ Jt
        h = fns.terminal_eq(xT, params)
        if h.shape[0]:
            Jh = jax.jacfwd(fns.terminal_eq)(xT, params)
            vx = vx + Jh.T @ (duals.lam_eq + duals.mu_eq * h)
            vxx = vxx + (Jh.T * duals.mu_eq) @ Jh
        return _Derivs(
            g[:, :n],
            g[:, n:],
            H[:, :n, :n],
            H[:, n:, n:],
            H[:, n:, :n],
            A,
            B,
            vx,
            0.5 * (vxx + vxx.T),
        )

    def backward(d: _Derivs, reg, U, params):
        m = d.lu.shape[1]
        eye = jnp.eye(m)
        if fns.control_bounds is None:
            at_lo = at_hi = jnp.zeros(U.shape, bool)
        else:
            lo, hi = fns.control_bounds(params)
            tol = 1e-9 * (1.0 + jnp.abs(hi - lo))
            at_lo, at_hi = lo + tol >= U, hi - tol <= U

        def step(carry, inp):
            vx, vxx, dv1, dv2, ok = carry
            lx, lu, lxx, luu, lux, A, B, lo_k, hi_k = inp
            At, Bt = A.T, B.T
            qx = lx + _mm(At, vx)
            qu = lu + _mm(Bt, vx)
            vxxA = _mm(vxx, A)
            qxx = lxx + _mm(At, vxxA)
            quu = luu + _mm(Bt, _mm(vxx, B))
            qux = lux + _mm(Bt, vxxA)
            quu = 0.5 * (quu + quu.T)
            # controls on a bound that the gradient pushes outward stay there: solve for the rest
            clamped = (lo_k & (qu > 0)) | (hi_k & (qu < 0))
            free = ~clamped
            both = free[:, None] & free[None, :]
            quu_f = jnp.where(both, quu + reg * eye, eye)
            L = jnp.linalg.cholesky(quu_f)
            rhs = jnp.where(free[:, None], jnp.concatenate([qu[:, None], qux], 1), 0.0)
            sol = jax.scipy.linalg.cho_solve((L, True), rhs)
            kff = -sol[:, 0]
            K = -sol[:, 1:]
            Kt = K.T
            KtQuu = _mm(Kt, quu)
            vx_n = qx + _mm(KtQuu, kff) + _mm(Kt, qu) + _mm(qux.T, kff)
            vxx_n = qxx + _mm(KtQuu, K) + _mm(Kt, qux) + _mm(qux.T, K)
            vxx_n = 0.5 * (vxx_n + vxx_n.T)
            ok = ok & jnp.all(jnp.isfinite(L))
            dv1 = dv1 + jnp.sum(kff * qu)
            dv2 = dv2 + 0.5 * jnp.sum(kff * _mm(quu, kff))
            return (vx_n, vxx_n, dv1, dv2, ok), (kff, K)

        init = (d.vx, d.vxx, jnp.zeros(()), jnp.zeros(()), jnp.array(True))
        (_, _, dv1, dv2, ok), (kff, K) = jax.lax.scan(
            step, init, (d.lx, d.lu, d.lxx, d.luu, d.lux, d.A, d.B, at_lo, at_hi), reverse=True
        )
        return kff, K, dv1, dv2, ok

    def project(U, params):
        if fns.control_bounds is None:
            return U
        lo, hi = fns.control_bounds(params)
        return jnp.clip(U, lo, hi)

    def forward(X, U, kff, K, alpha, params):
        lo_hi = None if fns.control_bounds is None else fns.control_bounds(params)

        def step(x, inp):
            xb, ub, kk, KK = inp
            u = ub + alpha * kk + _mm(KK, x - xb)
            if lo_hi is not None:
                u = jnp.clip(u, lo_hi[0], lo_hi[1])
            xn = problem.dynamics(x, u, params)
            return xn, (xn, u)

        _, (xs, us) = jax.lax.scan(step, X[0], (X[:-1], U, kff, K))
        return jnp.concatenate([X[:1], xs], axis=0), us

    def violation_of(c, ct, h):
        parts = [jnp.zeros((), c.dtype)]
        for v in (c.reshape(-1), ct):
            if v.size:
                parts.append(jnp.max(jnp.maximum(v, 0.0)))
        if h.size:
            parts.append(jnp.max(jnp.abs(h)))
        return jnp.max(jnp.stack(parts))

    def update_duals(cvals, duals: Duals) -> Duals:
        c, ct, h = cvals

        def ineq(lam, mu, c):
            lam_n = jnp.clip(lam + mu * c, 0.0, cfg.lam_max)
            grow = jnp.minimum(mu * cfg.penalty_scale, cfg.penalty_max)
            return lam_n, jnp.where(c > cfg.constraint_tol, grow, mu)

        lam, mu = ineq(duals.lam, duals.mu, c)
        lam_t, mu_t = ineq(duals.lam_t, duals.mu_t, ct)
        lam_eq = jnp.clip(duals.lam_eq + duals.mu_eq * h, -cfg.lam_max_eq, cfg.lam_max_eq)
        grow_eq = jnp.minimum(duals.mu_eq * cfg.penalty_scale, cfg.penalty_max_eq)
        mu_eq = jnp.where(jnp.abs(h) > cfg.constraint_tol, grow_eq, duals.mu_eq)
        return Duals(lam, mu, lam_t, mu_t, lam_eq, mu_eq)

    def body(s: _State, params: PyTree, max_iter: jax.Array) -> _State:
        # One place computes the model, so it appears once in the compiled loop.
        merit0, derivs = jax.lax.cond(
            s.stale,
            lambda: (merit(s.X, s.U, s.duals, params), derivatives(s.X, s.U, s.duals, params)),
            lambda: (s.merit, s.derivs))
        kff, K, dv1, dv2, ok = backward(derivs, s.reg, s.U, params)

        def ls_cond(c):
            j, accepted = c[0], c[1]
            return ok & (~accepted) & (j < cfg.n_alphas)

        def ls_body(c):
            j = c[0]
            a = alphas[j]
            Xn, Un = forward(s.X, s.U, kff, K, a, params)
            mn = merit(Xn, Un, s.duals, params)
            expected = -(a * dv1 + a * a * dv2)  # predicted decrease, >= 0 for a descent step
            good = jnp.isfinite(mn) & (merit0 - mn >= cfg.armijo * expected) & (mn <= merit0)
            return j + 1, good, Xn, Un, mn

        init = (jnp.zeros((), jnp.int32), jnp.array(False), s.X, s.U, merit0)
        _, accepted, Xc, Uc, mc = jax.lax.while_loop(ls_cond, ls_body, init)
        Xn = jnp.where(accepted, Xc, s.X)
        Un = jnp.where(accepted, Uc, s.U)
        mn = jnp.where(accepted, mc, merit0)
        decrease = merit0 - mn
        tiny_model = ok & (-(dv1 + dv2) <= cfg.abs_tol)
        small_step = accepted & (decrease <= cfg.rel_tol * (jnp.abs(merit0) + 1e-12))
        reg_up = jnp.minimum(s.reg * cfg.reg_scale, cfg.reg_max * 10)
        reg = jnp.where(accepted, jnp.maximum(s.reg / cfg.reg_scale, cfg.reg_min), reg_up)
        stuck = (~accepted) & (reg > cfg.reg_max)
        inner_done = small_step | tiny_model | stuck
        it = s.it + 1
        last = it >= max_iter
        shapes = jax.eval_shape(lambda: constraint_values(problem, params, Xn, Un))
        cvals = jax.lax.cond(inner_done | last,
                             lambda: constraint_values(problem, params, Xn, Un),
                             lambda: jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), shapes))
        viol = jnp.where(inner_done | last, violation_of(*cvals), jnp.inf)
        feasible = viol <= cfg.constraint_tol
        done = (inner_done & (feasible | (s.outer >= cfg.max_outer))) | last
        converged = inner_done & feasible & ~stuck
        do_update = inner_done & ~done
        duals = jax.lax.cond(do_update, lambda: update_duals(cvals, s.duals), lambda: s.duals)
        reg = jnp.where(do_update, jnp.maximum(reg, cfg.reg_init), reg)
        reg = jnp.where(stuck & do_update, cfg.reg_init, reg)
        return _State(Xn, Un, duals, mn, derivs, accepted | do_update, reg, it,
                      s.outer + do_update.astype(jnp.int32), done, converged, stuck & done, viol)

    def solve(params: PyTree, x0: jax.Array, U0: jax.Array, duals0: Duals | None = None,
              reg0: jax.Array | None = None, max_iter: jax.Array | int | None = None
              ) -> Solution:
        U0 = project(U0, params)
        X = rollout(problem, params, x0, U0)
        duals = init_duals(problem, params, X, U0, cfg) if duals0 is None else duals0
        reg = jnp.asarray(cfg.reg_init if reg0 is None else reg0, dtype=X.dtype)
        zero_derivs = jax.tree.map(
            lambda a: jnp.zeros(a.shape, a.dtype),
            jax.eval_shape(lambda: derivatives(X, U0, duals, params)))
        f = jnp.array(False)
        s0 = _State(X, U0, duals, jnp.zeros((), X.dtype), zero_derivs, jnp.array(True), reg,
                    jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32), f, f, f,
                    jnp.asarray(jnp.inf, X.dtype))
        cap = jnp.asarray(cfg.max_iter if max_iter is None else max_iter, jnp.int32)
        s = jax.lax.while_loop(lambda s: ~s.done, lambda s: body(s, params, cap), s0)
        return Solution(
            X=s.X, U=s.U, cost=objective(problem, params, s.X, s.U), converged=s.converged,
            iterations=s.it, outer=s.outer, max_violation=s.violation,
            duals=s.duals, reg=s.reg, failed=s.failed)

    return jax.jit(solve)
