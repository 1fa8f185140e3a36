"""
Two network hosts on this machine, joined by an emulated link (README, "Two hosts and a link").

:func:`two_hosts` creates the network namespaces ``pneu-<pid>-master`` and
``pneu-<pid>-slave`` (with pyroute2), starts the link relay (:mod:`pneu_teleop.link_relay`),
which creates a TUN device in each, gives the devices 192.0.2.1 and 192.0.2.2 (the
documentation range; nothing else is routed, so nothing is ever sent anywhere else), and
yields a :class:`TwoHosts`: it starts processes on either host, puts the calling thread on
one, partitions the link and reads the relay's statistics. On the way out, however it is
left, it kills what still runs on the hosts, stops the relay and removes the namespaces (the
devices go with the relay).

DDS discovery between the hosts is by unicast: each host's processes get
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (no multicast; peers on the same host are found
on its loopback) and ``ROS_STATIC_PEERS`` naming the other host, and
``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``, so every sample between the hosts is a UDP datagram
through the relay and no shared-memory segment can carry one around the link.
"""

import contextlib
import ctypes
import json
import os
import pathlib
import select
import signal
import subprocess
import sys
import time

from pneu_teleop.core.link import LinkSpec, parse_link
from pneu_teleop.processes import child_environment, clean_shared_memory, cpu_seconds

HOSTS = ('master', 'slave')
ADDRESSES = {'master': '192.0.2.1', 'slave': '192.0.2.2'}
PREFIX_LENGTH = 24
DEVICE = 'pneu0'
CAP_NET_ADMIN = 12
CLONE_NEWNET = 0x40000000
# packets the kernel queues on a device for the relay to read (default 500): a relay
# descheduled for a moment loses nothing at 1 kHz x 6 topics
TX_QUEUE = 10000
# the relay runs above the nodes (SCHED_FIFO 50 in real-time runs): the network it stands
# for does not wait for the hosts' CPUs
RELAY_PRIORITY = 60
RELAY_READY_S = 10.0
RELAY_STOP_S = 5.0
_LIBC = ctypes.CDLL(None, use_errno=True)


class HostsError(RuntimeError):
    """The hosts or their link could not be set up, or the relay died."""


class NetAdminRequired(PermissionError):
    """Creating network namespaces needs CAP_NET_ADMIN (root)."""


def require_net_admin(status_path='/proc/self/status'):
    """
    Refuse, in one line, when this process may not create network namespaces.

    :param status_path: the process status file (its ``CapEff`` line is read)
    :raises NetAdminRequired: without CAP_NET_ADMIN
    """
    text = pathlib.Path(status_path).read_text()
    effective = next(int(line.split()[1], 16) for line in text.splitlines()
                     if line.startswith('CapEff:'))
    if not effective >> CAP_NET_ADMIN & 1:
        raise NetAdminRequired('--hosts needs root (CAP_NET_ADMIN) to create network '
                               'namespaces; run it as root')


def namespace_names(tag):
    """Return {host: namespace name} for a run tag."""
    return {host: f'pneu-{tag}-{host}' for host in HOSTS}


def _setns(path):
    fd = os.open(path, os.O_RDONLY)
    try:
        if _LIBC.setns(fd, CLONE_NEWNET) != 0:
            error = ctypes.get_errno()
            raise OSError(error, f'setns {path}: {os.strerror(error)}')
    finally:
        os.close(fd)


@contextlib.contextmanager
def in_namespace(name):
    """Put the calling thread in a network namespace; back where it was on the way out."""
    saved = os.open('/proc/thread-self/ns/net', os.O_RDONLY)
    try:
        _setns(f'/run/netns/{name}')
        try:
            yield
        finally:
            if _LIBC.setns(saved, CLONE_NEWNET) != 0:
                raise OSError(ctypes.get_errno(), 'setns back to the original namespace')
    finally:
        os.close(saved)


