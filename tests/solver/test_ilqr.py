"""The AL-iLQR solver against independent references: the finite-horizon discrete Riccati
recursion (numpy) for an unconstrained LQ problem, scipy on the condensed QP for box and state
constraints, and a NaN-returning cost for the line search."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import minimize

from ipgsim.solver.ilqr import (
    Duals,
    Problem,
    Solution,
    SolverConfig,
    constraint_values,
    init_duals,
    make_solver,
    max_violation,
    objective,
    shift_warm_start,
)

N_X, N_U, T, DT = 4, 2, 30, 0.1


def _pd(rng: np.random.Generator, k: int, shift: float) -> np.ndarray:
    M = rng.standard_normal((k, k))
    return M @ M.T + shift * np.eye(k)


@pytest.fixture(scope="module")
def lq():
    """A planar double integrator ``[px, py, vx, vy]``, ``u = [ax, ay]``, random PD weights."""
    rng = np.random.default_rng(0)
    A = np.eye(N_X)
    A[0, 2] = A[1, 3] = DT
    B = np.zeros((N_X, N_U))
    B[2, 0] = B[3, 1] = DT
    B[0, 0] = B[1, 1] = 0.5 * DT * DT
    Q = _pd(rng, N_X, 0.5)
    R = _pd(rng, N_U, 0.1)
    Qf = 5.0 * _pd(rng, N_X, 1.0)
    return dict(A=A, B=B, Q=Q, R=R, Qf=Qf)


def _lq_problem(**extra) -> Problem:
    return Problem(
        dynamics=lambda x, u, p: p["A"] @ x + p["B"] @ u,
        stage_cost=lambda x, u, k, p: x @ p["Q"] @ x + u @ p["R"] @ u,
        terminal_cost=lambda x, p: x @ p["Qf"] @ x,
        **extra,
    )


def _params(d: dict) -> dict:
    return {k: jnp.asarray(v) for k, v in d.items()}


def riccati(lq: dict, x0: np.ndarray):
    """Finite-horizon LQR for ``sum x'Qx + u'Ru + x_T' Qf x_T``: gains, controls, cost."""
    A, B, Q, R, Qf = (lq[k] for k in ("A", "B", "Q", "R", "Qf"))
    P = Qf
    gains = []
    for _ in range(T):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ K)
        gains.append(K)
    gains.reverse()
    x, U, X = x0, [], [x0]
    for K in gains:
        u = -K @ x
        x = A @ x + B @ u
        U.append(u)
        X.append(x)
    return np.array(X), np.array(U), float(x0 @ P @ x0)


def condensed(lq: dict, x0: np.ndarray):
    """The LQ problem as a QP in the stacked controls ``z (T*m,)``: ``X = Phi x0 + Gam z``,
    cost ``z'Hz + 2 f'z + c0``."""
    A, B, Q, R, Qf = (lq[k] for k in ("A", "B", "Q", "R", "Qf"))
    Phi = np.zeros(((T + 1) * N_X, N_X))
    Gam = np.zeros(((T + 1) * N_X, T * N_U))
    for k in range(T + 1):
        Phi[k * N_X : (k + 1) * N_X] = np.linalg.matrix_power(A, k)
        for j in range(k):
            Gam[k * N_X : (k + 1) * N_X, j * N_U : (j + 1) * N_U] = (
                np.linalg.matrix_power(A, k - 1 - j) @ B
            )
    Qb = np.kron(np.eye(T + 1), Q)
    Qb[-N_X:, -N_X:] = Qf
    H = Gam.T @ Qb @ Gam + np.kron(np.eye(T), R)
    f = Gam.T @ Qb @ Phi @ x0
    c0 = x0 @ Phi.T @ Qb @ Phi @ x0
    return Phi, Gam, H, f, c0


# ---------------------------------------------------------------------------------------------
# unconstrained LQ vs Riccati


