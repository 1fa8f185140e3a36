"""
The link's impairment model (pneu_teleop.core.link), against values derived by hand.

Each decision follows the order in the module's docstring; a scripted random source gives
the draws, so every release time below is the arithmetic of that order. The seeded tests
check the statistics of the real source against their binomial / Markov expectations.
"""

import math

from pneu_teleop.core.link import (
    link_directions, LinkDirection, LinkSpec, LinkSpecError, LinkStats, parse_link, percentile)
import pytest


class Scripted:
    """A random source that returns given draws, in order, and fails when one is missing."""

    def __init__(self, uniforms=(), gaussians=()):
        self.uniforms = list(uniforms)
        self.gaussians = list(gaussians)

    def random(self):
        return self.uniforms.pop(0)

    def uniform(self, low, high):
        return low + (high - low) * self.uniforms.pop(0)

    def gauss(self, mu, sigma):
        return mu + sigma * self.gaussians.pop(0)

    def exhausted(self):
        return not self.uniforms and not self.gaussians


def direction(text, **draws):
    return LinkDirection(parse_link(text), Scripted(**draws))


def test_a_fixed_delay_releases_each_packet_that_much_later():
    link = direction('delay=10ms')
    assert link.decide(1.0, 100).releases == pytest.approx((1.010,))
    assert link.decide(1.0005, 100).releases == pytest.approx((1.0105,))


def test_the_bandwidth_cap_serialises_packets_before_the_delay():
    # 8000 bit/s: a 100-byte packet takes 8 * 100 / 8000 = 0.1 s on the wire
    link = direction('delay=10ms,rate=8000bit')
    assert link.decide(0.0, 100).releases == pytest.approx((0.110,))   # sent 0.1
    assert link.decide(0.0, 100).releases == pytest.approx((0.210,))   # queued: sent 0.2
    assert link.decide(0.5, 100).releases == pytest.approx((0.610,))   # idle link: 0.5 + 0.1


def test_jitter_never_reorders_unless_asked():
    # normal jitter 5 ms: draws -0.8 and -1.8 sigma give delays 6 ms and 1 ms
    kept = direction('delay=10ms,jitter=5ms', gaussians=[-0.8, -1.8])
    assert kept.decide(0.0, 1).releases == pytest.approx((0.006,))
    assert kept.decide(0.001, 1).releases == pytest.approx((0.006,))  # 0.002, held to 0.006
    reordered = direction('delay=10ms,jitter=5ms,reorder=on', gaussians=[-0.8, -1.8])
    assert reordered.decide(0.0, 1).releases == pytest.approx((0.006,))
    assert reordered.decide(0.001, 1).releases == pytest.approx((0.002,))


def test_uniform_jitter_spans_plus_minus_jitter_and_a_delay_is_never_negative():
    link = direction('delay=1ms,jitter=2ms,distribution=uniform,reorder=on',
                     uniforms=[0.0, 1.0, 0.75])
    assert link.decide(0.0, 1).releases == pytest.approx((0.0,))     # 1 - 2 ms: clipped to 0
    assert link.decide(0.0, 1).releases == pytest.approx((0.003,))   # 1 + 2 ms
    assert link.decide(0.0, 1).releases == pytest.approx((0.002,))   # 1 + (0.5 * 2) ms


def test_random_loss_drops_when_the_draw_is_below_the_probability():
    link = direction('loss=10%', uniforms=[0.05, 0.5, 0.0999, 0.1])
    assert [link.decide(0.0, 1).dropped for _ in range(4)] == ['loss', None, 'loss', None]


def test_gilbert_elliott_bursts():
    # burst=10%/50%: good -> bad when the draw < 0.1, bad -> good when < 0.5; in the bad
    # state a draw < burst_loss (60 %) loses the packet, then the random loss draw (none here)
    link = direction('burst=10%/50%,burst_loss=60%',
                     uniforms=[0.05, 0.3,    # enters bad, lost
                               0.7, 0.59,    # stays bad, lost
                               0.7, 0.6,     # stays bad, kept (0.6 is not < 0.6)
                               0.4,          # leaves bad: kept, no loss draw in good
                               0.2])         # stays good
    assert [link.decide(0.0, 1).dropped for _ in range(5)] == \
        ['burst', 'burst', None, None, None]
    assert link.rng.exhausted()


def test_scheduled_partitions_count_from_the_start_and_heal():
    link = direction('partition=2s+0.5s,partition=5s+100ms')
    assert link.decide(12.2, 1).dropped is None  # not started: no partition yet
    link.start(10.0)
    assert [link.decide(t, 1).dropped for t in (11.999, 12.0, 12.499, 12.5, 15.05, 15.1)] == \
        [None, 'partition', 'partition', None, 'partition', None]


def test_a_requested_partition_starts_now():
    link = direction('delay=1ms')
    link.partition_now(3.0, 0.2)
    assert [link.decide(t, 1).dropped for t in (2.9, 3.0, 3.19, 3.2)] == \
        [None, 'partition', 'partition', None]