class TwoHosts:
    """
    The master and slave hosts and their link; made by :func:`two_hosts`.

    :param tag: the unique part of the namespaces' names
    :param spec: the :class:`~pneu_teleop.core.link.LinkSpec`
    """

    def __init__(self, tag, spec):
        self.spec = spec
        self.namespaces = namespace_names(tag)
        self.relay = None
        self.processes = []
        self.final = None
        self.started_at = None
        self._buffer = b''

    def peer(self, host):
        """Return the other host's address."""
        return ADDRESSES['slave' if host == 'master' else 'master']

    def environment(self, host, env=None):
        """Return an environment for processes on ``host`` (discovery by unicast, UDP)."""
        env = dict(os.environ if env is None else env)
        env.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_STATIC_PEERS=self.peer(host),
                   FASTDDS_BUILTIN_TRANSPORTS='UDPv4')
        return env

    def command_in(self, host, argv):
        """Return the command line that runs ``argv`` on ``host``."""
        return ['ip', 'netns', 'exec', self.namespaces[host]] + list(argv)

    def run_in(self, host, argv, env=None, **popen):
        """
        Start a process on ``host`` (in a session of its own).

        :param host: ``'master'`` or ``'slave'``
        :param argv: its command line
        :param env: its environment (default: this one), given the host's DDS settings
        :param popen: more :class:`subprocess.Popen` arguments (stdout, ...)
        :returns: the :class:`subprocess.Popen`; it is killed on the way out if still there
        """
        popen.setdefault('start_new_session', True)
        process = subprocess.Popen(self.command_in(host, argv),
                                   env=child_environment(self.environment(host, env)), **popen)
        self.processes.append(process)
        return process

    @contextlib.contextmanager
    def inside(self, host):
        """Put the calling thread (and the DDS participants it creates) on ``host``."""
        names = ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_STATIC_PEERS',
                 'FASTDDS_BUILTIN_TRANSPORTS')
        saved = {name: os.environ.get(name) for name in names}
        os.environ.update({name: self.environment(host)[name] for name in names})
        try:
            with in_namespace(self.namespaces[host]):
                yield
        finally:
            for name, value in saved.items():
                if value is None:
                    os.environ.pop(name, None)
                else:
                    os.environ[name] = value

    def start(self):
        """Count the scheduled partitions (and the relay's CPU) from now."""
        self._tell('start')
        self.started_at = (time.monotonic(), cpu_seconds(self.relay.pid))

    def partition(self, duration):
        """Drop every packet, both ways, from now for ``duration`` seconds."""
        self._tell(f'partition {float(duration)!r}')

    def stats(self, timeout=5.0):
        """Return the relay's statistics so far (see :meth:`Relay.report`)."""
        self._tell('stats')
        return self._answer(timeout)

    def check(self):
        """
        Raise if the relay has died (the link is gone).

        :raises HostsError: naming its exit code
        """
        if self.relay is not None and self.relay.poll() is not None and self.final is None:
            raise HostsError(f'the link relay exited with code {self.relay.returncode}')

    def relay_cpu_percent(self):
        """Return the relay's CPU (% of one core) since :meth:`start`, or None."""
        if self.started_at is None:
            return None
        used = cpu_seconds(self.relay.pid)
        if used is None or self.started_at[1] is None:
            return None
        return 100.0 * (used - self.started_at[1]) / (time.monotonic() - self.started_at[0])

    def _tell(self, line):
        self.check()
        self.relay.stdin.write(line.encode() + b'\n')
        self.relay.stdin.flush()

    def _answer(self, timeout):
        deadline = time.monotonic() + timeout
        fd = self.relay.stdout.fileno()
        while b'\n' not in self._buffer:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([fd], [], [], left)[0]:
                raise HostsError(f'the link relay did not answer within {timeout:g} s')
            data = os.read(fd, 65536)
            if not data:
                raise HostsError(f'the link relay exited (code {self.relay.wait()})')
            self._buffer += data
        line, self._buffer = self._buffer.split(b'\n', 1)
        return json.loads(line)

    def create(self, priority=RELAY_PRIORITY):
        """Create the namespaces, start the relay, address the devices."""
        from pyroute2 import NetNS
        for name in self.namespaces.values():
            # `ip netns add`, not pyroute2's create: that waits for a forked child with a
            # timeout, which a loaded machine has overrun
            done = subprocess.run(['ip', 'netns', 'add', name], capture_output=True, text=True)
            if done.returncode:
                raise HostsError(f'ip netns add {name}: {done.stderr.strip()}')
        self.relay = subprocess.Popen(
            [sys.executable, '-m', 'pneu_teleop.link_relay', self.namespaces['master'],
             self.namespaces['slave'], DEVICE, self.spec.describe() + f',seed={self.spec.seed}',
             '--priority', str(priority)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, start_new_session=True)
        ready = self._answer(RELAY_READY_S)
        if not ready.get('ready'):
            raise HostsError(f'the link relay did not start: {ready}')
        for host, name in self.namespaces.items():
            with NetNS(name) as ipr:
                ipr.link('set', index=ipr.link_lookup(ifname='lo')[0], state='up')
                index = ipr.link_lookup(ifname=DEVICE)[0]
                ipr.addr('add', index=index, address=ADDRESSES[host], prefixlen=PREFIX_LENGTH)
                ipr.link('set', index=index, state='up', txqlen=TX_QUEUE)

    def close(self):
        """
        Kill what still runs on the hosts, stop the relay, remove the namespaces.

        :returns: the relay's final statistics (None if it died), with its CPU
        """
        from pyroute2 import netns
        killed = self._kill_remaining(netns)
        cpu = self.relay_cpu_percent() if self.relay is not None else None
        if self.relay is not None:
            self.final = self._stop_relay()
            if self.final is not None:
                self.final['relay_cpu_percent'] = cpu
        for name in self.namespaces.values():
            if name in netns.listnetns():
                netns.remove(name)
        if killed:
            clean_shared_memory()
        return self.final

    def _kill_remaining(self, netns):
        """SIGKILL every process still in the hosts' namespaces; say whether there was one."""
        mine = set(self.namespaces.values())
        pids = [pid for name, found in netns.ns_pids().items() if name in mine
                for pid in found]
        for pid in pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        for process in self.processes:
            if process.poll() is None:
                process.kill()
            process.wait()
        deadline = time.monotonic() + RELAY_STOP_S
        while pids and time.monotonic() < deadline and any(
                pathlib.Path(f'/proc/{pid}').exists() for pid in pids):
            time.sleep(0.01)  # not our children: they are reaped by their parents
        return bool(pids)

    def _stop_relay(self):
        """End the relay (end of its stdin); return its final statistics, or None."""
        final = None
        if self.relay.poll() is None:
            self.relay.stdin.close()
            try:
                final = self._answer(RELAY_STOP_S).get('final')
            except (HostsError, ValueError):
                final = None
        try:
            self.relay.wait(timeout=RELAY_STOP_S)
        except subprocess.TimeoutExpired:
            self.relay.kill()
            self.relay.wait()
        self.relay.stdout.close()
        return final


@contextlib.contextmanager
def two_hosts(link='', tag=None, priority=RELAY_PRIORITY):
    """
    Create the master and slave hosts joined by an impaired link; remove them afterwards.

    :param link: a :class:`~pneu_teleop.core.link.LinkSpec` or its text (``delay=10ms,...``)
    :param tag: the unique part of the namespaces' names (default: this process id)
    :param priority: SCHED_FIFO priority of the relay (0: normal scheduling)
    :yields: the :class:`TwoHosts`
    :raises NetAdminRequired: without CAP_NET_ADMIN
    """
    require_net_admin()
    spec = link if isinstance(link, LinkSpec) else parse_link(link)
    hosts = TwoHosts(os.getpid() if tag is None else tag, spec)
    try:
        hosts.create(priority)
        yield hosts
    finally:
        hosts.close()


def leftovers(tag):
    """
    Return what a run with this tag left behind: namespaces and processes in them.

    :param tag: the unique part of the namespaces' names
    :returns: a list of descriptions (empty: nothing left)
    """
    from pyroute2 import netns
    names = set(namespace_names(tag).values())
    found = [f'namespace {name}' for name in netns.listnetns() if name in names]
    found += [f'process {pid} in {name}' for name, pids in netns.ns_pids().items()
              if name in names for pid in pids]
    return found
