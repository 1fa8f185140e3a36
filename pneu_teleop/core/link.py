"""
The emulated network link between two hosts: its specification and its impairment decisions.

Pure code: every decision takes the time it is made at (``now``, seconds on any monotonic
clock) and draws from an injected random source, so a link with a given seed decides the
same for the same packets, and the tests derive the expected releases by hand. The relay
process (:mod:`pneu_teleop.link_relay`) only reads packets, asks :class:`LinkDirection` when
to release each copy, and writes them then.

Per packet, in this order (README, "Two hosts and a link"):

1. a scheduled or requested partition drops it (``partition``);
2. a full queue drops it (``queue``: ``limit`` packets held per direction);
3. the Gilbert-Elliott chain moves (good to bad with ``p``, bad to good with ``r``), and in
   the bad state the packet is lost with ``burst_loss`` (``burst``);
4. it is lost at random with ``loss`` (``loss``);
5. the bandwidth cap serialises it: it leaves the sender's queue at
   ``max(now, link free) + 8 size / rate``;
6. it is released a delay later: ``delay`` plus a jitter draw (normal with standard
   deviation ``jitter``, or uniform in ``[-jitter, jitter]``), never below zero; without
   ``reorder`` a release is never earlier than the previous one;
7. it is duplicated with ``duplicate``: the copy gets its own delay draw.
"""

from dataclasses import dataclass, field
import heapq
import math
import random

from pneu_teleop.core.errors import ConfigError

DISTRIBUTIONS = ('normal', 'uniform')
_TIME_UNITS = (('us', 1e-6), ('ms', 1e-3), ('s', 1.0))
_RATE_UNITS = (('gbit', 1e9), ('mbit', 1e6), ('kbit', 1e3), ('bit', 1.0))


class LinkSpecError(ConfigError):
    """A ``--link`` specification breaks a rule (the message names the key and the rule)."""


@dataclass(frozen=True)
class LinkSpec:
    """
    What the link does to each packet, the same in both directions.

    Times in seconds, probabilities in [0, 1], ``rate`` in bit/s (0: no cap).
    """

    delay: float = 0.0
    jitter: float = 0.0
    distribution: str = 'normal'
    reorder: bool = False
    loss: float = 0.0
    burst_enter: float = 0.0
    burst_exit: float = 1.0
    burst_loss: float = 1.0
    duplicate: float = 0.0
    rate: float = 0.0
    limit: int = 1000
    partitions: tuple = ()
    seed: int = 1

    def describe(self):
        """Return the specification as ``parse_link`` reads it back."""
        parts = [f'delay={self.delay * 1e3:g}ms']
        if self.jitter:
            parts.append(f'jitter={self.jitter * 1e3:g}ms,distribution={self.distribution}')
        if self.reorder:
            parts.append('reorder=on')
        if self.loss:
            parts.append(f'loss={self.loss * 100:g}%')
        if self.burst_enter:
            parts.append(f'burst={self.burst_enter * 100:g}%/{self.burst_exit * 100:g}%,'
                         f'burst_loss={self.burst_loss * 100:g}%')
        if self.duplicate:
            parts.append(f'duplicate={self.duplicate * 100:g}%')
        if self.rate:
            parts.append(f'rate={self.rate:g}bit,limit={self.limit}')
        parts.extend(f'partition={start:g}s+{length:g}s' for start, length in self.partitions)
        return ','.join(parts)


def parse_link(text):
    """
    Read a link specification: ``key=value`` pairs separated by commas.

    Keys: ``delay``, ``jitter`` (times: ``10ms``, ``500us``, ``0.2s``), ``distribution``
    (``normal`` or ``uniform``), ``reorder`` (``on``/``off``), ``loss``, ``duplicate``,
    ``burst_loss`` (``1%`` or a fraction), ``burst`` (``P/R``: the Gilbert-Elliott
    probabilities per packet of entering and of leaving the bad state), ``rate``
    (``10mbit``, ``500kbit``), ``limit`` (packets), ``partition`` (``START+LENGTH``,
    repeatable), ``seed``.

    :param text: the specification (empty: a perfect link)
    :returns: a :class:`LinkSpec`
    :raises LinkSpecError: naming the key and the rule it breaks
    """
    values = {'partitions': []}
    for item in filter(None, (part.strip() for part in text.split(','))):
        key, sep, value = item.partition('=')
        if not sep or not value:
            raise LinkSpecError(f'--link: {item!r}: expected key=value')
        if key not in _READERS:
            raise LinkSpecError(f'--link: unknown key {key!r} (known: {", ".join(_READERS)})')
        _READERS[key](key, value.strip(), values)
    values['partitions'] = tuple(sorted(values['partitions']))
    return LinkSpec(**values)


