"""
The link relay: IP packets between a TUN device in each of two network namespaces.

``python -m pneu_teleop.link_relay MASTER_NS SLAVE_NS DEVICE SPEC [--priority N]``

It creates one TUN device called DEVICE in each namespace (not persistent: the devices go
when the relay does, however it ends), says ``{"ready": ...}`` on stdout, and then relays:
every packet read from one device is written to the other when the impairment model
(:mod:`pneu_teleop.core.link`) releases it. The thin I/O part only: the decisions are the
model's.

Control, one line at a time on stdin: ``start`` (scheduled partitions count from now),
``partition SECONDS`` (drop everything from now on, for that long), ``stats`` (answer with a
JSON line on stdout). End of stdin (the parent is gone), SIGTERM or SIGINT end the relay;
it then prints its final statistics as a JSON line.
"""

import argparse
import errno
import fcntl
import heapq
import json
import os
import select
import signal
import struct
import sys
import time

from pneu_teleop.core.link import link_directions, LinkStats, parse_link
from pneu_teleop.hosts import in_namespace

TUNSETIFF = 0x400454ca
IFF_TUN, IFF_NO_PI = 0x0001, 0x1000
# packets read from one device before the due releases are looked at again
READ_BATCH = 64
MAX_PACKET = 65535
IDLE_WAIT_S = 0.2


def open_tun(namespace, device):
    """
    Create a TUN device in a namespace and return its file descriptor (non-blocking).

    The device lives in the namespace the calling thread is in when it is created; IPv6 is
    switched off on it, so the kernel sends nothing on its own (no router solicitations).
    """
    with in_namespace(namespace):
        fd = os.open('/dev/net/tun', os.O_RDWR | os.O_NONBLOCK)
        fcntl.ioctl(fd, TUNSETIFF, struct.pack('16sH', device.encode(), IFF_TUN | IFF_NO_PI))
        with open(f'/proc/sys/net/ipv6/conf/{device}/disable_ipv6', 'w') as switch:
            switch.write('1')
    return fd


class Relay:
    """
    Relay packets between two TUN devices through the impairment model.

    :param devices: (master fd, slave fd)
    :param spec: the :class:`~pneu_teleop.core.link.LinkSpec`
    :param clock: the monotonic clock (seconds)
    """

    def __init__(self, devices, spec, clock=time.monotonic):
        self.devices = devices
        self.directions = link_directions(spec)
        self.stats = (LinkStats(), LinkStats())
        self.clock = clock
        self.pending = []  # heap of (release, order, direction, packet, arrival)
        self.order = 0
        self.control_buffer = b''
        self.running = True

    def serve(self, control):
        """Relay until stopped or ``control`` (a readable fd) reaches its end."""
        watched = list(self.devices) + [control]
        while self.running:
            wait = self.pending[0][0] - self.clock() if self.pending else IDLE_WAIT_S
            try:
                readable, _, _ = select.select(watched, [], [], max(0.0, wait))
            except InterruptedError:
                continue
            for fd in readable:
                if fd == control:
                    self._control(fd)
                else:
                    self._read(self.devices.index(fd))
            self._release_due()

    def _read(self, index):
        direction, stats = self.directions[index], self.stats[index]
        for _ in range(READ_BATCH):
            try:
                packet = os.read(self.devices[index], MAX_PACKET)
            except BlockingIOError:
                return
            arrival = self.clock()
            decision = direction.decide(arrival, len(packet))
            stats.count(decision)
            for release in decision.releases:
                self.order += 1
                heapq.heappush(self.pending, (release, self.order, index, packet, arrival))

    def _release_due(self):
        while self.pending and self.pending[0][0] <= self.clock():
            release, _, index, packet, arrival = heapq.heappop(self.pending)
            try:
                os.write(self.devices[1 - index], packet)
            except OSError as error:
                # the receiving device is down or its queue is full: the packet is lost
                code = errno.errorcode.get(error.errno, str(error.errno))
                self.stats[index].dropped[f'write {code}'] = \
                    self.stats[index].dropped.get(f'write {code}', 0) + 1
                continue
            self.stats[index].written(self.clock() - arrival, release > arrival)

    def _control(self, fd):
        data = os.read(fd, 4096)
        if not data:
            self.running = False
            return
        self.control_buffer += data
        while b'\n' in self.control_buffer:
            line, self.control_buffer = self.control_buffer.split(b'\n', 1)
            self.command(line.decode(errors='replace').split())

    def command(self, words):
        """Carry out one control command: ``start``, ``partition SECONDS`` or ``stats``."""
        now = self.clock()
        if words == ['start']:
            for direction in self.directions:
                direction.start(now)
        elif len(words) == 2 and words[0] == 'partition':
            for direction in self.directions:
                direction.partition_now(now, float(words[1]))
        elif words == ['stats']:
            say(self.report())

    def report(self):
        """Return the statistics of both directions."""
        return {'master_to_slave': self.stats[0].report(),
                'slave_to_master': self.stats[1].report(),
                'held_now': len(self.pending)}


def say(message):
    """Write one JSON line on stdout (nowhere, once the parent is gone)."""
    try:
        sys.stdout.write(json.dumps(message) + '\n')
        sys.stdout.flush()
    except BrokenPipeError:
        pass  # nobody reads: the parent died, and the clean-up below is all that is left


def remove_hosts(namespaces):
    """
    Kill every process left in the namespaces and remove them.

    The parent does this on its way out; the relay does it again when it ends, so a parent
    killed by SIGKILL (no way out) still leaves nothing: its end of stdin closes, the relay
    ends, and with it the hosts.
    """
    from pyroute2 import netns
    mine = set(namespaces)
    for name, pids in netns.ns_pids().items():
        for pid in pids if name in mine else ():
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass  # gone meanwhile
    for name in mine & set(netns.listnetns()):
        netns.remove(name)


def main(argv=None):
    """Create the devices, relay until told to stop, print the final statistics."""
    parser = argparse.ArgumentParser(prog='pneu_teleop.link_relay')
    parser.add_argument('master')
    parser.add_argument('slave')
    parser.add_argument('device')
    parser.add_argument('spec')
    parser.add_argument('--priority', type=int, default=0,
                        help='SCHED_FIFO priority (0: normal scheduling)')
    args = parser.parse_args(argv)
    spec = parse_link(args.spec)
    if args.priority:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.priority))
    relay = Relay((open_tun(args.master, args.device), open_tun(args.slave, args.device)),
                  spec)

    def stop(signum, frame):
        relay.running = False
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    say({'ready': True, 'spec': spec.describe()})
    try:
        relay.serve(sys.stdin.fileno())
        say({'final': relay.report()})
    finally:
        remove_hosts((args.master, args.slave))
    return 0


if __name__ == '__main__':
    sys.exit(main())
