"""
The two-host layout (pneu_teleop.hosts, graph_hosts, link_relay) over real namespaces.

- without CAP_NET_ADMIN, ``run --hosts`` refuses in one line (exit 2);
- a short run on two hosts through a delayed link completes with all six topics recorded,
  no sequence gap, and the relay's figures; nothing is left behind (namespaces, devices,
  processes);
- a killed relay and a Ctrl-C end the run and leave nothing either.

These need root (the suite runs as root here); they are skipped otherwise.
"""

import os
import pathlib
import signal
import subprocess
import sys

from pneu_teleop.cli_run import RUNNING
from pneu_teleop.core.config import load_scenario
from pneu_teleop.core.link import parse_link
from pneu_teleop.graph_hosts import HostsLayout
from pneu_teleop.graph_run import run_graph
from pneu_teleop.hosts import leftovers, NetAdminRequired, require_net_admin, two_hosts
from pneu_teleop.interface.topics import TOPICS
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _waiting import log_says, wait_until  # noqa: E402, I100

ROOT = pathlib.Path(__file__).resolve().parents[1]
TELEOP = ROOT / 'config' / 'teleop.yaml'
ROOT_ONLY = pytest.mark.skipif(os.geteuid() != 0, reason='namespaces need root')
REALTIME = '/**.realtime_priority=50'


def left_behind(tag, pids=()):
    """
    Return what a run tagged ``tag`` left: namespaces, TUN devices here, live processes.

    :param pids: the run's processes, noted while it ran
    """
    found = [name for name in subprocess.run(['ip', 'netns', 'list'], capture_output=True,
                                             text=True, check=True).stdout.split()
             if name.startswith(f'pneu-{tag}-')]
    links = subprocess.run(['ip', '-o', 'link'], capture_output=True, text=True,
                           check=True).stdout
    found += [line for line in links.splitlines() if 'pneu0' in line]
    found += [f'process {pid}' for pid in list(pids) + children(os.getpid())
              if pathlib.Path(f'/proc/{pid}').exists() and _state(pid) != 'Z']
    return found


def children(parent):
    """Return the pneu_teleop processes (nodes, relay) whose parent is ``parent``."""
    found = []
    for pid in filter(str.isdigit, os.listdir('/proc')):
        try:
            command = pathlib.Path(f'/proc/{pid}/cmdline').read_bytes()
            status = pathlib.Path(f'/proc/{pid}/status').read_text()
        except OSError:
            continue
        if b'-m\0pneu_teleop.' in command and f'PPid:\t{parent}\n' in status:
            found.append(int(pid))
    return found


def _state(pid):
    try:
        return pathlib.Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except OSError:
        return 'gone'


def test_require_net_admin_reads_the_effective_capabilities(tmp_path):
    status = tmp_path / 'status'
    status.write_text('Name:\tx\nCapEff:\t000001ffffffffff\n')
    require_net_admin(status)  # bit 12 set: no refusal
    status.write_text('Name:\tx\nCapEff:\t0000000000000000\n')
    with pytest.raises(NetAdminRequired, match='needs root \\(CAP_NET_ADMIN\\)'):
        require_net_admin(status)


@ROOT_ONLY
def test_run_on_two_hosts_refuses_without_net_admin():
    command = ['setpriv', '--bounding-set=-net_admin', '--inh-caps=-net_admin', sys.executable,
               '-m', 'pneu_teleop', 'run', str(TELEOP), '--hosts', 'master,slave']
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stderr.splitlines() == [
        'pneu-teleop: error: --hosts needs root (CAP_NET_ADMIN) to create network namespaces;'
        ' run it as root']


@pytest.mark.graph
@pytest.mark.slow
@ROOT_ONLY
def test_two_host_run_records_every_topic_and_leaves_nothing(tmp_path):
    scenario = load_scenario(TELEOP, [REALTIME])
    layout = HostsLayout(link=parse_link('delay=5ms,jitter=1ms'), controller_on='slave')
    run = run_graph(scenario, duration=2.5, log_dir=tmp_path / 'logs',
                    record=tmp_path / 'bag', hosts=layout)
    assert not run.deaths
    topics = run.bag_report['timing']['topics']
    assert set(TOPICS.values()) <= set(topics)
    for topic in TOPICS.values():
        assert topics[topic]['sequence_gaps'] == 0, (topic, topics[topic])
    assert run.link['hosts'] == {'master_reference': 'master', 'controller': 'slave',
                                 'plant_simulator': 'slave', 'force_reflector': 'slave',
                                 'recorder': 'slave'}
    relay = run.link['relay']
    # the reference crossed the link, held for its delay; nothing was dropped
    assert relay['master_to_slave']['passed'] > 2000
    assert relay['master_to_slave']['dropped'] == 0
    assert relay['master_to_slave']['delay_p50_ms'] >= 5.0
    assert left_behind(os.getpid()) == []