def _time(key, text):
    for suffix, scale in _TIME_UNITS:
        if text.endswith(suffix):
            number = _number(key, text[:-len(suffix)])
            if number < 0:
                raise LinkSpecError(f'--link: {key}={text}: must be >= 0')
            return number * scale
    raise LinkSpecError(f'--link: {key}={text}: a time needs a unit (us, ms or s)')


def _probability(key, text):
    number = _number(key, text[:-1]) / 100 if text.endswith('%') else _number(key, text)
    if not 0.0 <= number <= 1.0:
        raise LinkSpecError(f'--link: {key}={text}: a probability must be in [0, 1] '
                            '(0 %..100 %)')
    return number


def _number(key, text):
    try:
        number = float(text)
    except ValueError:
        raise LinkSpecError(f'--link: {key}: {text!r} is not a number') from None
    if not math.isfinite(number):
        raise LinkSpecError(f'--link: {key}: {text!r} must be finite')
    return number


def _read_rate(key, text, values):
    for suffix, scale in _RATE_UNITS:
        if text.lower().endswith(suffix):
            number = _number(key, text[:-len(suffix)])
            if number <= 0:
                raise LinkSpecError(f'--link: {key}={text}: must be > 0')
            values['rate'] = number * scale
            return
    raise LinkSpecError(f'--link: {key}={text}: a rate needs a unit (bit, kbit, mbit, gbit)')


def _read_burst(key, text, values):
    enter, sep, leave = text.partition('/')
    if not sep:
        raise LinkSpecError(f'--link: {key}={text}: expected P/R (enter/leave probabilities)')
    values['burst_enter'] = _probability(key, enter)
    values['burst_exit'] = _probability(key, leave)
    if values['burst_exit'] == 0.0 and values['burst_enter'] > 0.0:
        raise LinkSpecError(f'--link: {key}={text}: R must be > 0 (a burst must end)')


def _read_partition(key, text, values):
    start, sep, length = text.partition('+')
    if not sep:
        raise LinkSpecError(f'--link: {key}={text}: expected START+LENGTH (2.0s+0.5s)')
    values['partitions'].append((_time(key, start), _time(key, length)))


def _read_choice(key, text, values):
    if text not in DISTRIBUTIONS:
        raise LinkSpecError(f'--link: {key}={text}: one of {", ".join(DISTRIBUTIONS)}')
    values['distribution'] = text


def _read_switch(key, text, values):
    if text not in ('on', 'off'):
        raise LinkSpecError(f'--link: {key}={text}: on or off')
    values['reorder'] = text == 'on'


def _read_integer(name, minimum):
    def read(key, text, values):
        try:
            number = int(text)
        except ValueError:
            raise LinkSpecError(f'--link: {key}: {text!r} is not an integer') from None
        if number < minimum:
            raise LinkSpecError(f'--link: {key}={text}: must be >= {minimum}')
        values[name] = number
    return read


def _store(name, reader):
    def read(key, text, values):
        values[name] = reader(key, text)
    return read


_READERS = {
    'delay': _store('delay', _time), 'jitter': _store('jitter', _time),
    'distribution': _read_choice, 'reorder': _read_switch,
    'loss': _store('loss', _probability), 'burst': _read_burst,
    'burst_loss': _store('burst_loss', _probability),
    'duplicate': _store('duplicate', _probability), 'rate': _read_rate,
    'limit': _read_integer('limit', 1), 'partition': _read_partition,
    'seed': _read_integer('seed', 0),
}


@dataclass
class Decision:
    """What happens to one packet: the times its copies are released, or why it is dropped."""

    releases: tuple = ()
    dropped: str = None


