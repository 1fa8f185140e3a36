"""
Figures of runs (matplotlib, rendered off-screen to PNG).

Colours follow the paper's figures: reference dashed red, the main controller solid blue,
variants dotted black and dash-dot magenta, the failing comparison green.
"""

import numpy as np

REFERENCE_STYLE = {'color': 'tab:red', 'linestyle': '--', 'linewidth': 1.2}
STYLES = (
    {'color': 'tab:blue', 'linestyle': '-', 'linewidth': 1.4},
    {'color': 'black', 'linestyle': ':', 'linewidth': 1.4},
    {'color': 'm', 'linestyle': '-.', 'linewidth': 1.2},
    {'color': 'tab:green', 'linestyle': '-', 'linewidth': 1.2},
    {'color': 'tab:orange', 'linestyle': '--', 'linewidth': 1.2},
)


def _pyplot():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _truncated(values, limit):
    """Cut a diverging signal where it first leaves +-limit, so stable curves stay readable."""
    values = np.array(values, dtype=float)
    outside = ~(np.abs(values) <= limit)
    if outside.any():
        values[np.argmax(outside):] = np.nan
    return values


def _save(plt, fig, path, title):
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_run(trajectories, path, title='', feedback=None):
    """
    Plot one run: position and reference, tracking error, pressure, force and estimate.

    :param trajectories: a :class:`~pneu_teleop.core.simulation.Trajectories`
    :param path: the PNG to write
    :param title: the figure title
    :param feedback: ``None``, or (label, target, reflected) for a fifth panel: the force
        reflected to the master beside what it should be

    With the delay estimate recorded (``delay_adaptation`` on) a last panel shows the delay:
    the true one where known, the estimate and the N in use.
    """
    plt = _pyplot()
    t = trajectories.time
    delay_panel = trajectories.delay_estimate is not None
    panels = 4 + (feedback is not None) + delay_panel
    fig, axes = plt.subplots(panels, 1, figsize=(8, 2.2 * panels + 0.5), sharex=True)
    axes[0].plot(t, trajectories.x1_ref * 1e3, label='reference x1D', **REFERENCE_STYLE)
    axes[0].plot(t, trajectories.x1 * 1e3, label='position x1', **STYLES[0])
    axes[0].set_ylabel('position (mm)')
    axes[1].plot(t, (trajectories.x1_ref - trajectories.x1) * 1e3, **STYLES[0])
    axes[1].set_ylabel('error x1D - x1 (mm)')
    axes[2].plot(t, trajectories.command, label='issued u_k', **STYLES[0])
    axes[2].plot(t, trajectories.applied, label='applied', **STYLES[2])
    axes[2].set_ylabel('pressure (Pa)')
    axes[3].plot(t, trajectories.disturbance, label='disturbance d', **REFERENCE_STYLE)
    axes[3].plot(t, trajectories.estimate, label='estimate', **STYLES[0])
    axes[3].set_ylabel('force (N)')
    if feedback is not None:
        label, target, reflected = feedback
        axes[4].plot(t, target, label=label, **REFERENCE_STYLE)
        axes[4].plot(t, reflected, label='reflected to the master', **STYLES[0])
        axes[4].set_ylabel('feedback (N)')
    if delay_panel:
        _delay_panel(axes[-1], trajectories)
    axes[-1].set_xlabel('time (s)')
    for axis in axes:
        axis.grid(True, alpha=0.3)
        if axis.get_legend_handles_labels()[0]:
            axis.legend(loc='best', fontsize=8)
    _save(plt, fig, path, title)


def _delay_panel(axis, trajectories):
    t = trajectories.time
    if np.any(np.isfinite(trajectories.delay)):
        axis.plot(t, trajectories.delay, label='true delay D', **REFERENCE_STYLE)
    axis.plot(t, trajectories.delay_estimate, label='estimate', **STYLES[0])
    axis.plot(t, trajectories.delay_in_use, label='N in use', **STYLES[2])
    axis.set_ylabel('delay (samples)')


