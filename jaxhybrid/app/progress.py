"""What a person sees while a command runs: progress bars, "compiling ..." stages, prompt Ctrl-C.

The command line turns the bars on (:func:`configure`); library calls leave them off, so a
notebook or a test sees only what it asks for. Everything a bar shows also goes to the
``jaxhybrid`` loggers, so hydra's ``run.log`` keeps the run's story without the bars.

Long compiled calls (XLA compiles, chunks of policy-search updates) run in a worker thread
(:func:`call`) while the main thread waits in short intervals, so a user's Ctrl-C (SIGINT) is
answered within a fraction of a second instead of after the compiled call returns. The worker
is a daemon thread: after an interrupt the caller leaves it behind and the process exits.

Examples:
    >>> from jaxhybrid.app import progress
    >>> progress.call(lambda a, b: a + b, 2, 3)
    5
    >>> with progress.bar(4, "updates") as b:
    ...     b.update(4)
"""

from __future__ import annotations

import contextlib
import logging
import sys
import threading
import time
from typing import Any, Callable

log = logging.getLogger("jaxhybrid.app.progress")

_STATE = {"enabled": False, "stream": None}
#: How often (s) the main thread looks up from a worker's call; bounds the Ctrl-C latency.
POLL_S = 0.05


def configure(enabled: bool, stream=None) -> None:
    """Show (``enabled``) or hide the progress bars; ``stream`` defaults to ``sys.stderr``."""
    _STATE["enabled"] = bool(enabled)
    _STATE["stream"] = stream


def enabled() -> bool:
    """Whether bars are shown (set by :func:`configure`; the command line's ``quiet=true`` clears it)."""
    return _STATE["enabled"]


class _NoBar:
    """The bar's interface with nothing drawn (quiet runs, library calls)."""

    n = 0

    def update(self, n: int = 1) -> None:
        self.n += n

    def set_description_str(self, desc: str, refresh: bool = True) -> None:
        pass

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        pass

    def refresh(self) -> None:
        pass

    def close(self) -> None:
        pass


_ACTIVE: list = []  # the innermost open bar shows the "compiling ..." status of call()


@contextlib.contextmanager
def bar(total: int | None, desc: str, unit: str = "it"):
    """A tqdm bar over ``total`` units (elapsed and remaining time shown), or a silent stand-in."""
    if _STATE["enabled"]:
        from tqdm.auto import tqdm

        b = tqdm(total=total, desc=desc, unit=unit, file=_STATE["stream"] or sys.stderr, dynamic_ncols=True,
                 mininterval=0.2, leave=True)
    else:
        b = _NoBar()
    _ACTIVE.append(b)
    try:
        yield b
    finally:
        _ACTIVE.remove(b)
        b.close()


def call(fn: Callable, *args, label: str | None = None, **kwargs) -> Any:
    """``fn(*args, **kwargs)`` run in a worker thread, blocked until its arrays are ready.

    The main thread waits in steps of :data:`POLL_S`, so a ``KeyboardInterrupt`` (Ctrl-C) reaches
    the caller at once; the worker is then abandoned (daemon thread). An exception in ``fn`` is
    re-raised in the caller. With ``label`` (e.g. ``"compiling search"``) the stage is logged
    at its start and end with its duration, and the open bar (or a bar of its own) shows it
    with the elapsed seconds.

    Returns:
        ``fn``'s result, with every array in it ready (``jax.block_until_ready``).
    """
    import jax

    box: dict = {}

    def work():
        try:
            box["out"] = jax.block_until_ready(fn(*args, **kwargs))
        except BaseException as exc:  # handed to the caller
            box["err"] = exc

    t0 = time.perf_counter()
    if label:
        log.info("%s ...", label)
    worker = threading.Thread(target=work, name=f"jaxhybrid-{label or 'worker'}", daemon=True)
    with contextlib.ExitStack() as stack:
        outer = _ACTIVE[-1] if (label and _ACTIVE) else None  # an open bar shows the stage as its postfix
        own = None
        if label and outer is None and _STATE["enabled"]:
            own = stack.enter_context(bar(None, label, unit="s"))  # a bar of its own: the label and elapsed time
        worker.start()
        last = -1.0
        while worker.is_alive():
            worker.join(POLL_S)
            now = time.perf_counter() - t0
            if now - last >= 1.0:
                if outer is not None:
                    outer.set_postfix_str(f"{label} ... {now:.0f} s")
                elif own is not None:
                    own.refresh()
                last = now
        if outer is not None:
            outer.set_postfix_str("")
    if "err" in box:
        raise box["err"]
    if label:
        log.info("%s: done (%.1f s)", label, time.perf_counter() - t0)
    return box["out"]


def compile_call(fn: Callable, *args, label: str) -> tuple[Any, float]:
    """``(jax.jit(fn).lower(*args).compile(), seconds)``, compiled in a worker thread (see :func:`call`)."""
    import jax

    t0 = time.perf_counter()
    compiled = call(lambda: jax.jit(fn).lower(*args).compile(), label=f"compiling {label}")
    return compiled, time.perf_counter() - t0


def compile_many(stages: dict, *, label: str = "stages", export_folder=None, export_key: str = "") -> dict:
    """Compile several independent programs concurrently: ``{name: (fn, args)}`` -> ``{name: (compiled, seconds)}``.

    Each stage is traced, lowered and compiled in a thread of a pool: tracing holds the GIL, XLA
    compilation releases it, so independent stages overlap on a multi-core machine. ``seconds`` is
    each stage's own time; one progress line covers them. With ``export_folder`` the traced programs
    are kept there (:func:`jaxhybrid.app.export_cache.compile_exported`, keyed by ``export_key`` and the
    arguments), so a warm run skips tracing and lowering.
    """
    import concurrent.futures

    from jaxhybrid.app.export_cache import compile_exported

    def one(name):
        t0 = time.perf_counter()
        fn, args = stages[name]
        compiled, hit = compile_exported(fn, args, name=name, key=export_key, folder=export_folder)
        if export_folder is not None:
            log.info("%s: traced program %s", name, "read from disk" if hit else "exported")
        return compiled, time.perf_counter() - t0

    def work():
        with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, len(stages))) as pool:
            futures = {name: pool.submit(one, name) for name in stages}
            return {name: f.result() for name, f in futures.items()}

    return call(work, label=f"compiling {label} ({', '.join(stages)})")


def quiet_console(quiet: bool) -> None:
    """Hide (``quiet``) the INFO lines on the console; log files keep every level."""
    root = logging.getLogger()
    for h in root.handlers:
        if isinstance(h, logging.StreamHandler) and not isinstance(h, logging.FileHandler):
            h.setLevel(logging.WARNING if quiet else logging.NOTSET)
