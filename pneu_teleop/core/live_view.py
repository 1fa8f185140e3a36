"""
The live view's decisions, pure: which messages go to the browser, and where it may listen.

- :class:`Decimator`: at most ``rate`` messages per second of a topic, by receive time, on a
  grid (so 1 kHz in gives exactly 100 Hz out on average, whatever the jitter); 0 = all.
- :func:`check_address`: 127.0.0.1 (or another loopback name) is the default; any other
  address serves a panel that can vent the actuator and change gains to the network, so it
  needs TLS (a certificate and its key) or an explicit ``insecure``.
"""

from pneu_teleop.core.errors import ConfigError

LOOPBACK = ('127.0.0.1', 'localhost', '::1')


class Decimator:
    """
    Let through at most ``rate`` messages per second (0: every message).

    :param rate: messages per second, >= 0
    """

    def __init__(self, rate: float):
        self.period_ns = 0
        self.due_ns = None
        self.set_rate(rate)

    def set_rate(self, rate: float) -> None:
        """
        Change the rate (takes effect with the next message).

        :param rate: messages per second, >= 0 (0: every message)
        """
        self.period_ns = round(1e9 / rate) if rate > 0 else 0
        self.due_ns = None

    def accept(self, time_ns: int) -> bool:
        """
        Tell whether a message received at ``time_ns`` goes out.

        The next one is due one period after the last due time; after a gap longer than a
        period the grid restarts at the message (no burst to catch up).

        :param time_ns: its receive time, ns
        :returns: ``True`` to send it
        """
        if not self.period_ns:
            return True
        if self.due_ns is not None and time_ns < self.due_ns:
            return False
        if self.due_ns is None or time_ns - self.due_ns >= self.period_ns:
            self.due_ns = time_ns + self.period_ns
        else:
            self.due_ns += self.period_ns
        return True


def check_address(host: str, tls_cert: str, tls_key: str, insecure: bool) -> None:
    """
    Check the address rule of the live view (one line naming parameter and rule).

    :param host: the bind address
    :param tls_cert: PEM certificate file, or ``''``
    :param tls_key: PEM key file, or ``''``
    :param insecure: plain ws:// on a non-loopback address was asked for explicitly
    :raises ConfigError: when the rule is broken
    """
    if bool(tls_cert) != bool(tls_key):
        raise ConfigError('live_view.tls_cert: tls_cert and tls_key go together (got only '
                          f'{"tls_cert" if tls_cert else "tls_key"})')
    if host in LOOPBACK or tls_cert or insecure:
        return
    raise ConfigError(f'live_view.host: {host!r} is not loopback: the panel can vent the '
                      'actuator and change gains, so another address needs TLS (tls_cert '
                      'and tls_key) or insecure: true')
