"""
The QoS of every topic (DESIGN section 3), as plain data; ``nodes.qos`` makes the profiles.

The control topics' writers are RELIABLE and VOLATILE: on loopback reliability costs little,
and a lockstep run must never lose a sample. Writers keep the last 3000 samples (3 s): a reader
whose whole process is stopped (a 2 s SIGSTOP of the recorder in the fault campaign) cannot
acknowledge, and a writer's history that wraps before it resumes loses samples for it. Readers
that must see every sample (a recorder, the run observer) keep 10 s: while their process is
stalled on a loaded machine, the middleware's own thread goes on filling their queue, so they
catch up without loss. The control loop's readers keep 10 and use the newest sample (or, in
lockstep, the one whose stamp they wait for), so no backlog adds latency. In lockstep every
sample counts and there is no latency to protect: writers and readers keep 20 s (memory is
taken only as it is used), so a recorder or observer starved while the graph runs at several
times real time, or a source that does not wait for answers (a replayed bag), loses nothing. In
real time the control loop's readers are BEST_EFFORT: a reliable reader delivers in order, so
one sample lost on a link holds every later one back until the writer repairs it (1 % loss on
the two-host link held the reference back for more than the 50 ms timeout within 5 s, and the
controller latched), while the loop only wants the newest sample, which the next period brings
anyway. The writers stay RELIABLE for the recorder and the run observer.
``/diagnostics`` uses the ROS default (RELIABLE, KEEP_LAST 10).
"""

from dataclasses import dataclass


@dataclass(frozen=True)
class Qos:
    """A VOLATILE, KEEP_LAST profile of a given depth, RELIABLE unless said."""

    depth: int
    reliable: bool = True


PUBLISH = Qos(depth=3000)     # writers: 3 s of samples
CONTROL = Qos(depth=10, reliable=False)  # real-time loop readers: the newest sample
RECORD = Qos(depth=10000)     # readers that must see every sample: 10 s
LOCKSTEP = Qos(depth=20000)   # lockstep: 20 s, every sample, in stamp order


# Seconds to wait, once an endpoint is matched, before its first sample counts on it: even
# matched, a reliable path may need a moment before the first sample is safe. One figure for
# every "matched, then wait" gate: the plant's start, the recorder's and the observer's.
MATCH_SETTLE_S = 0.5


def publish_qos(lockstep: bool) -> Qos:
    """
    Return the QoS of a control-topic writer.

    :param lockstep: every sample counts
    :returns: :data:`LOCKSTEP` in lockstep, else :data:`PUBLISH`
    """
    return LOCKSTEP if lockstep else PUBLISH


def record_qos(lockstep: bool) -> Qos:
    """
    Return the QoS of a reader that must see every sample (recorder, run observer).

    :param lockstep: the graph runs in lockstep
    :returns: :data:`LOCKSTEP` in lockstep, else :data:`RECORD`
    """
    return LOCKSTEP if lockstep else RECORD


def input_qos(lockstep: bool) -> Qos:
    """
    Return the QoS of a control-loop input.

    :param lockstep: every sample counts, in stamp order (else the newest does)
    :returns: :data:`LOCKSTEP` in lockstep, else :data:`CONTROL`
    """
    return LOCKSTEP if lockstep else CONTROL
