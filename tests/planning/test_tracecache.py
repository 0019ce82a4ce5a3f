"""Traces stored on disk (:mod:`ipgsim.planning.tracecache`): loaded instead of traced, the same
results bit for bit, and every file problem falls back to tracing."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ipgsim.planning import planners, tracecache
from ipgsim.planning.tracecache import DiskJit
from ipgsim.scenarios.families import get_family
from ipgsim.sim.loop import SimConfig, run
from ipgsim.solver import ilqr


def _counted(calls: list):
    """A new function object each call (as in a new process), counting its traces."""

    def f(d: ilqr.Duals, x):
        calls.append(1)  # runs only while JAX traces f
        return ilqr.Duals(*(jnp.sin(a) * x for a in d)), jnp.sum(x)

    return f


def _args():
    d = ilqr.Duals(*(np.linspace(0.0, 1.0, 3) + k for k in range(len(ilqr.Duals._fields))))
    return d, np.arange(3.0)


def _same(a, b) -> bool:
    return all(
        np.array_equal(np.asarray(x), np.asarray(y))
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
    )


def test_a_stored_trace_is_loaded_not_traced_and_gives_the_same_result(tmp_path):
    calls: list = []
    expected = jax.jit(_counted(calls))(*_args())
    first = DiskJit(_counted(calls), "f", ("cfg", 1), folder=tmp_path)(*_args())
    assert len(calls) == 2 and len(list(tmp_path.glob("f-*.jaxexport"))) == 1
    out = DiskJit(_counted(calls), "f", ("cfg", 1), folder=tmp_path)(*_args())
    assert len(calls) == 2  # loaded, not traced
    assert isinstance(out[0], ilqr.Duals) and _same(out, first) and _same(out, expected)
    # another configuration, or other shapes, are other files
    DiskJit(_counted(calls), "f", ("cfg", 2), folder=tmp_path)(*_args())
    d, x = _args()
    DiskJit(_counted(calls), "f", ("cfg", 1), folder=tmp_path)(
        jax.tree.map(lambda a: a[:2], d), x[:2]
    )
    assert len(calls) == 4 and len(list(tmp_path.glob("f-*.jaxexport"))) == 3
    assert not list(tmp_path.glob(".*"))  # no temporary file left


def test_damaged_unwritable_or_no_folder_fall_back_to_tracing(tmp_path):
    calls: list = []
    expected = DiskJit(_counted(calls), "f", folder=None)(*_args())
    assert len(calls) == 1 and not list(tmp_path.iterdir())  # nothing stored without a folder
    DiskJit(_counted(calls), "f", folder=tmp_path)(*_args())
    (stored,) = tmp_path.glob("f-*.jaxexport")
    stored.write_bytes(b"not a trace")
    out = DiskJit(_counted(calls), "f", folder=tmp_path)(*_args())
    assert len(calls) == 3 and _same(out, expected)
    assert stored.read_bytes() != b"not a trace"  # replaced by a good one
    good = stored.read_bytes()
    header, _, payload = good.partition(b"\n")
    damaged = {
        "truncated": good[: len(good) // 2],
        "payload changed, header intact": header + b"\n" + payload[:-9] + b"x" * 9,
        "header only": header,
    }
    for what, data in damaged.items():
        stored.write_bytes(data)
        n = len(calls)
        out = DiskJit(_counted(calls), "f", folder=tmp_path)(*_args())
        assert len(calls) == n + 1 and _same(out, expected), what  # traced again
        assert stored.read_bytes() == good, what  # and stored again
    blocker = tmp_path / "file"
    blocker.write_text("x")
    n = len(calls)
    out = DiskJit(_counted(calls), "f", folder=blocker / "sub")(*_args())  # cannot be made
    assert len(calls) == n + 1 and _same(out, expected) and blocker.read_text() == "x"


def test_weak_typed_results_are_not_stored(tmp_path):
    """``jax.export`` drops weak types, so a stored trace would change the dtype promotion of
    what a caller does with the result: such functions are traced in every process."""

    def f(x):
        return x * 2.0, 3.0  # the second result is weakly typed under jit

    out = DiskJit(f, "weak", folder=tmp_path)(np.arange(3.0))
    ref = jax.jit(f)(np.arange(3.0))
    assert not list(tmp_path.iterdir())
    assert [jax.typeof(a) for a in out] == [jax.typeof(a) for a in ref]
    assert jax.typeof(out[1]).weak_type


_NEW_PROCESS = """
import sys
import jax.numpy as jnp, numpy as np
from ipgsim.solver import ilqr
from ipgsim.planning.tracecache import DiskJit
calls = []
def f(d, x):
    calls.append(1)
    return ilqr.Duals(*(jnp.sin(a) * x for a in d)), jnp.sum(x)
