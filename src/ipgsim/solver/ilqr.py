"""Constrained iLQR in JAX: augmented Lagrangian around a regularised iLQR, one jitted loop.

The problem is

    min_U  sum_{k<T} l(x_k, u_k, k) + l_T(x_T)
    s.t.   x_{k+1} = f(x_k, u_k),  c(x_k, u_k, k) <= 0,  c_T(x_T) <= 0,  h_T(x_T) = 0

with user functions of a parameter pytree ``params`` (any pytree; it is traced, so problems of
equal shape share one compiled solver and can be ``vmap``-ed). Derivatives come from
``jax`` autodiff, so user-defined cost terms need no hand-written derivatives; a problem may
give closed forms instead (``Problem.stage_derivatives``), as the potential game does.

Method (see google/trajax and ALTRO for the same structure):

* The inner problem minimises the augmented Lagrangian (PHR form for inequalities) with iLQR:
  exact Hessians of the stage merit, Gauss-Newton dynamics, Cholesky of ``Q_uu + rho I`` with an
  adaptive regulariser ``rho`` (raised on a failed factorisation or a failed line search,
  lowered after a successful step).
* The line search tries the step sizes ``1, 1/2, 1/4, ...`` one forward pass after another
  and takes the first (largest) that satisfies the Armijo condition; a NaN or inf merit counts
  as failure. (Not all in one vmapped pass: most searches accept the first step.)
* When the inner iLQR stalls (relative decrease below ``rel_tol``) the multipliers are updated
  and penalties raised where a constraint is still violated, until every constraint holds to
  ``constraint_tol`` or ``max_outer`` updates are spent.
* Everything, outer and inner, runs in one ``lax.while_loop`` capped at ``max_iter`` iLQR
  iterations, so a receding-horizon caller can bound the work per step.

Shapes: ``x0 (n,)``, ``U (T, m)``, ``X (T+1, n)``; stage constraints ``(T, nc)``.
"""

from __future__ import annotations

