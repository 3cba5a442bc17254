"""Interrupting a child process at a random moment after it has made some progress.

Used by the tests that kill a real ``pogox collect`` or ``sweep`` and check what
it leaves behind.
"""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Callable, Sequence


def default_interrupt() -> None:
    """In the child before exec: SIGINT handled by default.

    A shell without job control starts background commands with SIGINT ignored,
    and a Python started so ignores Ctrl-C for good (no KeyboardInterrupt): a
    test run from such a job would see the child finish, not interrupted.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def interrupt_after(
    command: Sequence[str],
    progress: Callable[[], int],
    after: int,
    total: int,
    signal_number: int,
    delays: Sequence[float],
    reset: Callable[[], None],
    what: str,
) -> tuple[str, int, str]:
    """Run ``command``; send ``signal_number`` some time after ``progress()`` reaches ``after``.

    The child is stopped (SIGSTOP) ``delays[attempt]`` seconds after that, then
    signalled. An attempt in which ``progress()`` had already reached ``total``
    is not an interruption: ``reset()`` and try again with the next delay (the
    first attempt is preceded by ``reset()`` too).

    Returns
    -------
    moment : str
        When the signal came, for assertion messages.
    returncode : int
        The child's exit status.
    stderr : str
        What the child wrote to its standard error.
    """
    for attempt, delay in enumerate(delays):
        moment = f"signalled {delay:.3f} s after {what} {after} (attempt {attempt + 1})"
        reset()
        process = subprocess.Popen(
            list(command),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            preexec_fn=default_interrupt,
        )
        try:
            deadline = time.monotonic() + 300
            while progress() < after and process.poll() is None:
                assert time.monotonic() < deadline, "the child made no progress"
                time.sleep(0.01)
            time.sleep(delay)
            process.send_signal(signal.SIGSTOP)
            if process.poll() is None and progress() < total:
                process.send_signal(signal_number)
                process.send_signal(signal.SIGCONT)
                _, stderr = process.communicate(timeout=120)
                return moment, process.returncode, stderr.decode()
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()
    raise AssertionError("the child finished every time before it could be interrupted")
