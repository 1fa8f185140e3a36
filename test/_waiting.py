"""The one way tests (and benchmarks) wait: on a condition, with a deadline."""

import pathlib
import time

POLL_S = 0.005


def wait_until(condition, timeout, what):
    """
    Poll a condition until it holds; fail loudly at the deadline.

    :param condition: a callable returning a truthy value when done
    :param timeout: seconds to wait at most
    :param what: what is awaited, for the error message
    :returns: the condition's value
    :raises TimeoutError: when the deadline passes first
    """
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f'timed out after {timeout:g} s waiting for {what}')
        time.sleep(POLL_S)


def log_says(path, text):
    """
    Return a condition: the log file at ``path`` contains ``text``.

    :param path: the log file (it may not exist yet)
    :param text: what to look for
    :returns: the callable
    """
    path = pathlib.Path(path)

    def condition():
        try:
            return text in path.read_text(encoding='utf-8', errors='replace')
        except FileNotFoundError:
            return False
    return condition
