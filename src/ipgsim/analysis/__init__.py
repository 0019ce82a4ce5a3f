"""What a run or a set of runs shows: metrics beyond the outcome
(:mod:`~ipgsim.analysis.metrics`) and experiments: Table I over cases and methods, a user's
policy as a row (:mod:`~ipgsim.analysis.experiments`).
"""