@dataclass
class LinkDirection:
    """
    The impairment state of one direction of the link.

    :param spec: the :class:`LinkSpec`
    :param rng: the random source (``random()``, ``gauss(mu, sigma)``, ``uniform(a, b)``)
    """

    spec: LinkSpec
    rng: random.Random
    origin: float = None      # the time scheduled partitions count from (None: not yet)
    bad: bool = False         # the Gilbert-Elliott state
    link_free: float = -math.inf
    last_release: float = -math.inf
    requested: list = field(default_factory=list)  # [(start, end)] partitions asked for now
    held: list = field(default_factory=list)       # heap of release times not yet due

    def start(self, now):
        """Count scheduled partitions from ``now``."""
        self.origin = now

    def partition_now(self, now, length):
        """Drop every packet from ``now`` for ``length`` seconds."""
        self.requested.append((now, now + length))

    def partitioned(self, now):
        """Tell whether the link is partitioned at ``now``."""
        if any(start <= now < end for start, end in self.requested):
            return True
        if self.origin is None:
            return False
        since = now - self.origin
        return any(start <= since < start + length for start, length in self.spec.partitions)

    def decide(self, now, size):
        """
        Decide what happens to a packet of ``size`` bytes that arrives at ``now``.

        :returns: a :class:`Decision`
        """
        spec = self.spec
        while self.held and self.held[0] <= now:
            heapq.heappop(self.held)
        if self.partitioned(now):
            return Decision(dropped='partition')
        if len(self.held) >= spec.limit:
            return Decision(dropped='queue')
        if spec.burst_enter:
            change = spec.burst_exit if self.bad else spec.burst_enter
            if self.rng.random() < change:
                self.bad = not self.bad
            if self.bad and self.rng.random() < spec.burst_loss:
                return Decision(dropped='burst')
        if spec.loss and self.rng.random() < spec.loss:
            return Decision(dropped='loss')
        sent = now
        if spec.rate:
            sent = max(now, self.link_free) + 8.0 * size / spec.rate
            self.link_free = sent
        releases = [self._release(sent)]
        if spec.duplicate and self.rng.random() < spec.duplicate:
            releases.append(self._release(sent))
        for release in releases:
            heapq.heappush(self.held, release)
        return Decision(releases=tuple(releases))

    def _release(self, sent):
        spec = self.spec
        delay = spec.delay
        if spec.jitter:
            if spec.distribution == 'uniform':
                delay += self.rng.uniform(-spec.jitter, spec.jitter)
            else:
                delay += self.rng.gauss(0.0, spec.jitter)
        release = sent + max(0.0, delay)
        if not spec.reorder:
            release = max(release, self.last_release)
            self.last_release = release
        return release


def link_directions(spec):
    """
    Return the two directions of a link (master to slave, slave to master).

    Each has a random source of its own, seeded from the spec's seed, so one direction's
    traffic never changes the other's decisions.
    """
    return (LinkDirection(spec, random.Random(2 * spec.seed)),
            LinkDirection(spec, random.Random(2 * spec.seed + 1)))


@dataclass
class LinkStats:
    """What the relay did: counts, and the delay it imposed on each packet it passed."""

    passed: int = 0
    delayed: int = 0
    duplicated: int = 0
    dropped: dict = field(default_factory=dict)
    delays: list = field(default_factory=list)

    def count(self, decision):
        """Count a packet's decision (the passed copies are counted when written)."""
        if decision.dropped:
            self.dropped[decision.dropped] = self.dropped.get(decision.dropped, 0) + 1
        elif len(decision.releases) > 1:
            self.duplicated += len(decision.releases) - 1

    def written(self, imposed, held):
        """
        Count a copy written ``imposed`` seconds after its packet arrived.

        :param imposed: seconds from the packet's read to the copy's write (measured)
        :param held: the decision held it (its release was later than its arrival)
        """
        self.passed += 1
        if held:
            self.delayed += 1
        self.delays.append(imposed)

    def report(self):
        """Return the counts and the imposed delay's p50 / p99 / max in ms."""
        ordered = sorted(self.delays)
        return {'passed': self.passed, 'dropped': sum(self.dropped.values()),
                'dropped_by': dict(sorted(self.dropped.items())),
                'duplicated': self.duplicated, 'delayed': self.delayed,
                'delay_p50_ms': percentile(ordered, 50) * 1e3 if ordered else None,
                'delay_p99_ms': percentile(ordered, 99) * 1e3 if ordered else None,
                'delay_max_ms': ordered[-1] * 1e3 if ordered else None}


def percentile(ordered, percent):
    """Return the nearest-rank percentile of sorted values (the value at rank ceil(p n))."""
    rank = max(1, math.ceil(percent / 100.0 * len(ordered)))
    return ordered[rank - 1]