def test_lq_matches_riccati(lq):
    x0 = np.array([1.0, -2.0, 0.5, 0.3])
    X_ref, U_ref, J_ref = riccati(lq, x0)
    sol = make_solver(_lq_problem())(_params(lq), jnp.asarray(x0), jnp.zeros((T, N_U)))
    np.testing.assert_allclose(np.asarray(sol.U), U_ref, rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(sol.X), X_ref, rtol=0, atol=1e-6)
    assert float(sol.cost) == pytest.approx(J_ref, rel=1e-6)
    # one exact Newton step solves an LQ problem; the next ones only confirm it
    assert int(sol.iterations) <= 3
    assert bool(sol.converged) and not bool(sol.failed)
    assert float(sol.max_violation) == 0.0


def test_lq_cost_matches_condensed_qp(lq):
    """The Riccati reference itself against the condensed QP's minimiser (sanity of both)."""
    x0 = np.array([1.0, -2.0, 0.5, 0.3])
    _, U_ref, J_ref = riccati(lq, x0)
    _, _, H, f, c0 = condensed(lq, x0)
    z = np.linalg.solve(H, -f)
    np.testing.assert_allclose(z.reshape(T, N_U), U_ref, atol=1e-9)
    assert z @ H @ z + 2 * f @ z + c0 == pytest.approx(J_ref, rel=1e-10)


# ---------------------------------------------------------------------------------------------
# input boxes and state constraints vs scipy on the condensed QP


def test_lq_with_input_box_matches_bounded_qp(lq):
    x0 = np.array([3.0, -2.0, 0.5, 1.3])
    lo, hi = np.array([-0.8, -0.5]), np.array([0.8, 0.5])
    prob = _lq_problem(control_bounds=lambda p: (p["lo"], p["hi"]))
    sol = make_solver(prob)(_params(dict(lq, lo=lo, hi=hi)), jnp.asarray(x0), jnp.zeros((T, N_U)))
    _, _, H, f, c0 = condensed(lq, x0)
    ref_x, ref_fun = _box_qp(H, f, c0, np.tile(lo, T), np.tile(hi, T))
    U = np.asarray(sol.U)
    assert np.sum(np.isclose(ref_x, np.tile(lo, T)) | np.isclose(ref_x, np.tile(hi, T))) > 5
    assert np.all(lo - 1e-12 <= U) and np.all(hi + 1e-12 >= U)  # the box is kept exactly
    np.testing.assert_allclose(U.reshape(-1), ref_x, atol=1e-6)
    assert float(sol.cost) == pytest.approx(ref_fun, rel=1e-8)
    assert bool(sol.converged)
    assert int(sol.iterations) <= 10


def _box_qp(H, f, c0, lo, hi):
    """The exact minimiser of ``z H z + 2 f z + c0`` over ``lo <= z <= hi`` (H positive
    definite) and its value: L-BFGS-B finds the active set, a linear solve on the free
    variables makes it exact (L-BFGS-B alone stops ~1e-6 short on some CPUs), and the KKT
    conditions, checked here, prove it the optimum of this convex problem."""
    ref = minimize(
        lambda z: (z @ H @ z + 2 * f @ z + c0, 2 * H @ z + 2 * f),
        np.zeros(len(f)),
        jac=True,
        method="L-BFGS-B",
        bounds=list(zip(lo, hi, strict=True)),
        options=dict(ftol=1e-16, gtol=1e-12, maxiter=5000),
    )
    at_lo, at_hi = np.isclose(ref.x, lo, atol=1e-5), np.isclose(ref.x, hi, atol=1e-5)
    z = np.where(at_lo, lo, np.where(at_hi, hi, ref.x))
    free = ~(at_lo | at_hi)
    z[free] = np.linalg.solve(H[np.ix_(free, free)], -(f[free] + H[np.ix_(free, ~free)] @ z[~free]))
    g = 2 * H @ z + 2 * f  # the gradient: zero on free variables, pushing outward at bounds
    assert np.all(lo - 1e-12 <= z) and np.all(z <= hi + 1e-12)
    assert np.abs(g[free]).max() < 1e-9 and np.all(g[at_lo] >= -1e-9) and np.all(g[at_hi] <= 1e-9)
    return z, float(z @ H @ z + 2 * f @ z + c0)


