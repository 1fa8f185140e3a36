"""The pneu-teleop command: simulate, sweep, paper, params; exit codes and output formats."""

import csv
import io
import json
import pathlib
import subprocess
import sys

from pneu_teleop.cli import main
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
STEP = str(ROOT / 'config' / 'paper' / 'baseline_step.yaml')
SHORT = ['--set', 'master_reference.duration=1.0']


def run(argv):
    out = io.StringIO()
    code = main(argv, out=out)
    return code, out.getvalue()


def test_simulate_json_has_every_metric():
    code, text = run(['simulate', STEP, '--json'])
    assert code == 0
    metrics = json.loads(text)['metrics']
    for name in ('stable', 'rmse_mm', 'max_abs_error_mm', 'steady_state_error_mm',
                 'rise_time_s', 'settling_time_s', 'overshoot_pct'):
        assert name in metrics
    assert metrics['stable'] is True and metrics['rise_time_s'] < 0.15


def test_simulate_writes_csv_and_plot(tmp_path):
    csv_path, png_path = tmp_path / 'run.csv', tmp_path / 'run.png'
    code, text = run(['simulate', STEP, *SHORT, '--csv', str(csv_path), '--plot', str(png_path)])
    assert code == 0 and 'rmse_mm' in text
    rows = list(csv.reader(csv_path.open()))
    assert rows[0][:4] == ['time [s]', 'x1_ref [m]', 'x2_ref [m/s]', 'x1 [m]']
    assert len(rows) == 1 + 1000
    assert png_path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_unstable_run_gives_null_metrics():
    code, text = run(['simulate', str(ROOT / 'config' / 'paper' / 'adaptive_predictive_step.yaml'),
                      '--set', 'controller.mode=adaptive', '--json'])
    metrics = json.loads(text)['metrics']
    assert code == 0 and metrics['stable'] is False and metrics['rmse_mm'] is None


def test_sweep_json_lists_every_combination():
    code, text = run(['sweep', STEP, *SHORT, '--grid', 'controller.c1=15,25',
                      '--grid', 'controller.c2=20.0,40.0', '--json', '--workers', '1'])
    assert code == 0
    rows = json.loads(text)
    assert [row['params'] for row in rows] == [
        {'controller.c1': 15, 'controller.c2': 20.0}, {'controller.c1': 15, 'controller.c2': 40.0},
        {'controller.c1': 25, 'controller.c2': 20.0}, {'controller.c1': 25, 'controller.c2': 40.0}]
    rise = [row['metrics']['rise_time_s'] for row in rows]
    assert rise[3] < rise[0]  # larger gains, faster rise


def test_errors_are_one_line_on_stderr_with_a_nonzero_exit(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('controller:\n  ros__parameters:\n    c2: 2000.0\n')
    result = subprocess.run([sys.executable, '-m', 'pneu_teleop', 'simulate', str(bad)],
                            capture_output=True, text=True, cwd=ROOT)
    assert result.returncode == 2
    assert result.stdout == ''
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and 'c2 T < 1' in lines[0] and str(bad) in lines[0]
    missing = subprocess.run([sys.executable, '-m', 'pneu_teleop', 'simulate', 'nope.yaml'],
                             capture_output=True, text=True, cwd=ROOT)
    assert missing.returncode == 2 and 'cannot read scenario file' in missing.stderr


def test_params_prints_the_reference():
    code, text = run(['params'])
    assert code == 0 and '| `c1` | double | `25.0` | 1/s |' in text


@pytest.mark.slow
def test_paper_writes_table_and_figures(tmp_path):
    code, text = run(['paper', '--out', str(tmp_path), '--workers', '2'])
    assert code == 0
    assert 'Table 2' in text and 'closest' in text
    names = {p.name for p in tmp_path.iterdir()}
    for figure in ('fig3_baseline', 'fig4_adaptive_step', 'fig5_adaptive_ramp',
                   'fig6_predictive', 'fig7_adaptive_predictive_step',
                   'fig8_adaptive_predictive_ramp', 'fig9_robustness'):
        assert f'{figure}.png' in names
    summary = json.loads((tmp_path / 'paper.json').read_text())
    assert summary['table2']['baseline_step']['rise_time_s'] < 0.15
