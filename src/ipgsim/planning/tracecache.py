"""Traced functions kept on disk, so that a new process does not trace them again.

JAX's persistent compilation cache (``IPGSIM_CACHE``, see :mod:`ipgsim.runtime.executors`) keeps the
compiled executables, but a new process still traces and lowers every function before it can
look one up. For the batched iLQR solve that is 2-3 s per shape on 2 cores, most of what is
left of a cached run's start, and every worker process of a pool or a Dask cluster pays it
again. :class:`DiskJit` keeps the lowered function itself (``jax.export``: StableHLO, ~100 kB
per shape) in ``<compilation cache>/ipgsim-traced``, keyed by ipgsim's own source, the JAX
version and the arguments' shapes, and calls the stored function instead of tracing. A file's
first line holds a checksum of the rest and names the NamedTuple classes of its pytrees
(ipgsim's only), which ``jax.export`` needs registered before it can read the rest.
Functions with weak-typed results are not stored (``jax.export`` does not keep weak types).
The folder must be as trusted as the compilation cache itself: a stored function is code.

A stored function is the same computation: its results are bit for bit those of the traced
one (a test compares them). Anything that goes wrong with the files (unwritable folder,
damaged or foreign file) falls back to tracing, with a debug log line; with the compilation
cache switched off (``IPGSIM_CACHE=""``) nothing is stored.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib
import json
import logging
import os
import uuid
from collections.abc import Callable, Hashable
from pathlib import Path
from typing import Any

import jax

from ipgsim.runtime.compile_cache import TRACED_SUBDIR

log = logging.getLogger(__name__)

SUBDIR = TRACED_SUBDIR
MAGIC = b"ipgsim-trace-2"  # first line: this, the payload's sha256, the classes to register


def _namedtuples(tree: Any) -> set[type]:
    """The NamedTuple classes in a pytree structure."""
    found = set()
    data = tree.node_data()
    if data is not None and issubclass(data[0], tuple) and hasattr(data[0], "_fields"):
        found.add(data[0])
    for child in tree.children():
        found |= _namedtuples(child)
    return found


@functools.cache
def _register(cls: type) -> None:
    """Name a NamedTuple class for ``jax.export``, which stores a name for each node type of
    a pytree (once per process; a name registered elsewhere already is kept)."""
    from jax import export

    with contextlib.suppress(ValueError):
        export.register_namedtuple_serialization(cls, serialized_name=_class_path(cls))


def _class_path(cls: type) -> str:
    return f"{cls.__module__}:{cls.__qualname__}"


def _import_class(path: str) -> type:
    module, _, name = path.partition(":")
    if module.split(".")[0] != "ipgsim":  # a cache file names only ipgsim's own classes
        raise ValueError(f"not an ipgsim class: {path}")
    obj: Any = importlib.import_module(module)
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj


def _source_digest() -> str:
    h = hashlib.sha256()
    root = Path(__file__).parents[1]  # the ipgsim package, every subpackage included
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()


# ipgsim's source as imported (hashed now: an edit after the import must not be stored under
# the edited source's key); the JAX side is added at first use, once the backend is set up
_SOURCE = _source_digest()


@functools.cache
def source_key() -> str:
    """A digest of everything a stored trace depends on besides its arguments: ipgsim's
    source files, the JAX and jaxlib versions, float64 mode, the partitioner and the
    backend."""
    import jaxlib

    c = jax.config
    return hashlib.sha256(
        f"{_SOURCE} {jax.__version__} {jaxlib.__version__} {c.jax_enable_x64} "
        f"{c.jax_use_shardy_partitioner} {jax.default_backend()}".encode()
    ).hexdigest()


def default_folder() -> Path | None:
    """The folder of stored traces: inside JAX's compilation cache folder, or ``None`` when
    that cache is off."""
    cache = jax.config.jax_compilation_cache_dir
    return Path(cache) / SUBDIR if cache else None


class DiskJit:
    """``jax.jit(fn)``, with each shape's trace stored on disk and loaded in later processes.

    ``name`` and ``key`` (hashable, with a stable ``repr``: the configuration that ``fn``
    closes over) identify the function among the stored ones; ``folder`` overrides
    :func:`default_folder` (which is looked up at the first call). Arguments are pytrees of
    arrays (no static arguments).

    The stored function is called inside an outer ``jax.jit``, so a call costs what a plain
    jitted call does (JAX's own dispatch finds the shape); only the outer trace, one
    ``call_exported`` per shape, happens in each process.
    """

    def __init__(
        self,
        fn: Callable,
        name: str,
        key: Hashable = (),
        folder: Path | None | bool = True,
    ) -> None:
        self.fn = fn
        self._jit = jax.jit(fn)
        self._name = name
        self._key = key
        self._folder = folder
        self._call: Callable | None = None

    def __call__(self, *args: Any) -> Any:
        if self._call is None:
            # decided at the first call, for the object's life: a cache switched on later
            # (an in-process CLI call in a test session) must not compile every shape twice
            folder = default_folder() if self._folder is True else self._folder
            self._call = (
                jax.jit(functools.partial(self._traced, Path(folder))) if folder else self._jit
            )
        return self._call(*args)

    def _traced(self, folder: Path, *args: Any) -> Any:
        """The outer function's body, run while JAX traces it (once per shape)."""
        exp = self._exported(folder, args)
        return self.fn(*args) if exp is None else exp.call(*args)

    def _exported(self, folder: Path, args: tuple) -> Any:
        """The stored function for these arguments (tracers): loaded, or traced and stored;
        ``None`` where it cannot be stored."""
        from jax import export

        leaves, tree = jax.tree.flatten(args)
        avals = [jax.typeof(x) for x in leaves]
        sig = f"{tree}|{','.join(f'{a.str_short()}:{a.weak_type}' for a in avals)}"
        digest = hashlib.sha256(
            f"{source_key()}|{self._name}|{self._key!r}|{sig}".encode()
        ).hexdigest()[:32]
        path = folder / f"{self._name}-{digest}.jaxexport"
        if path.is_file():
            try:
                header, _, blob = path.read_bytes().partition(b"\n")
                magic, checksum, classes = header.split(b" ", 2)
                if magic != MAGIC:
                    raise ValueError("not a stored trace")
                if hashlib.sha256(blob).hexdigest().encode() != checksum:
                    raise ValueError("damaged (checksum)")
                for name in json.loads(classes):
                    _register(_import_class(name))
                exp = export.deserialize(bytearray(blob))
                if exp.in_tree != jax.tree.structure((args, {})) or [
                    (a.shape, a.dtype) for a in exp.in_avals
                ] != [(a.shape, a.dtype) for a in avals]:
                    raise ValueError("stored for other arguments")
                log.debug("trace of %s loaded from %s", self._name, path)
                return exp
            except Exception as e:  # damaged or foreign: trace again and replace it
                log.debug("stored trace %s not used (%s); tracing", path, e)
        specs = jax.tree.unflatten(
            tree, [jax.ShapeDtypeStruct(a.shape, a.dtype, weak_type=a.weak_type) for a in avals]
        )
        try:
            exp = export.export(self._jit)(*specs)
            if any(a.weak_type for a in exp.out_avals):
                raise ValueError("weak-typed results (a stored trace would make them strong)")
            classes = sorted(
                _namedtuples(exp.in_tree) | _namedtuples(exp.out_tree), key=_class_path
            )
            for cls in classes:
                _register(cls)
            payload = exp.serialize()
            names = json.dumps([_class_path(c) for c in classes], separators=(",", ":"))
            checksum = hashlib.sha256(payload).hexdigest()
            blob = f"{MAGIC.decode()} {checksum} {names}\n".encode() + payload
        except Exception as e:  # what jax.export cannot store: traced as usual (the outer
            # jit traces each shape once, so a failed export is not tried again)
            log.debug("trace of %s not stored (%s)", self._name, e)
            return None
        tmp = folder / f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"
        try:
            folder.mkdir(parents=True, exist_ok=True)
            tmp.write_bytes(blob)
            os.replace(tmp, path)  # atomic: concurrent workers never read half a file
        except OSError as e:
            log.debug("trace of %s not stored (%s)", self._name, e)
            with contextlib.suppress(OSError):
                tmp.unlink(missing_ok=True)
        # the exported function also in this process, so that every process runs the same
        return exp
