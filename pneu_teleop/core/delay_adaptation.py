"""
The controller's delay adaptation: estimate the input delay, warn, and let N follow it.

``delay_adaptation``:

- ``off``: nothing runs (N = ``delay_steps``, as before);
- ``monitor``: the estimator runs and is published; when the estimate differs from N by
  more than ``0.5 + delay_hysteresis`` samples for longer than ``delay_mismatch_time``,
  :attr:`DelayAdaptation.mismatch` is set (the node warns on ``/diagnostics``);
- ``follow``: as ``monitor``, and N becomes the rounded estimate, within ``[delay_min,
  delay_max]``, once the estimate has been more than ``0.5 + delay_hysteresis`` from N,
  tracking (not holding for lack of excitation or confidence) and of one rounded value for
  ``delay_confirm_time``. The band is the hysteresis in value (an estimate that hovers
  around a half sample never toggles N), the confirmation the hysteresis in time (the
  one-sample jump of the measured force at a change of the true delay can make a wrong lag
  fit a window for a few samples).

This is the discrete counterpart of delay-adaptive predictor feedback (Bekiaris-Liberis and
Krstic 2013, "Nonlinear control under nonconstant delays", SIAM; Karafyllis and Krstic
2017 for the sampled predictor): the predictor integrates the model over the estimated
delay with the inputs in flight, and the controller's command history already holds
``delay_max`` of them, so a new N needs no new data. The change itself is made bumpless by
the controller (:mod:`pneu_teleop.core.controllers`), and the advisory stability condition
``c1 < 1 / (3 N T)`` is checked again for the new N (:attr:`DelayAdaptation.events`).
"""

import collections

from pneu_teleop.core.delay_estimation import DelayEstimator, position_measurement, TRACKING
from pneu_teleop.core.stability import stability_advisories

MAX_EVENTS = 100


class DelayAdaptation:
    """
    The estimator and the follow/monitor decisions of one controller (scalar).

    :param config: the controller's :class:`~pneu_teleop.core.node_configs.ControllerConfig`
        (``delay_adaptation`` not ``off``)
    """

    def __init__(self, config):
        self.config = config
        window = max(3, round(config.delay_window / config.sample_period))
        self.estimator = DelayEstimator(config.delay_min, config.delay_max, window,
                                        config.delay_steps, config.delay_excitation,
                                        config.delay_min_confidence)
        self.mismatch_samples = 0
        self.mismatch = False
        self.changes = 0
        # (kind, message): 'change', 'advisory', 'mismatch'; the node drains them (bounded,
        # for runs where nobody does)
        self.events = collections.deque(maxlen=MAX_EVENTS)
        self._x2_previous = 0.0
        self._candidate = config.delay_steps  # the rounded estimate of the last sample
        self._confirmed = 0  # samples it has been the same, tracking and off N

    def configure(self, config) -> None:
        """
        Take new settings; the estimator's window and history carry over.

        :param config: the new controller configuration (same delay_min, delay_max,
            delay_window, delay_source: those are read-only)
        """
        self.config = config
        self.estimator.min_confidence = config.delay_min_confidence
        excitation = config.delay_excitation
        self.estimator.excitation_sq = excitation * excitation * self.estimator.window

    def measurement(self, x2: float, effort: float, force_previous: float) -> float:
        """
        Return z_k from the configured source.

        :param x2: x2_k (m/s)
        :param effort: the state's effort, A u_applied over the last sample (N)
        :param force_previous: the disturbance estimate published at sample k - 1 (N)
        :returns: z_k (N)
        """
        config = self.config
        if config.delay_source == 'force':
            value = effort
        else:
            value = position_measurement(config.mass, config.damping, config.sample_period,
                                         x2, self._x2_previous, force_previous)
        self._x2_previous = x2
        return value

    def step(self, k: int, z: float, steps: int) -> int | None:
        """
        Update the estimate with z_k; decide the N to use from sample k on.

        :param k: the sample index (for the messages)
        :param z: z_k, from :meth:`measurement`
        :param steps: the N in use
        :returns: the new N, or ``None`` to keep it
        """
        estimator = self.estimator
        estimator.update(z)
        config = self.config
        estimate = estimator.estimate
        band = 0.5 + config.delay_hysteresis
        off = abs(estimate - steps) > band
        self._watch(k, off, steps)
        candidate = min(max(int(round(estimate)), config.delay_min), config.delay_max)
        if off and estimator.holding == TRACKING and candidate == self._candidate:
            self._confirmed += 1
        else:
            self._confirmed = 0
        self._candidate = candidate
        if config.delay_adaptation != 'follow' or not off or \
                self._confirmed * config.sample_period < config.delay_confirm_time:
            return None
        new = candidate
        if new == steps:
            return None
        self.changes += 1
        self.events.append(('change', f'delay: N {steps} -> {new} at sample {k} (estimate '
                                      f'{estimate:.2f}, confidence '
                                      f'{estimator.confidence:.2f})'))
        for advisory in stability_advisories(config.c1, new, config.sample_period):
            self.events.append(('advisory', f'delay: N = {new}: {advisory}'))
        self.mismatch_samples = 0
        return new

    def _watch(self, k, off, steps):
        config = self.config
        self.mismatch_samples = self.mismatch_samples + 1 if off else 0
        was = self.mismatch
        self.mismatch = self.mismatch_samples * config.sample_period > \
            config.delay_mismatch_time
        if self.mismatch and not was:
            self.events.append(('mismatch', f'delay: estimate {self.estimator.estimate:.2f} '
                                            f'differs from N = {steps} for more than '
                                            f'{config.delay_mismatch_time:g} s (sample {k})'))

    def push_command(self, difference: float) -> None:
        """
        Record du_k = u_k - u_{k-1} of the command just issued.

        :param difference: the change (Pa)
        """
        self.estimator.push_command(difference)

    def drain_events(self) -> list[tuple[str, str]]:
        """
        Return and forget the events since the last call.

        :returns: a list of (kind, message)
        """
        events = list(self.events)
        self.events.clear()
        return events
