"""Progress bars, "compiling ..." stages in the log, and a prompt KeyboardInterrupt (jaxhybrid.app.progress)."""

import io
import logging
import os
import signal
import threading
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxhybrid.app import progress


@pytest.fixture(autouse=True)
def _bars_off():
    yield
    progress.configure(False)


def test_call_returns_ready_results_and_reraises():
    out = progress.call(lambda x: jnp.cumsum(x), jnp.arange(5.0))
    np.testing.assert_array_equal(np.asarray(out), np.cumsum(np.arange(5.0)))

    def boom():
        raise ValueError("from the worker")

    with pytest.raises(ValueError, match="from the worker"):
        progress.call(boom)


def test_compile_call_gives_the_jitted_function():
    f = lambda x: jnp.sin(x) * 2.0  # noqa: E731
    x = jnp.linspace(0.0, 1.0, 7)
    compiled, seconds = progress.compile_call(f, x, label="sine")
    np.testing.assert_allclose(np.asarray(compiled(x)), np.sin(np.linspace(0.0, 1.0, 7)) * 2.0, rtol=1e-6)
    assert seconds >= 0.0


def test_keyboard_interrupt_reaches_the_caller_while_the_worker_is_busy():
    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signals reach the main thread only")
    release = threading.Event()

    def busy():  # stands for a compiled chunk that takes 10 s
        release.wait(10.0)
        return 1

    # Python's own Ctrl-C handler, whatever an earlier test in this worker process installed
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    timer = threading.Timer(0.3, lambda: os.kill(os.getpid(), signal.SIGINT))
    t0 = time.perf_counter()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            progress.call(busy, label="busy")
    finally:
        release.set()
        timer.cancel()
        signal.signal(signal.SIGINT, previous)
    assert time.perf_counter() - t0 < 2.0  # not the 10 s of the call


def test_stages_are_logged_with_their_duration(caplog):
    with caplog.at_level(logging.INFO, logger="jaxhybrid.app.progress"):
        progress.call(lambda: jnp.ones(3), label="compiling toy")
    text = caplog.text
    assert "compiling toy ..." in text and "compiling toy: done (" in text


def test_bar_is_drawn_only_when_enabled():
    stream = io.StringIO()
    progress.configure(True, stream=stream)
    with progress.bar(10, "search", unit="update") as b:
        b.update(4)
        progress.call(lambda: time.sleep(0.05), label="compiling x")
        b.update(6)
    text = stream.getvalue()
    assert "search" in text and "10/10" in text and "update" in text
    progress.configure(False, stream=stream)
    stream.truncate(0)
    stream.seek(0)
    with progress.bar(10, "quiet") as b:
        b.update(10)
    progress.call(lambda: 1, label="compiling y")
    assert stream.getvalue() == ""


def test_quiet_console_hides_info_but_not_warnings():
    root = logging.getLogger()
    console, saved = logging.StreamHandler(io.StringIO()), root.level
    file_like = logging.FileHandler(os.devnull)
    root.addHandler(console)
    root.addHandler(file_like)
    try:
        progress.quiet_console(True)
        assert console.level == logging.WARNING and file_like.level == logging.NOTSET
        progress.quiet_console(False)
        assert console.level == logging.NOTSET
    finally:
        root.removeHandler(console)
        root.removeHandler(file_like)
        file_like.close()
        root.setLevel(saved)


def test_call_is_transparent_to_jit():
    f = jax.jit(lambda x: x @ x.T)
    x = jnp.arange(6.0).reshape(2, 3)
    np.testing.assert_array_equal(np.asarray(progress.call(f, x)), np.asarray(x) @ np.asarray(x).T)
