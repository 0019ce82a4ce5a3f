"""Where and how the work runs: process settings (:mod:`~ipgsim.runtime.process`), the
compilation cache (:mod:`~ipgsim.runtime.compile_cache`), the executors
(:mod:`~ipgsim.runtime.executors`) and provenance (:mod:`~ipgsim.runtime.provenance`).
The lowest layer: it imports no other part of ipgsim.
"""
