"""The console script: ``main()`` runs the typer app and turns what goes wrong into one
line and an exit code (2 for bad input, 1 for an error, 130 / 143 after Ctrl-C / SIGTERM)."""

from __future__ import annotations

import contextlib
import gc
import logging
import os
import signal
import sys
import threading
from typing import NoReturn

import typer

from ipgsim.cli.common import FULL, ON_ABORT, UsageError, app, print_error


def _is_click_error(e: BaseException) -> bool:
    """Whether ``e`` is a click ``ClickException`` (a usage error): by class name, since
    newer typer releases (0.29 here) raise those of their own copy of click."""
    return any(c.__name__ == "ClickException" for c in type(e).__mro__) and hasattr(
        e, "format_message"
    )


def _scenario_error_line(e) -> str:
    """One line for an invalid scenario (:meth:`ScenarioError.one_line`)."""
    return f"error: {e.one_line()}"


class _Terminated(BaseException):
    """SIGTERM (a ``kill``, a batch system's time limit), raised in the main thread so that
    output staging cleans up as on Ctrl-C. A BaseException: no ``except Exception`` eats it."""


def _discarding(frame) -> bool:
    """Whether ``frame`` runs where Python discards exceptions ("Exception ignored in ..."):
    a garbage-collector callback (JAX registers one) or a finaliser."""
    codes = {getattr(cb, "__code__", None) for cb in gc.callbacks}
    while frame is not None:
        if frame.f_code in codes or frame.f_code.co_name == "__del__":
            return True
        frame = frame.f_back
    return False


_DEFERRED = {"count": 0}  # signals put off in a row (see _on_signal)
_MAX_DEFERRED = 50  # 50 x 20 ms: then raise anyway, so a finaliser that hangs can be stopped


def _on_signal(signum, frame) -> None:
    """Ctrl-C (SIGINT) and SIGTERM: raise in the main thread, unless that exception would be
    discarded (the run would go on, and even exit 0); then the signal comes again shortly,
    for at most a second."""
    if _discarding(frame) and _DEFERRED["count"] < _MAX_DEFERRED:
        _DEFERRED["count"] += 1
        timer = threading.Timer(0.02, os.kill, (os.getpid(), signum))
        timer.daemon = True
        timer.start()
        return
    _DEFERRED["count"] = 0
    raise KeyboardInterrupt if signum == signal.SIGINT else _Terminated


def _install_signal_handlers() -> dict:
    """:func:`_on_signal` for SIGINT and SIGTERM, where they have their default handling: a
    signal the caller ignores (a shell's background job ignores SIGINT, ``trap '' INT``)
    stays ignored. Returns the handlers it replaced, for :func:`_restore_signal_handlers`."""
    replaced = {}
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        replaced[signal.SIGINT] = signal.signal(signal.SIGINT, _on_signal)
    if signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
        replaced[signal.SIGTERM] = signal.signal(signal.SIGTERM, _on_signal)
    return replaced


def _restore_signal_handlers(replaced: dict) -> None:
    """Once the command is done: a signal arriving in the interpreter's exit (its atexit
    callbacks) then acts as it would without ipgsim (SIGTERM ends the process with 143),
    instead of raising there, where Python prints "Exception ignored ..." with a traceback
    and exits 0."""
    for signum, handler in replaced.items():
        if signal.getsignal(signum) is _on_signal:
            signal.signal(signum, handler)


def _exit_now(code: int) -> NoReturn:
    """Exit with ``code`` at once after a signal, skipping the interpreter's teardown: the
    outputs are cleaned up by then, and a teardown with XLA's threads mid-compile crashed
    (SIGSEGV, exit 139) in 3 of 5 runs killed during their first compile."""
    if "multiprocessing" in sys.modules:
        # what multiprocessing's own exit hook does: release a pool's semaphores and stop
        # its resource tracker (else it warns of "leaked semaphore objects" after our line)
        from multiprocessing import util

        with contextlib.suppress(Exception):
            util._exit_function()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    logging.shutdown()
    os._exit(code)