def test_lq_with_state_constraint_matches_slsqp(lq):
    """``px_k <= lim`` from stage 2 on (the first position the controls move) and at ``T``."""
    x0 = np.array([2.0, -4.0, 1.0, 0.6])
    Phi, Gam, H, f, c0 = condensed(lq, x0)
    z_free = np.linalg.solve(H, -f)
    px_free = (Phi @ x0 + Gam @ z_free).reshape(T + 1, N_X)[:, 0]
    lim = px_free.max() - 0.3  # cuts the unconstrained optimum
    rows = np.arange(2, T + 1) * N_X
    G, h0 = Gam[rows], Phi[rows] @ x0
    ref = minimize(
        lambda z: (z @ H @ z + 2 * f @ z + c0, 2 * H @ z + 2 * f),
        z_free,
        jac=True,
        method="SLSQP",
        constraints=[{"type": "ineq", "fun": lambda z: lim - (h0 + G @ z), "jac": lambda z: -G}],
        options=dict(ftol=1e-14, maxiter=500),
    )
    assert ref.success
    prob = _lq_problem(
        stage_ineq=lambda x, u, k, p: jnp.atleast_1d(jnp.where(k >= 2, x[0] - p["lim"], -1.0)),
        terminal_ineq=lambda x, p: jnp.atleast_1d(x[0] - p["lim"]),
    )
    sol = make_solver(prob)(_params(dict(lq, lim=lim)), jnp.asarray(x0), jnp.zeros((T, N_U)))
    assert bool(sol.converged)
    assert float(sol.max_violation) <= 1e-4  # SolverConfig.constraint_tol
    assert float(np.asarray(sol.X)[2:, 0].max()) <= lim + 1e-4
    assert float(sol.cost) == pytest.approx(ref.fun, rel=1e-4)
    np.testing.assert_allclose(np.asarray(sol.U).reshape(-1), ref.x, atol=5e-3)


def test_lq_with_terminal_equality_matches_kkt(lq):
    """A reachable terminal equality ``x_T = g`` (what the planners impose by default):
    controls, cost and the multiplier against the KKT system of the condensed QP,
    ``[2H M'; M 0] [z; nu] = [-2f; g - Phi_T x0]`` with ``M`` the rows of ``x_T``."""
    x0 = np.array([1.0, -2.0, 0.5, 0.3])
    g = np.array([2.0, 1.0, 0.0, 0.0])
    Phi, Gam, H, f, c0 = condensed(lq, x0)
    M, m0 = Gam[-N_X:], Phi[-N_X:] @ x0
    n = T * N_U
    K = np.block([[2 * H, M.T], [M, np.zeros((N_X, N_X))]])
    sol_kkt = np.linalg.solve(K, np.concatenate([-2 * f, g - m0]))
    z, nu = sol_kkt[:n], sol_kkt[n:]
    J = z @ H @ z + 2 * f @ z + c0
    prob = _lq_problem(terminal_eq=lambda x, p: x - p["g"])
    # the default caps the equality's penalty at 1e2 (so that safety inequalities win over
    # an unreachable goal), which makes the multiplier updates converge slowly; lifted, the
    # solver reaches the KKT point within its budget
    cfg = SolverConfig(penalty_max_eq=1e6, lam_max_eq=1e6)
    sol = make_solver(prob, cfg)(_params(dict(lq, g=g)), jnp.asarray(x0), jnp.zeros((T, N_U)))
    assert bool(sol.converged)
    np.testing.assert_allclose(np.asarray(sol.X)[-1], g, atol=1e-4)  # constraint_tol
    np.testing.assert_allclose(np.asarray(sol.U).reshape(-1), z, atol=1e-4)
    assert float(sol.cost) == pytest.approx(J, rel=1e-5)
    # the multiplier: stationarity of cost + lam' h is that of the KKT system's nu
    np.testing.assert_allclose(np.asarray(sol.duals.lam_eq), nu, rtol=1e-2)
    # with the default cap it heads the same way: most of the way in 12 updates
    capped = make_solver(prob)(_params(dict(lq, g=g)), jnp.asarray(x0), jnp.zeros((T, N_U)))
    assert float(capped.max_violation) < 0.02
    np.testing.assert_allclose(np.asarray(capped.duals.lam_eq), nu, rtol=2e-2)
    # and it matters: the unconstrained optimum ends elsewhere
    assert np.abs((Phi @ x0 + Gam @ np.linalg.solve(H, -f))[-N_X:] - g).max() > 0.5