d = ilqr.Duals(*(np.linspace(0.0, 1.0, 3) + k for k in range(len(ilqr.Duals._fields))))
out = DiskJit(f, "f", folder=sys.argv[1])(d, np.arange(3.0))
print(len(calls), type(out[0]).__name__, repr(float(out[1])), repr(float(out[0].mu[1])))
"""


def test_a_new_process_loads_the_stored_trace(tmp_path):
    """In a process of its own (nothing registered, nothing traced before) the stored
    function is loaded, with its NamedTuple results, and not traced."""
    import subprocess
    import sys

    def new_process() -> list[str]:
        r = subprocess.run(
            [sys.executable, "-c", _NEW_PROCESS, str(tmp_path)],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert r.returncode == 0, r.stderr
        return r.stdout.split()

    first, second = new_process(), new_process()
    assert first[0] == "1" and second[0] == "0"  # traced once, then loaded
    assert first[1:] == second[1:] and second[1] == "Duals"


def test_a_closed_loop_with_stored_traces_is_bit_identical(monkeypatch, tmp_path):
    """2 s of a narrow-way IPG case three ways: traced as usual (no cache folder), traced and
    stored, and loaded by new solver objects (what a new process does). The loaded run never
    traces the solve, and all three agree bit for bit."""
    sc = get_family("narrow_way").case(5, 1)
    cfg = SimConfig(max_time=2.0)
    merit = planners._batched_merit.fn

    def fresh_solvers():  # new DiskJit objects, which look up their folder when first called
        monkeypatch.setattr(planners, "_batched", functools.cache(planners._batched.__wrapped__))
        monkeypatch.setattr(planners, "_batched_merit", DiskJit(merit, "merit"))

    traced = []
    original = planners._plan_violation

    def spy(*a):
        traced.append(1)  # the solve calls it while it is traced
        return original(*a)

    monkeypatch.setattr(planners, "_plan_violation", spy)
    monkeypatch.setattr(tracecache, "default_folder", lambda: None)
    fresh_solvers()
    plain = run(sc, cfg)
    monkeypatch.setattr(tracecache, "default_folder", lambda: tmp_path)
    fresh_solvers()
    traced.clear()
    stored = run(sc, cfg)
    n_traces = len(traced)
    assert n_traces >= 1 and len(list(tmp_path.glob("solve_rows-*.jaxexport"))) == n_traces
    fresh_solvers()
    loaded = run(sc, cfg)
    assert len(traced) == n_traces  # every shape loaded, none traced
    for ep in (stored, loaded):
        assert ep.n_steps == plain.n_steps == 20
        for name in ("states", "controls", "plans", "predictions", "iterations"):
            np.testing.assert_array_equal(getattr(ep, name), getattr(plain, name), err_msg=name)


def test_another_source_traces_again_under_a_new_file(tmp_path, monkeypatch):
    """A stored trace belongs to the ipgsim source (and JAX) that made it: with the source
    digest changed (an edited module), the same function, key and shapes are traced anew and
    stored beside the old file instead of loading it."""
    calls: list = []
    DiskJit(_counted(calls), "f", ("cfg", 1), folder=tmp_path)(*_args())
    DiskJit(_counted(calls), "f", ("cfg", 1), folder=tmp_path)(*_args())
    assert len(calls) == 1 and len(list(tmp_path.glob("f-*.jaxexport"))) == 1  # then loaded
    monkeypatch.setattr(tracecache, "_SOURCE", "0" * 64)
    tracecache.source_key.cache_clear()
    try:
        DiskJit(_counted(calls), "f", ("cfg", 1), folder=tmp_path)(*_args())
        assert len(calls) == 2 and len(list(tmp_path.glob("f-*.jaxexport"))) == 2
    finally:
        monkeypatch.undo()
        tracecache.source_key.cache_clear()
    assert tracecache.source_key() != "" and tracecache._SOURCE != "0" * 64


def test_the_source_digest_covers_every_module(tmp_path, monkeypatch):
    """The digest reads every ``*.py`` of the package, its subpackages included: one changed
    byte in any module, or a new module, changes it."""
    import shutil
    from pathlib import Path

    pkg = tmp_path / "ipgsim"
    real = tracecache._source_digest()  # the package's source now
    shutil.copytree(
        Path(tracecache.__file__).parents[1],
        pkg,
        ignore=shutil.ignore_patterns("data", "__pycache__"),
    )
    monkeypatch.setattr(tracecache, "__file__", str(pkg / "planning" / "tracecache.py"))
    before = tracecache._source_digest()
    assert before == real  # the copy digests as the package does
    p = pkg / "core" / "costs.py"
    p.write_text(p.read_text() + "\n# edited\n")
    edited = tracecache._source_digest()
    (pkg / "sim" / "extra.py").write_text("x = 1\n")
    assert len({before, edited, tracecache._source_digest()}) == 3
