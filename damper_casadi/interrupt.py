"""Ctrl-C that stops the whole command: an interrupt flag set by the signal handler, checked
after every solve, so that CasADi's turning SIGINT into one failed solve
(``NonIpopt_Exception_Thrown``) never becomes the failed start of the next stage or the next
point. Worker processes ignore SIGINT (:func:`ignore_in_worker`); their parent ends them.

The command line installs the handler (:func:`handle_sigint`); a library user's own Ctrl-C
reaches :func:`check` through Python's default handler just the same.
"""

from __future__ import annotations

import contextlib
import signal
import threading

_state = {"requested": False}


class Interrupted(KeyboardInterrupt):
    """The user pressed Ctrl-C: the command stops; the message says what was kept and how to go on."""


def request() -> None:
    """Mark the command as interrupted (the signal handler's work)."""
    _state["requested"] = True


def requested() -> bool:
    """Whether Ctrl-C was pressed since :func:`reset`."""
    return _state["requested"]


def reset() -> None:
    """Forget an earlier interrupt (a new command in the same process)."""
    _state["requested"] = False


def check(what: str = "the solve") -> None:
    """Raise :class:`Interrupted` if Ctrl-C was pressed (call after every solve and between units
    of work).

    Parameters
    ----------
    what : str
        What was interrupted, for the message.
    """
    if _state["requested"]:
        raise Interrupted(f"interrupted during {what}")


def _handler(signum, frame):
    if _state["requested"]:  # a second Ctrl-C while the first stops the command: the stop goes on
        return              # (it keeps what finished; an exception here would cut that short)
    request()
    raise KeyboardInterrupt  # into CasADi's callback (it ends the solve) or the Python code running


def handle_sigint() -> None:
    """Install the flag-setting SIGINT handler (in the main thread of the command line)."""
    reset()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _handler)


@contextlib.contextmanager
def _sigint_as(handler):
    """SIGINT handled by ``handler`` inside (the main thread only: elsewhere as it was)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def children_ignore_sigint():
    """Processes started inside ignore SIGINT from their first instruction: a spawned child
    inherits an ignored signal through exec (and Python then installs no handler of its own),
    where :func:`ignore_in_worker` in its target comes after its imports, so that a Ctrl-C in
    them printed a child's traceback (a full ``run``'s background build at the lowest priority
    was still importing 25 s in). This process ignores SIGINT only while they start."""
    return _sigint_as(signal.SIG_IGN)


def deferred():
    """Inside, Ctrl-C only sets the flag (:func:`requested`; the caller acts on it at a safe
    point): a KeyboardInterrupt raised inside ``concurrent.futures.wait`` can leave a future's
    lock held, and the pool's manager thread then waits for it forever when the command exits
    (1 in 6 interrupted budget screens hung so). Outside the main thread, as before."""
    return _sigint_as(lambda signum, frame: request())


def ignore_in_worker() -> None:
    """A pool worker's initializer: SIGINT (sent to the whole process group by a terminal's Ctrl-C)
    is the parent's to act on; it ends its workers."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