# ---------------------------------------------------------------------------------------------
# NaN / inf in the line search


@pytest.fixture(scope="module")
def wall_solver():
    """LQ problem whose stage cost (``cost_nan``) or dynamics (``dyn_nan``) return NaN (or
    ``bad`` = inf) once any control exceeds ``thr`` in magnitude. The unconstrained optimum
    needs controls well beyond ``thr``, so the first full steps land in the NaN region."""

    def bad(u, p):
        return jnp.max(jnp.abs(u)) > p["thr"]

    prob = Problem(
        dynamics=lambda x, u, p: (
            p["A"] @ x + p["B"] @ u + jnp.where(bad(u, p) & (p["dyn_nan"] > 0), jnp.nan, 0.0)
        ),
        stage_cost=lambda x, u, k, p: (
            x @ p["Q"] @ x
            + u @ p["R"] @ u
            + jnp.where(bad(u, p) & (p["cost_nan"] > 0), p["bad"], 0.0)
        ),
        terminal_cost=lambda x, p: x @ p["Qf"] @ x,
    )
    return make_solver(prob)


@pytest.mark.parametrize(
    ("cost_nan", "dyn_nan", "bad"),
    [(1.0, 0.0, np.nan), (1.0, 0.0, np.inf), (0.0, 1.0, 0.0)],
    ids=["cost-nan", "cost-inf", "dynamics-nan"],
)
def test_line_search_treats_nan_as_failure(lq, wall_solver, cost_nan, dyn_nan, bad):
    thr = 0.5
    x0 = np.array([3.0, -2.0, 0.5, 1.3])
    _, U_free, J_free = riccati(lq, x0)
    assert np.abs(U_free).max() > 4 * thr
    params = _params(dict(lq, thr=thr, cost_nan=cost_nan, dyn_nan=dyn_nan, bad=bad))
    sol = wall_solver(params, jnp.asarray(x0), jnp.zeros((T, N_U)))
    X, U = np.asarray(sol.X), np.asarray(sol.U)
    assert np.all(np.isfinite(X)) and np.all(np.isfinite(U))
    assert np.isfinite(float(sol.cost))
    assert np.abs(U).max() <= thr
    _, _, H, f, c0 = condensed(lq, x0)
    assert float(sol.cost) < c0  # it made progress from U = 0 ...
    assert float(sol.cost) > J_free  # ... without reaching the forbidden optimum
    assert int(sol.iterations) > 1


# ---------------------------------------------------------------------------------------------
# helpers, by hand


def _scalar_problem() -> Problem:
    return Problem(
        dynamics=lambda x, u, p: x + u,
        stage_cost=lambda x, u, k, p: jnp.sum(x * x) + jnp.sum(u * u),
        terminal_cost=lambda x, p: 2.0 * jnp.sum(x * x),
        stage_ineq=lambda x, u, k, p: x - 1.0,
        terminal_ineq=lambda x, p: jnp.concatenate([x - 3.0, -x]),
        terminal_eq=lambda x, p: x - 0.5,
    )