def plot_comparison(panels, path, title=''):
    """
    Plot several runs side by side, as the paper's figures do.

    :param panels: a list of panels; each a dict with ``title``, ``signal`` (``x1`` or
        ``estimate``), ``reference`` (``x1_ref``, ``disturbance`` or ``None``: which
        signal of the first run to draw dashed red) and ``runs``, a list of
        (label, trajectories)
    :param path: the PNG to write
    :param title: the figure title
    """
    plt = _pyplot()
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 3.4 * len(panels)), squeeze=False)
    for axis, panel in zip(axes[:, 0], panels):
        runs = panel['runs']
        scale = 1e3 if panel['signal'] == 'x1' else 1.0
        first = runs[0][1]
        limit = 1.0
        if panel.get('reference'):
            ref = getattr(first, panel['reference']) * scale
            limit = 3.0 * max(float(np.max(np.abs(ref))), 1e-9)
            label = 'reference' if panel['reference'] == 'x1_ref' else 'true disturbance d'
            axis.plot(first.time, ref, label=label, **REFERENCE_STYLE)
        for (label, run), style in zip(runs, STYLES):
            axis.plot(run.time, _truncated(getattr(run, panel['signal']) * scale, limit),
                      label=label, **style)
        axis.set_title(panel['title'], fontsize=10)
        axis.set_ylabel('position (mm)' if panel['signal'] == 'x1' else 'force (N)')
        axis.set_xlabel('time (s)')
        axis.grid(True, alpha=0.3)
        axis.legend(loc='best', fontsize=8)
    _save(plt, fig, path, title)


def plot_bag(run, scenario, path, title=''):
    """
    Plot a recorded run: the five panels a control engineer reads first.

    Reference and position; tracking error; pressure command, issued and applied (the
    plant's effort / A); the measured disturbance and its estimate; the reflected force
    beside ``force_scale`` times its input.

    :param run: a :class:`~pneu_teleop.runs.GraphRun`, as from ``analyze``
    :param scenario: its scenario (the reflector's scale and source)
    :param path: the PNG to write
    :param title: the figure title
    """
    reflector = scenario.reflector
    source = run.estimate if reflector.source == 'estimate' else run.force
    plot_run(run.trajectories(), path, title, feedback=(
        f'{reflector.force_scale:g} x {reflector.source}', reflector.force_scale * source,
        run.feedback))


def plot_tuning(problem, before, best, path):
    """
    Plot a tuning run: responses before and after, and the score against candidates.

    Each scenario's response on the set's first and last plant, then the score of every
    candidate with the best so far.

    :param problem: the :class:`~pneu_teleop.core.tuning_problem.TuningProblem`, searched
    :param before: the :class:`~pneu_teleop.core.tuning.Evaluation` of the starting gains
    :param best: that of the tuned gains
    :param path: the PNG to write
    """
    from pneu_teleop.core.config import with_overrides
    from pneu_teleop.core.simulation import simulate
    plt = _pyplot()
    kinds = problem.kinds
    fig, axes = plt.subplots(1, len(kinds) + 1, figsize=(5 * (len(kinds) + 1), 4))
    plants = [0, len(problem.plants) - 1] if len(problem.plants) > 1 else [0]
    for axis, kind in zip(axes, kinds):
        for plant_index, style in zip(plants, (STYLES[0], STYLES[2])):
            cases = [c for i, c in enumerate(problem.cases)
                     if i // len(kinds) == plant_index and c.reference.trajectory == kind]
            name = ' '.join(problem.plants[plant_index]) or 'nominal plant'
            for label, evaluation, line in (('tuned', best, style), ('before', before,
                                                                     STYLES[1])):
                if not evaluation.simulated:
                    continue
                run = simulate(with_overrides(cases[0], [
                    f'controller.{k}={v!r}' for k, v in evaluation.values.items()]))
                axis.plot(run.trajectories.time, _truncated(run.trajectories.x1 * 1e3, 1e3),
                          label=f'{label}, {name}', **line)
        axis.plot(run.trajectories.time, run.trajectories.x1_ref * 1e3, label='reference',
                  **REFERENCE_STYLE)
        axis.set_xlabel('t (s)')
        axis.set_ylabel('x1 (mm)')
        axis.set_title(kind)
        axis.legend(fontsize=6)
    scores = np.array([e.score for e in problem.history])
    evaluations = np.arange(1, scores.size + 1)
    shown = np.where(np.isfinite(scores), scores, np.nan)
    axes[-1].semilogy(evaluations, shown, '.', color='0.6', label='candidate')
    axes[-1].semilogy(evaluations, np.minimum.accumulate(np.nan_to_num(shown, nan=np.inf)),
                      label='best so far', **STYLES[0])
    axes[-1].set_xlabel('candidates')
    axes[-1].set_ylabel('score (objective; > 1e6: spec missed)')
    axes[-1].legend(fontsize=7)
    _save(plt, fig, path, 'pneu-teleop tune')