import functools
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
        max_outer_eq: cap on the updates made while the inequalities hold and only the
            terminal equality is violated (``None``: ``max_outer``). A receding-horizon caller
            whose goal is usually out of reach sets it low: the equality cannot be met, so
            updates for it only spend the budget, while the safety inequalities keep
            ``max_outer``.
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
    max_outer_eq: int | None = None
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
        stage_derivatives: optional closed form of what the solver otherwise takes by
            autodiff, ``(x, u, k, params) -> (g (n+m,), H (n+m, n+m), c (nc,), Jc^T (n+m,
            nc), [A B]^T (n+m, n))``: gradient and Hessian of the stage cost in ``z = (x,
            u)``, the stage constraints and their Jacobian, the dynamics Jacobian. Where the
            constraints depend on the state only, ``Jc^T`` may be ``(n, nc)``. A problem
            derived from another with ``dataclasses.replace`` keeps these: set them to
            ``None`` when replacing a cost or constraint function, so that autodiff follows
            the new one.
        terminal_derivatives: likewise ``(x, params) -> (g (n,), H (n, n), c_T, Jc_T^T (n,
            nct), h_T, Jh_T^T (n, neq))``. Both or neither.
    """

    dynamics: Dynamics
    stage_cost: StageFn
    terminal_cost: TerminalFn
    stage_ineq: StageFn | None = None
    terminal_ineq: TerminalFn | None = None
    terminal_eq: TerminalFn | None = None
    control_bounds: Callable[[PyTree], tuple[jax.Array, jax.Array]] | None = None
    stage_derivatives: Callable[..., tuple] | None = None
    terminal_derivatives: Callable[..., tuple] | None = None


# Largest broadcast intermediate (elements) for which a small matrix product is written as a
# multiply-and-sum rather than a ``dot``: XLA on CPU fuses the former into one loop, whereas a
# ``dot`` on tiny matrices pays a kernel call; for larger matrices the broadcast intermediate
# costs more than the call (docs/performance.md, "Moved from the docstrings").
_MM_MAX = 4096


def _mm(a: jax.Array, b: jax.Array) -> jax.Array:
    """Small matrix product ``a @ b`` (``b`` a matrix or a vector), picked by size: a broadcast
    multiply-and-sum for tiny operands, a ``dot`` otherwise."""
    size = a.shape[0] * a.shape[1] * (1 if b.ndim == 1 else b.shape[1])
    if size > _MM_MAX:
        return jnp.dot(a, b)
    if b.ndim == 1:
        return jnp.sum(a * b[None, :], axis=1)
    return jnp.sum(a[:, :, None] * b[None, :, :], axis=1)


def _gram(Jt: jax.Array, w: jax.Array) -> jax.Array:
    """``Jt diag(w) Jt^T`` for ``Jt (..., p, c)``, ``w (..., c)``.

    A ``dot`` at every size: XLA on CPU hands a broadcast multiply-and-sum of this shape
    (outside a loop) to a library reduction slower than the ``dot`` (docs/performance.md,
    "Moved from the docstrings").
    """
    return jnp.einsum("...zc,...yc->...zy", Jt * w[..., None, :], Jt)


def _jacobians_t(f: Callable, z: jax.Array):
    """``(f(z), Jacobians of f at z)``, the Jacobians tangent-major: ``(len(z), *out.shape)``
    for each output leaf, i.e. transposed. (What ``jax.jacfwd`` computes, without moving the
    tangent axis last: the backward pass consumes the transposes.)"""
    basis = jnp.eye(z.shape[0], dtype=z.dtype)
    return jax.vmap(lambda v: jax.jvp(f, (z,), (v,)), out_axes=(None, 0))(basis)


def _spd_solve(A: jax.Array, rhs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Solve ``A X = rhs`` for a small symmetric ``A``; ``ok`` is false unless ``A`` is
    positive definite (and the result finite).

    Gauss-Jordan elimination without pivoting, unrolled over the columns: each step is one
    fused elementwise update of ``[A | rhs]``, far cheaper inside a ``scan`` than LAPACK calls
    on tiny matrices. Its pivots are those of ``A = L D L^T``, so they are all positive exactly
    when ``A`` is positive definite (where a Cholesky factorisation exists).
    """
    m = A.shape[0]
    M = jnp.concatenate([A, rhs], axis=1)
    eye = jnp.eye(m, dtype=A.dtype)
    ok = jnp.array(True)
    for j in range(m):
        p = M[j, j]
        ok = ok & (p > 0.0)
        row = M[j] / p
        # rows i != j: M_i - M_ij row; row j: M_j - (M_jj - 1) row = row
        M = M - (M[:, j] - eye[:, j])[:, None] * row[None, :]
    X = M[:, m:]
    return X, ok & jnp.all(jnp.isfinite(X))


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


def merit(problem: Problem, params: PyTree, X: jax.Array, U: jax.Array, duals: Duals) -> jax.Array:
    """The augmented-Lagrangian merit the solver minimises, of a trajectory under given
    multipliers and penalties: the objective, the PHR term of each inequality and the
    augmented term of each terminal equality."""
    c, ct, h = constraint_values(problem, params, X, U)
    return (
        objective(problem, params, X, U)
        + _phr(c, duals.lam, duals.mu)
        + _phr(ct, duals.lam_t, duals.mu_t)
        + _eq_term(h, duals.lam_eq, duals.mu_eq)
    )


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
    return _duals_like(constraint_values(problem, params, X, U), config or SolverConfig())


def shift_warm_start(sol: Solution) -> tuple[jax.Array, Duals]:
    """Previous solution shifted one step for the next receding-horizon solve.

    The last control is repeated; stage multipliers shift with their time steps.
    """
    return shift(sol.U, sol.duals)


