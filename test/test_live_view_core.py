"""The live view's pure decisions: decimation by receive time and the address rule."""

from pneu_teleop.core.config import resolve_values
from pneu_teleop.core.errors import ConfigError
from pneu_teleop.core.live_view import check_address, Decimator
from pneu_teleop.core.node_configs import live_view_config
from pneu_teleop.core.parameters import PANEL_PARAMETERS, VIEW_ROLES
import pytest

MS = 1_000_000


def _sent(decimator, times_ns):
    return [t for t in times_ns if decimator.accept(t)]


def test_one_kilohertz_in_gives_exactly_view_rate_out():
    # 1 kHz for 1 s at 100 Hz: one message every 10 ms of the grid, 100 in all
    sent = _sent(Decimator(100.0), [k * MS for k in range(1000)])
    assert len(sent) == 100
    assert sent[:3] == [0, 10 * MS, 20 * MS]


def test_the_grid_absorbs_jitter_without_drift():
    # each arrival 0.4 ms late or early in turn: still 100 of 1000, never two in 5 ms
    times = [k * MS + (400_000 if k % 2 else -400_000) for k in range(1, 1001)]
    sent = _sent(Decimator(100.0), times)
    assert len(sent) == 100
    assert min(b - a for a, b in zip(sent, sent[1:])) > 5 * MS


def test_after_a_gap_the_grid_restarts_without_a_burst():
    decimator = Decimator(100.0)
    assert decimator.accept(0)
    assert decimator.accept(500 * MS)            # 0.5 s later: sent, the grid restarts
    assert not decimator.accept(501 * MS)        # no catching up on the missed ones
    assert decimator.accept(510 * MS)


def test_zero_is_every_message_and_rates_change_live():
    decimator = Decimator(0.0)
    assert all(decimator.accept(k * MS) for k in range(50))
    decimator.set_rate(10.0)
    assert len(_sent(decimator, [k * MS for k in range(50, 1050)])) == 10


@pytest.mark.parametrize('host,cert,key,insecure', [
    ('127.0.0.1', '', '', False), ('localhost', '', '', False), ('::1', '', '', False),
    ('0.0.0.0', 'c.pem', 'k.pem', False), ('192.168.1.5', '', '', True)])
def test_allowed_addresses(host, cert, key, insecure):
    check_address(host, cert, key, insecure)


def test_another_address_needs_tls_or_insecure_in_one_line():
    with pytest.raises(ConfigError) as error:
        check_address('0.0.0.0', '', '', False)
    message = str(error.value)
    assert '\n' not in message and message.startswith('live_view.host:')
    assert 'TLS' in message and 'insecure' in message


def test_a_certificate_needs_its_key():
    with pytest.raises(ConfigError, match='tls_cert and tls_key go together'):
        check_address('0.0.0.0', 'c.pem', '', False)


def test_defaults_from_the_table():
    config = live_view_config(resolve_values({'live_view': {}}, 'x')['live_view'])
    assert (config.host, config.port) == ('127.0.0.1', 8765)
    assert config.view_rates == VIEW_ROLES
    assert config.view_rates['state'] == 100.0 and config.view_rates['diagnostics'] == 0.0
    assert config.panel_parameters == PANEL_PARAMETERS
    assert config.nodes == ('master_reference', 'plant_simulator', 'controller',
                            'force_reflector')


def test_run_view_refuses_another_address_without_tls_in_one_line(capsys):
    from pneu_teleop.cli import main
    code = main(['run', 'config/teleop.yaml', '--view', '--view-host', '0.0.0.0'])
    error = capsys.readouterr().err
    assert code == 2 and error.count('\n') == 1
    assert 'live_view.host' in error and '--view' not in error.split(':')[0]