def test_objective_and_constraint_values_by_hand():
    prob = _scalar_problem()
    U = jnp.array([[1.0], [0.5], [-1.0]])
    X = jnp.array([[0.5], [1.5], [2.0], [1.0]])
    # (0.25 + 1) + (2.25 + 0.25) + (4 + 1) + 2 * 1
    assert float(objective(prob, None, X, U)) == pytest.approx(10.75)
    c, ct, h = constraint_values(prob, None, X, U)
    np.testing.assert_allclose(c, [[-0.5], [0.5], [1.0]])
    np.testing.assert_allclose(ct, [-2.0, -1.0])
    np.testing.assert_allclose(h, [0.5])
    assert float(max_violation(prob, None, X, U)) == pytest.approx(1.0)
    X2 = jnp.array([[0.5], [0.6], [0.7], [0.1]])
    assert float(max_violation(prob, None, X2, U)) == pytest.approx(0.4)  # |h| = |0.1 - 0.5|
    d = init_duals(prob, None, X, U, SolverConfig(penalty_init=3.0, penalty_init_eq=5.0))
    assert d.lam.shape == (3, 1) and d.lam_t.shape == (2,) and d.lam_eq.shape == (1,)
    assert float(jnp.sum(jnp.abs(d.lam)) + jnp.sum(jnp.abs(d.lam_t))) == 0.0
    assert float(jnp.sum(jnp.abs(d.lam_eq))) == 0.0
    np.testing.assert_array_equal(d.mu, 3.0)
    np.testing.assert_array_equal(d.mu_t, 3.0)
    np.testing.assert_array_equal(d.mu_eq, 5.0)


def test_shift_warm_start():
    T_, m = 4, 2
    U = jnp.arange(T_ * m, dtype=float).reshape(T_, m)
    lam = jnp.arange(T_ * 3, dtype=float).reshape(T_, 3)
    # terminal duals distinct from each other: they carry over as they are
    duals = Duals(
        lam,
        2 * lam,
        jnp.array([3.0]),
        jnp.array([4.0]),
        jnp.array([5.0, -6.0]),
        jnp.array([7.0, 8.0]),
    )
    sol = Solution(
        X=jnp.zeros((T_ + 1, 4)),
        U=U,
        cost=jnp.zeros(()),
        converged=jnp.array(True),
        iterations=jnp.zeros((), int),
        outer=jnp.zeros((), int),
        max_violation=jnp.zeros(()),
        duals=duals,
        reg=jnp.ones(()),
        failed=jnp.array(False),
    )
    U2, d2 = shift_warm_start(sol)
    np.testing.assert_array_equal(U2, [[2, 3], [4, 5], [6, 7], [6, 7]])
    np.testing.assert_array_equal(d2.lam, np.concatenate([lam[1:], lam[-1:]]))
    np.testing.assert_array_equal(d2.mu, 2 * np.concatenate([lam[1:], lam[-1:]]))
    for name in ("lam_t", "mu_t", "lam_eq", "mu_eq"):
        np.testing.assert_array_equal(getattr(d2, name), getattr(duals, name), err_msg=name)


# ---------------------------------------------------------------------------------------------
# an out-of-reach terminal equality does not take the safety inequalities' updates


def test_max_outer_eq_stops_updates_for_an_unreachable_equality_only(lq):
    """``px_T = 10`` is out of reach (inputs boxed at 0.5 m/s^2: at most ~2.3 m in 3 s) while
    ``py_k >= 0.5`` cuts the unconstrained optimum. With ``max_outer_eq = 1`` the solver stops
    updating multipliers once the inequality holds, instead of spending ``max_outer`` updates
    on the equality; the inequality still holds to ``constraint_tol``, as without the cap."""
    prob = _lq_problem(
        stage_ineq=lambda x, u, k, p: jnp.atleast_1d(jnp.where(k >= 2, 0.5 - x[1], -1.0)),
        terminal_eq=lambda x, p: jnp.atleast_1d(x[0] - 10.0),
        control_bounds=lambda p: (-0.5 * jnp.ones(N_U), 0.5 * jnp.ones(N_U)),
    )
    x0 = jnp.asarray([0.0, 1.0, 0.0, -0.5])
    args = (_params(lq), x0, jnp.zeros((T, N_U)))
    full = make_solver(prob, SolverConfig(max_outer=8))(*args)
    capped = make_solver(prob, SolverConfig(max_outer=8, max_outer_eq=1))(*args)
    for sol in (full, capped):
        c, _, h = constraint_values(prob, _params(lq), sol.X, sol.U)
        assert float(jnp.max(c)) <= 1e-4  # the inequality holds
        assert float(jnp.abs(h).max()) > 1.0  # the equality cannot
        assert not bool(sol.converged)
    assert int(full.outer) == 8
    assert 1 <= int(capped.outer) < 8
    assert int(capped.iterations) < int(full.iterations)