PATH_OPTIONS = ("--out", "--json", "--report")
FILE_OPTIONS = {"bench": ("--json",), "schema": ("--out",), "plot": ("--out",)}  # others: folders


def _check_raw_paths(argv: list[str]) -> None:
    """What a path option's parsed ``Path`` no longer shows: an empty value (``Path("")`` is
    the current folder) and, for an option that names a file, a trailing ``/`` (a folder was
    meant, and a file of that name would be written)."""
    command = next((a for a in argv if not a.startswith("-")), "")
    for k, arg in enumerate(argv):
        name, eq, value = arg.partition("=")
        if name not in PATH_OPTIONS:
            continue
        if not eq:
            if k + 1 >= len(argv):
                continue  # click says the value is missing
            value = argv[k + 1]
        if not value.strip():
            raise UsageError(f"{name} needs a path, not an empty value")
        if name in FILE_OPTIONS.get(command, ()) and value.endswith(("/", os.sep)):
            raise UsageError(f"{name} {value}: names a file, but ends with '/' as a folder does")


def main() -> None:
    debug = "--debug" in sys.argv
    if debug:
        sys.argv.remove("--debug")
    replaced = _install_signal_handlers()
    try:
        _main(debug)
    finally:
        _restore_signal_handlers(replaced)


def _main(debug: bool) -> None:
    ON_ABORT.update(hint=None, out=None)  # nothing carried over from an earlier command
    try:
        _check_raw_paths(sys.argv[1:])
        # without standalone mode, typer *returns* the code of an Exit (Ctrl-C: 130)
        code = app(standalone_mode=False)
        if code == 130:
            raise KeyboardInterrupt
        if isinstance(code, int) and not isinstance(code, bool) and code != 0:
            sys.exit(code)
    except UsageError as e:
        print_error(f"error: {e}")
        sys.exit(2)
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        print_error("aborted" + (f"; {ON_ABORT['hint']}" if ON_ABORT["hint"] else ""))
        _exit_now(130)
    except _Terminated:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        print_error("terminated" + (f"; {ON_ABORT['hint']}" if ON_ABORT["hint"] else ""))
        _exit_now(143)  # 128 + SIGTERM, as a shell reports a process killed by it
    except Exception as e:  # noqa: BLE001 - the CLI reports, --debug shows the traceback
        if isinstance(e, typer.Exit):
            sys.exit(e.exit_code)
        if isinstance(e, typer.Abort):
            print_error("aborted" + (f"; {ON_ABORT['hint']}" if ON_ABORT["hint"] else ""))
            sys.exit(130)
        if _is_click_error(e) and not e.format_message():
            sys.exit(0)  # a bare "ipgsim": the help, already printed, is the answer
        if _is_click_error(e):  # an unknown option or command, a value of the wrong type
            ctx = getattr(e, "ctx", None)
            path = getattr(ctx, "command_path", "") or "ipgsim"
            print_error(f"error: {e.format_message()} (see '{path} --help')")
            sys.exit(e.exit_code if isinstance(e.exit_code, int) and e.exit_code else 2)
        from ipgsim.runtime.executors import WorkerDied
        from ipgsim.scenarios.model import ScenarioError

        if isinstance(e, ScenarioError):
            print_error(_scenario_error_line(e))
            sys.exit(2)
        if isinstance(e, WorkerDied):  # the system's or a task's doing, reported as such
            print_error(f"error: {e}" + (f"; {ON_ABORT['hint']}" if ON_ABORT["hint"] else ""))
            sys.exit(1)
        if debug:
            raise
        if isinstance(e, OSError) and e.strerror:  # the environment, not a bug: no "internal"
            where = f": {e.filename}" if e.filename else ""
            if not e.filename and e.errno in FULL and ON_ABORT.get("out"):
                where = f" (writing {ON_ABORT['out']})"  # a write to an open file names none
            print_error(f"error: {e.strerror}{where}")
            sys.exit(1)
        first = str(e).strip().splitlines()[0] if str(e).strip() else ""
        print_error(
            f"internal error: {e.__class__.__name__}"
            + (f": {first}" if first else "")
            + " (rerun with --debug for the traceback)"
        )
        sys.exit(1)
