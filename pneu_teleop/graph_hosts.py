"""
Where the nodes of a run are: one host, or the master and slave hosts joined by a link.

A layout starts each node's process on its host and says where the run observer is. With
:class:`HostsLayout`, the master's host runs ``master_reference`` (and the controller with
``controller_on='master'``); the slave's host runs the controller, ``plant_simulator``,
``force_reflector``, the recorder and the run observer (:mod:`pneu_teleop.hosts`).
"""

import contextlib
from dataclasses import dataclass, field
import subprocess

from pneu_teleop.core.link import LinkSpec
from pneu_teleop.hosts import HostsError, RELAY_PRIORITY, two_hosts
from pneu_teleop.interrupt import INTERRUPT
from pneu_teleop.processes import start_process

LAYOUTS = ('slave', 'master')


@dataclass(frozen=True)
class HostsLayout:
    """
    A two-host run: the link, and which side the controller is on.

    :param link: the :class:`~pneu_teleop.core.link.LinkSpec`
    :param controller_on: ``'slave'`` (the commands stay on the plant's host) or
        ``'master'`` (they cross the link: on time while state and command cross it
        within the line's delay, since the plant applies a command by its stamp)
    :param relay_priority: SCHED_FIFO priority of the relay (0: normal scheduling)
    """

    link: LinkSpec = field(default_factory=LinkSpec)
    controller_on: str = 'slave'
    relay_priority: int = RELAY_PRIORITY

    def host_of(self, name):
        """Return the host a node (or process group) runs on."""
        if name == 'master_reference' or (name == 'controller' and
                                          self.controller_on == 'master'):
            return 'master'
        return 'slave'


class LocalLayout:
    """Every process on this host, as always."""

    def start(self, name, command, log_path, env):
        """Start a node's process (see :func:`~pneu_teleop.processes.start_process`)."""
        return start_process(command, log_path, env)

    def observer_host(self):
        """Return a context that leaves the run observer where it is."""
        return contextlib.nullcontext()

    def check(self):
        """Nothing to check on one host."""

    def started(self):
        """Nothing to start on one host."""

    def report(self):
        """Return None: no link."""
        return None


class LinkedLayout:
    """
    The nodes on the master's and the slave's hosts.

    :param hosts: the :class:`~pneu_teleop.hosts.TwoHosts`
    :param layout: the :class:`HostsLayout`
    """

    def __init__(self, hosts, layout):
        self.hosts = hosts
        self.layout = layout
        self.placement = {}

    def start(self, name, command, log_path, env):
        """Start a node's process on its host, its output into a log file."""
        host = self.layout.host_of(name)
        self.placement[name] = host
        with open(log_path, 'w', encoding='utf-8') as log:
            return self.hosts.run_in(host, command, env, stdout=log, stderr=subprocess.STDOUT)

    def observer_host(self):
        """Return a context that puts the run observer on the slave's host."""
        return self.hosts.inside('slave')

    def check(self):
        """
        Raise if the link's relay has died.

        :raises GraphError: naming its exit code
        """
        from pneu_teleop.graph_run import GraphError
        try:
            self.hosts.check()
        except HostsError as error:
            raise GraphError(f'{error}: the link is gone') from None

    def started(self):
        """Count the scheduled partitions from now (the graph runs)."""
        self.hosts.start()

    def report(self):
        """Return the link's figures: its specification, placement and the relay's counts."""
        return {'spec': self.layout.link.describe(), 'controller_on': self.layout.controller_on,
                'hosts': dict(self.placement), 'namespaces': dict(self.hosts.namespaces),
                'relay': self.hosts.final}


@contextlib.contextmanager
def open_layout(layout):
    """
    Yield the run's layout: :class:`LocalLayout` for ``None``, else the two hosts.

    The hosts and their link are removed on the way out, however it is left.
    """
    if layout is None:
        yield LocalLayout()
        return
    with two_hosts(layout.link, priority=layout.relay_priority) as hosts, \
            INTERRUPT.cleanup(hosts.close):  # a second Ctrl-C removes the hosts too
        yield LinkedLayout(hosts, layout)
