"""A service request asked again when its answer does not come."""

from __future__ import annotations

from collections.abc import Callable

from rclpy.task import Future

ASKS = 3
ANSWER_TIMEOUT_S = 10.0


def ask_until_answered(
    request: Callable[[], Future], wait: Callable[[Future, float], bool], what: str
):
    """The result of ``request()``, sent again after ANSWER_TIMEOUT_S without an answer, at
    most ASKS times (only for requests that are safe to repeat).

    A server can answer before it has discovered the client's reader, and the answer is then
    lost (Fast DDS logs 'failed to send response'); the lifecycle manager asks again too.
    ``wait(future, timeout_s)`` spins until the future is done or the time is up (True: done).
    """
    for _ in range(ASKS):
        future = request()
        if wait(future, ANSWER_TIMEOUT_S):
            return future.result()
    raise AssertionError(f"no answer to {what} in {ASKS} asks of {ANSWER_TIMEOUT_S:g} s")