@ROOT_ONLY
def test_an_exception_inside_two_hosts_leaves_nothing():
    tag = f'{os.getpid()}x'
    with pytest.raises(ZeroDivisionError):
        with two_hosts('delay=1ms', tag=tag) as hosts:
            sleeper = hosts.run_in('slave', ['sleep', '30'])
            assert leftovers(tag)  # the namespaces, and the sleeper in one
            1 / 0
    assert sleeper.returncode == -signal.SIGKILL
    assert leftovers(tag) == [] and left_behind(tag) == []


ECHO = """
import socket, sys
server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
server.bind(('192.0.2.2', 9999))
while True:
    data, peer = server.recvfrom(100)
    server.sendto(data, peer)
"""
PING = """
import socket, sys
client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
client.settimeout(float(sys.argv[1]))
answered = 0
for _ in range(int(sys.argv[2])):
    client.sendto(b'ping', ('192.0.2.2', 9999))
    try:
        answered += client.recv(100) == b'ping'
    except TimeoutError:
        pass
print(answered)
"""


@ROOT_ONLY
def test_a_requested_partition_drops_everything_then_heals():
    with two_hosts('delay=2ms', tag=f'{os.getpid()}p') as hosts:
        hosts.start()
        hosts.run_in('slave', [sys.executable, '-c', ECHO])

        def pings(count, timeout=0.2):
            done = subprocess.run(hosts.command_in('master', [
                sys.executable, '-c', PING, str(timeout), str(count)]), capture_output=True,
                text=True, check=True, timeout=30)
            return int(done.stdout)
        wait_until(lambda: pings(1) == 1, 10.0, 'the echo server')
        hosts.partition(1.5)
        assert pings(3) == 0   # 3 x 0.2 s, within the partition
        wait_until(lambda: pings(1) == 1, 5.0, 'the link healed')
        stats = hosts.stats()
    assert stats['master_to_slave']['dropped_by']['partition'] >= 3
    assert hosts.final['master_to_slave']['passed'] >= 2
    # one way: at least the configured 2 ms
    assert hosts.final['master_to_slave']['delay_p50_ms'] >= 2.0


def _start_cli(tmp_path, domain):
    command = [sys.executable, '-m', 'pneu_teleop', 'run', str(TELEOP), '--duration', '30',
               '--hosts', 'master,slave', '--link', 'delay=2ms', '--logs', str(tmp_path),
               '--set', REALTIME, '--json']
    errors = open(tmp_path / 'run.stderr', 'w')
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    with errors:
        run = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=errors,
                               text=True, env=env)
    wait_until(log_says(tmp_path / 'run.stderr', RUNNING), 60.0, 'the two-host run')
    return run


def _relay_of(pids):
    return next(pid for pid in pids
                if b'pneu_teleop.link_relay' in pathlib.Path(f'/proc/{pid}/cmdline').read_bytes())


@pytest.mark.graph
@pytest.mark.slow
@ROOT_ONLY
@pytest.mark.parametrize('how', ['relay killed', 'ctrl-c', 'run killed'])
def test_a_killed_relay_ctrl_c_or_a_killed_run_leaves_nothing(tmp_path, how):
    domain = int(os.environ['ROS_DOMAIN_ID']) + 40 + ['relay killed', 'ctrl-c'].index(how) \
        if how != 'run killed' else int(os.environ['ROS_DOMAIN_ID']) + 42
    run = _start_cli(tmp_path, domain)
    pids = children(run.pid)
    try:
        assert len(pids) == 5  # the relay and four nodes
        if how == 'ctrl-c':
            run.send_signal(signal.SIGINT)
        elif how == 'relay killed':
            os.kill(_relay_of(pids), signal.SIGKILL)
        else:
            run.kill()  # no way out for the run: the relay, whose stdin closes, cleans up
        output, _ = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            run.kill()
            run.communicate()
    errors = (tmp_path / 'run.stderr').read_text()
    if how == 'ctrl-c':
        assert run.returncode == 130 and 'interrupted' in errors
    elif how == 'relay killed':
        assert run.returncode == 1, errors
        assert 'the link relay exited with code -9: the link is gone' in errors
        assert output == ''
    wait_until(lambda: left_behind(run.pid, pids) == [], 10.0, 'nothing left')