def shift(U: jax.Array, duals: Duals) -> tuple[jax.Array, Duals]:
    """Controls ``(T, m)`` and stage multipliers and penalties ``(T, nc)`` one step on (the
    last repeated); the terminal ones stay. See :func:`shift_warm_start`."""

    def on(a):
        return jnp.concatenate([a[1:], a[-1:]], axis=0)

    return on(U), duals._replace(lam=on(duals.lam), mu=on(duals.mu))


class _Model(NamedTuple):
    """Quadratic model of the merit along a trajectory, ``z = (x, u)`` stacked."""

    gz: jax.Array  # (T, n+m) stage gradients
    Hz: jax.Array  # (T, n+m, n+m) stage Hessians
    Ft: jax.Array  # (T, n+m, n) transposed dynamics Jacobians [A B]^T
    vx: jax.Array  # (n,) terminal gradient
    vxx: jax.Array  # (n, n) terminal Hessian


class _Point(NamedTuple):
    """A trajectory with its objective, constraint values ``(c, ct, h)`` and merit."""

    X: jax.Array
    U: jax.Array
    cost: jax.Array
    cvals: tuple[jax.Array, jax.Array, jax.Array]
    merit: jax.Array


class _State(NamedTuple):
    pt: _Point
    duals: Duals
    model: _Model
    stale: jax.Array  # the model must be recomputed (new point or new multipliers)
    reg: jax.Array
    it: jax.Array
    outer: jax.Array
    done: jax.Array
    converged: jax.Array
    failed: jax.Array
    violation: jax.Array


def _ineq_violation(c: jax.Array, ct: jax.Array) -> jax.Array:
    parts = [jnp.zeros((), c.dtype)]
    for v in (c.reshape(-1), ct):
        if v.size:
            parts.append(jnp.max(jnp.maximum(v, 0.0)))
    return jnp.max(jnp.stack(parts))


def _violation(c: jax.Array, ct: jax.Array, h: jax.Array) -> jax.Array:
    v = _ineq_violation(c, ct)
    return jnp.maximum(v, jnp.max(jnp.abs(h))) if h.size else v


def _duals_like(cvals, config: SolverConfig) -> Duals:
    c, ct, h = cvals
    z = jnp.zeros_like
    return Duals(
        z(c),
        jnp.full_like(c, config.penalty_init),
        z(ct),
        jnp.full_like(ct, config.penalty_init),
        z(h),
        jnp.full_like(h, config.penalty_init_eq),
    )


