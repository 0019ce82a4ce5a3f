"""The constrained iLQR (:mod:`~ipgsim.solver.ilqr`): one jitted loop over a pure problem."""