def test_a_duplicate_gets_its_own_delay_draw():
    link = direction('delay=10ms,jitter=1ms,duplicate=50%,reorder=on',
                     uniforms=[0.2, 0.7], gaussians=[1.0, -1.0, 0.5])
    assert link.decide(0.0, 1).releases == pytest.approx((0.011, 0.009))  # 0.2 < 0.5: twice
    assert link.decide(0.0, 1).releases == pytest.approx((0.0105,))       # 0.7: once


def test_a_full_queue_drops_until_a_packet_is_released():
    link = direction('delay=1s,limit=2')
    assert [link.decide(t, 1).dropped for t in (0.0, 0.1, 0.2)] == [None, None, 'queue']
    assert link.decide(1.05, 1).dropped is None  # the first left at 1.0


def test_a_seeded_link_decides_the_same_and_its_loss_rate_is_binomial():
    spec = parse_link('delay=10ms,jitter=2ms,loss=5%,seed=7')
    runs = []
    for _ in range(2):
        forward, _ = link_directions(spec)
        runs.append([forward.decide(k * 1e-3, 100) for k in range(20000)])
    assert runs[0] == runs[1]
    lost = sum(1 for decision in runs[0] if decision.dropped) / 20000
    sigma = math.sqrt(0.05 * 0.95 / 20000)
    assert abs(lost - 0.05) < 4 * sigma
    # the two directions draw from sources of their own
    forward, backward = link_directions(spec)
    assert [forward.decide(0.0, 1) for _ in range(50)] != [backward.decide(0.0, 1)
                                                           for _ in range(50)]


def test_gilbert_elliott_loss_matches_its_stationary_share():
    # bad-state share p / (p + r) = 0.02 / 0.22; every packet there is lost (burst_loss 100 %)
    forward, _ = link_directions(parse_link('burst=2%/20%,seed=3'))
    decisions = [forward.decide(0.0, 1).dropped for _ in range(100000)]
    share = decisions.count('burst') / len(decisions)
    assert share == pytest.approx(0.02 / 0.22, rel=0.1)
    bursts = sum(1 for a, b in zip([None] + decisions, decisions) if b and not a)
    assert decisions.count('burst') / bursts == pytest.approx(1 / 0.20, rel=0.1)  # mean 1/r


def test_parse_reads_every_key_and_describes_it_back():
    spec = parse_link('delay=10ms,jitter=500us,distribution=uniform,reorder=on,loss=1%,'
                      'burst=0.5%/25%,burst_loss=80%,duplicate=0.1,rate=10mbit,limit=50,'
                      'partition=2.0s+0.5s,seed=4')
    assert spec == LinkSpec(delay=0.010, jitter=0.0005, distribution='uniform', reorder=True,
                            loss=0.01, burst_enter=0.005, burst_exit=0.25, burst_loss=0.8,
                            duplicate=0.1, rate=10e6, limit=50, partitions=((2.0, 0.5),),
                            seed=4)
    assert parse_link(spec.describe() + ',seed=4') == spec
    assert parse_link('') == LinkSpec()


@pytest.mark.parametrize('text, rule', [
    ('delay=10', 'a time needs a unit'),
    ('delay=-1ms', 'must be >= 0'),
    ('loss=150%', 'a probability must be in [0, 1]'),
    ('wobble=3', "unknown key 'wobble'"),
    ('loss', 'expected key=value'),
    ('partition=2s', 'expected START+LENGTH'),
    ('burst=1%/0', 'R must be > 0'),
    ('rate=10', 'a rate needs a unit'),
    ('distribution=pareto', 'one of normal, uniform'),
    ('delay=nanms', 'must be finite'),
])
def test_parse_names_the_key_and_the_rule(text, rule):
    with pytest.raises(LinkSpecError, match=f'--link: .*{rule[:12]}'):
        parse_link(text)


def test_stats_count_and_take_nearest_rank_percentiles():
    stats = LinkStats()
    for decision in (LinkDirection(LinkSpec(), None).decide(0.0, 1), ):
        stats.count(decision)
    stats.count(type(decision)(dropped='loss'))
    stats.count(type(decision)(releases=(1.0, 1.1)))
    for imposed in (0.004, 0.001, 0.003, 0.002):
        stats.written(imposed, held=imposed > 0.0015)
    report = stats.report()
    assert (report['passed'], report['dropped'], report['duplicated'], report['delayed']) == \
        (4, 1, 1, 3)
    assert report['dropped_by'] == {'loss': 1}
    # nearest rank: p50 of 4 values is the 2nd, p99 the 4th
    assert report['delay_p50_ms'] == pytest.approx(2.0)
    assert report['delay_p99_ms'] == pytest.approx(4.0)
    assert percentile([1, 2, 3], 100) == 3 and percentile([5], 1) == 5