def make_solver(problem: Problem, config: SolverConfig = SolverConfig()):
    """Compile-ready solver ``solve(params, x0, U0, duals0=None, reg0=None, max_iter=None)``.

    Returns a :class:`Solution`. The function is jitted; ``max_iter`` (default
    ``config.max_iter``) is a traced argument, so budgets can change without recompiling.
    Wrap it in ``jax.vmap`` to solve a batch of problems of equal shape.
    """
    fns = _complete(problem)
    cfg = config
    alphas = 0.5 ** jnp.arange(cfg.n_alphas, dtype=jnp.float64)
    max_outer_eq = cfg.max_outer if cfg.max_outer_eq is None else cfg.max_outer_eq

    def values(X, U, params):
        """Objective and constraint values ``(c, ct, h)`` of a trajectory (one pass)."""
        ks = jnp.arange(U.shape[0])

        def stage(x, u, k):
            return problem.stage_cost(x, u, k, params), fns.stage_ineq(x, u, k, params)

        l, c = jax.vmap(stage)(X[:-1], U, ks)
        xT = X[-1]
        cost = jnp.sum(l) + problem.terminal_cost(xT, params)
        return cost, (c, fns.terminal_ineq(xT, params), fns.terminal_eq(xT, params))

    def evaluate(X, U, duals, params) -> _Point:
        """Objective, constraint values and merit of a trajectory."""
        cost, cvals = values(X, U, params)
        return _Point(X, U, cost, cvals, merit_of(cost, cvals, duals))

    def merit_of(cost, cvals, duals: Duals):
        c, ct, h = cvals
        return (
            cost
            + _phr(c, duals.lam, duals.mu)
            + _phr(ct, duals.lam_t, duals.mu_t)
            + _eq_term(h, duals.lam_eq, duals.mu_eq)
        )

    def derivatives(X, U, duals, params) -> _Model:
        """Quadratic model of the merit along ``(X, U)``.

        Cost terms: exact gradient and Hessian (autodiff). Constraint terms: exact gradient
        and the Gauss-Newton Hessian ``J^T diag(mu on the active set) J``, which drops the
        constraints' own curvature: for concave constraints such as ``r_i + r_j - d <= 0``
        that curvature is negative and, multiplied by a large multiplier, wrecks the model.

        One forward-mode Jacobian per stage of ``z -> (grad l(z), c(z), f(z))`` gives the cost
        Hessian, the constraint Jacobian and the dynamics Jacobian together, transposed.
        """
        n = X.shape[1]
        ks = jnp.arange(U.shape[0])

        def stage_z(z, k):
            x, u = z[:n], z[n:]
            g = jax.grad(lambda z: problem.stage_cost(z[:n], z[n:], k, params))(z)
            return g, fns.stage_ineq(x, u, k, params), problem.dynamics(x, u, params)

        if problem.stage_derivatives is not None:
            g, H, c, Jt, Ft = jax.vmap(problem.stage_derivatives, (0, 0, 0, None))(
                X[:-1], U, ks, params
            )
        else:
            Z = jnp.concatenate([X[:-1], U], axis=1)
            # the Hessian is symmetric: its tangent-major form serves as it is
            (g, c, _), (H, Jt, Ft) = jax.vmap(
                lambda z, k: _jacobians_t(lambda z: stage_z(z, k), z)
            )(Z, ks)
        if c.shape[1]:
            force = jnp.maximum(0.0, duals.lam + duals.mu * c)
            w = jnp.where(force > 0, duals.mu, 0.0)
            # a closed form may give the Jacobian for the state only (rows of u all zero):
            # then only the state block of the Gauss-Newton term is formed
            rows = Jt.shape[1]
            g = g.at[:, :rows].add(jnp.einsum("tzc,tc->tz", Jt, force))
            H = H.at[:, :rows, :rows].add(_gram(Jt, w))

        def terminal(x):
            vx = jax.grad(problem.terminal_cost)(x, params)
            return vx, fns.terminal_ineq(x, params), fns.terminal_eq(x, params)

        if problem.terminal_derivatives is not None:
            vx, vxx, ct, Jtt, h, Jht = problem.terminal_derivatives(X[-1], params)
        else:
            (vx, ct, h), (vxx, Jtt, Jht) = _jacobians_t(terminal, X[-1])
        if ct.shape[0]:
            force = jnp.maximum(0.0, duals.lam_t + duals.mu_t * ct)
            w = jnp.where(force > 0, duals.mu_t, 0.0)
            vx = vx + Jtt @ force
            vxx = vxx + _gram(Jtt, w)
        if h.shape[0]:
            vx = vx + Jht @ (duals.lam_eq + duals.mu_eq * h)
            vxx = vxx + _gram(Jht, duals.mu_eq)
        return _Model(g, H, Ft, vx, 0.5 * (vxx + vxx.T))

    def backward(d: _Model, reg, U, params):
        n, m = d.vx.shape[0], U.shape[1]
        eye = jnp.eye(m)
        if fns.control_bounds is None:
            at_lo = at_hi = jnp.zeros(U.shape, bool)
        else:
            lo, hi = fns.control_bounds(params)
            tol = 1e-9 * (1.0 + jnp.abs(hi - lo))
            at_lo, at_hi = lo + tol >= U, hi - tol <= U

        def step(carry, inp):
            vx, vxx, dv1, dv2, ok = carry
            gz, Hz, Ft, lo_k, hi_k = inp
            qz = gz + _mm(Ft, vx)
            Qzz = Hz + _mm(_mm(Ft, vxx), Ft.T)
            Qzz = 0.5 * (Qzz + Qzz.T)
            qx, qu = qz[:n], qz[n:]
            qxx, qux, quu = Qzz[:n, :n], Qzz[n:, :n], Qzz[n:, n:]
            # controls on a bound that the gradient pushes outward stay there: solve for the rest
            clamped = (lo_k & (qu > 0)) | (hi_k & (qu < 0))
            free = ~clamped
            both = free[:, None] & free[None, :]
            quu_f = jnp.where(both, quu + reg * eye, eye)
            G = jnp.concatenate([qu[:, None], qux], 1)  # (m, 1+n)
            sol, ok_k = _spd_solve(quu_f, jnp.where(free[:, None], G, 0.0))
            S = -sol  # [k K]
            St = S.T
            SQS = _mm(St, _mm(quu, S))  # [k K]^T Quu [k K]
            SG = _mm(St, G)  # [k K]^T [qu Qux]
            vx_n = qx + SQS[1:, 0] + SG[1:, 0] + SG[0, 1:]
            vxx_n = qxx + SQS[1:, 1:] + SG[1:, 1:] + SG[1:, 1:].T
            vxx_n = 0.5 * (vxx_n + vxx_n.T)
            dv1 = dv1 + SG[0, 0]
            dv2 = dv2 + 0.5 * SQS[0, 0]
            return (vx_n, vxx_n, dv1, dv2, ok & ok_k), S

        init = (d.vx, d.vxx, jnp.zeros(()), jnp.zeros(()), jnp.array(True))
        (_, _, dv1, dv2, ok), S = jax.lax.scan(
            step, init, (d.gz, d.Hz, d.Ft, at_lo, at_hi), reverse=True
        )
        return S, dv1, dv2, ok

    def project(U, params):
        if fns.control_bounds is None:
            return U
        lo, hi = fns.control_bounds(params)
        return jnp.clip(U, lo, hi)

    def forward(X, U, S, alpha, params):
        lo_hi = None if fns.control_bounds is None else fns.control_bounds(params)

        def step(x, inp):
            xb, ub, Sk = inp
            u = ub + alpha * Sk[:, 0] + _mm(Sk[:, 1:], x - xb)
            if lo_hi is not None:
                u = jnp.clip(u, lo_hi[0], lo_hi[1])
            xn = problem.dynamics(x, u, params)
            return xn, (xn, u)

        _, (xs, us) = jax.lax.scan(step, X[0], (X[:-1], U, S))
        return jnp.concatenate([X[:1], xs], axis=0), us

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

    def select(pred, a, b):
        return jax.tree.map(lambda x, y: jnp.where(pred, x, y), a, b)

    def body(s: _State, params: PyTree, max_iter: jax.Array) -> _State:
        pt = s.pt
        # One place computes the model, so it appears once in the compiled loop. The merit of
        # the current point is known: from the line search, or re-priced after a dual update.
        model = jax.lax.cond(
            s.stale, lambda: derivatives(pt.X, pt.U, s.duals, params), lambda: s.model
        )
        S, dv1, dv2, ok = backward(model, s.reg, pt.U, params)
        merit0 = pt.merit

        def ls_cond(c):
            j, accepted = c[0], c[1]
            return ok & (~accepted) & (j < cfg.n_alphas)

        def ls_body(c):
            j = c[0]
            a = alphas[j]
            Xn, Un = forward(pt.X, pt.U, S, a, params)
            trial = evaluate(Xn, Un, s.duals, params)
            mn = trial.merit
            expected = -(a * dv1 + a * a * dv2)  # predicted decrease, >= 0 for a descent step
            good = jnp.isfinite(mn) & (merit0 - mn >= cfg.armijo * expected) & (mn <= merit0)
            return j + 1, good, trial

        init = (jnp.zeros((), jnp.int32), jnp.array(False), pt)
        _, accepted, trial = jax.lax.while_loop(ls_cond, ls_body, init)
        new = select(accepted, trial, pt)
        decrease = merit0 - new.merit
        tiny_model = ok & (-(dv1 + dv2) <= cfg.abs_tol)
        small_step = accepted & (decrease <= cfg.rel_tol * (jnp.abs(merit0) + 1e-12))
        reg_up = jnp.minimum(s.reg * cfg.reg_scale, cfg.reg_max * 10)
        reg = jnp.where(accepted, jnp.maximum(s.reg / cfg.reg_scale, cfg.reg_min), reg_up)
        stuck = (~accepted) & (reg > cfg.reg_max)
        inner_done = small_step | tiny_model | stuck
        it = s.it + 1
        last = it >= max_iter
        viol = _violation(*new.cvals)
        feasible = viol <= cfg.constraint_tol
        ineq_ok = _ineq_violation(*new.cvals[:2]) <= cfg.constraint_tol
        out_of_updates = (s.outer >= cfg.max_outer) | (ineq_ok & (s.outer >= max_outer_eq))
        done = (inner_done & (feasible | out_of_updates)) | last
        converged = inner_done & feasible & ~stuck
        do_update = inner_done & ~done
        duals = select(do_update, update_duals(new.cvals, s.duals), s.duals)
        new = new._replace(
            merit=jnp.where(do_update, merit_of(new.cost, new.cvals, duals), new.merit)
        )
        reg = jnp.where(do_update, jnp.maximum(reg, cfg.reg_init), reg)
        reg = jnp.where(stuck & do_update, cfg.reg_init, reg)
        return _State(
            new,
            duals,
            model,
            accepted | do_update,
            reg,
            it,
            s.outer + do_update.astype(jnp.int32),
            done,
            converged,
            stuck & done,
            viol,
        )

    def solve(
        params: PyTree,
        x0: jax.Array,
        U0: jax.Array,
        duals0: Duals | None = None,
        reg0: jax.Array | None = None,
        max_iter: jax.Array | int | None = None,
    ) -> Solution:
        U0 = project(U0, params)
        X = rollout(problem, params, x0, U0)
        cost, cvals = values(X, U0, params)
        duals = _duals_like(cvals, cfg) if duals0 is None else duals0
        pt = _Point(X, U0, cost, cvals, merit_of(cost, cvals, duals))
        reg = jnp.asarray(cfg.reg_init if reg0 is None else reg0, dtype=X.dtype)
        T, m = U0.shape
        n, nz = X.shape[1], X.shape[1] + m
        z = functools.partial(jnp.zeros, dtype=X.dtype)
        zero_model = _Model(z((T, nz)), z((T, nz, nz)), z((T, nz, n)), z((n,)), z((n, n)))
        f = jnp.array(False)
        s0 = _State(
            pt,
            duals,
            zero_model,
            jnp.array(True),
            reg,
            jnp.zeros((), jnp.int32),
            jnp.zeros((), jnp.int32),
            f,
            f,
            f,
            jnp.asarray(jnp.inf, X.dtype),
        )
        cap = jnp.asarray(cfg.max_iter if max_iter is None else max_iter, jnp.int32)
        s = jax.lax.while_loop(lambda s: ~s.done, lambda s: body(s, params, cap), s0)
        return Solution(
            X=s.pt.X,
            U=s.pt.U,
            cost=s.pt.cost,
            converged=s.converged,
            iterations=s.it,
            outer=s.outer,
            max_violation=s.violation,
            duals=s.duals,
            reg=s.reg,
            failed=s.failed,
        )

    return jax.jit(solve)
