"""
The slave controller: one small interface for the four laws of the paper.

``Controller.compute(x1, x2, refs)`` takes the state x(t_k) and the reference window
r(t_k + i T), i = 0..N, and returns u_k. It keeps the history of issued commands (for the
``issued`` predictor and for the estimator's y_1 = u_{k-N}) and the I&I state d_hat.

The estimator (DESIGN section 5.3) runs in every mode, so the published estimate is live
even when the law does not use it. It is updated with the input the controller believes is
acting now: u_k in ``baseline`` and ``adaptive`` (Eq. 16 knows no delay), u_{k-N} in the
predictive modes.

Changes (``configure``) are applied at the start of the next ``compute``, never inside one.
A change of mode or of any parameter is bumpless: the command history and d_hat carry over,
and the difference between the old and the new law's command at the switching sample is
added to the new law's output and decays with the time constant ``mode_switch_blend``
(0 switches hard). A parameter change never resets the estimator.

With ``delay_adaptation`` on (:mod:`pneu_teleop.core.delay_adaptation`), ``compute`` also
takes the state's effort; the delay estimator is updated first, and in ``follow`` a new N
goes through the same bumpless switch before u_k is computed. A later ``configure`` that
leaves ``delay_steps`` as it was keeps the N that follow found.
"""

import dataclasses
import math
from typing import Callable, Sequence

from pneu_teleop.core.control_laws import (
    clamp, command, disturbance_estimate, estimator_update, PREDICTIVE_MODES)
from pneu_teleop.core.delay_adaptation import DelayAdaptation
from pneu_teleop.core.node_configs import ControllerConfig
from pneu_teleop.core.parameters import MAX_DELAY_STEPS

# A blend offset below this (Pa) is dropped, so the output is the pure law again.
BLEND_FLOOR = 1e-9


def saturation(low: float, high: float) -> Callable[[object, float], float]:
    """
    Return the pressure saturation as a function ``saturate(gains, value)``.

    It is :func:`~pneu_teleop.core.control_laws.clamp`, or the identity when unbounded
    (which clamp then is too, bit for bit: this only saves the comparisons).

    :param low: pressure_min (Pa)
    :param high: pressure_max (Pa)
    :returns: a function of the gains and one float
    """
    if low == -math.inf and high == math.inf:
        return _identity
    return clamp


def _identity(gains, value):
    return value


class Controller:
    """
    The adaptive-predictive slave controller (scalar; one sample per call).

    :param config: a :class:`~pneu_teleop.core.node_configs.ControllerConfig`
    """

    def __init__(self, config):
        self.config = config
        self.user_config = config  # as configured: delay_steps is N unless follow moves it
        self._pending = None
        self._setup(config)
        self.reset()

    def _setup(self, config):
        self.config = config
        self._saturate = saturation(config.pressure_min, config.pressure_max)
        blend = config.mode_switch_blend
        self._decay = math.exp(-config.sample_period / blend) if blend > 0.0 else 0.0

    def reset(self) -> None:
        """Forget all history: d_hat = 0, commands issued before now are 0, N as configured."""
        self._setup(self.user_config)
        self.d_hat = 0.0
        self.estimate = 0.0
        self._blend = 0.0
        self._history = [0.0] * MAX_DELAY_STEPS
        self.samples = 0
        self.adaptation = None if self.config.delay_adaptation == 'off' else \
            DelayAdaptation(self.config)

    def configure(self, config: ControllerConfig) -> None:
        """
        Schedule a new configuration, applied bumplessly at the next :meth:`compute`.

        :param config: the new :class:`~pneu_teleop.core.node_configs.ControllerConfig`
        """
        self._pending = config

    @property
    def last_command(self) -> float:
        """Return the last issued command u_{k-1} (0 before the first)."""
        return self._history[-1]

    def _following(self, new):
        """Return the configuration to switch to: follow keeps the N it found."""
        user, self.user_config = self.user_config, new
        if new.delay_adaptation == 'off':
            self.adaptation = None
        elif self.adaptation is None or new.delay_source != user.delay_source:
            self.adaptation = DelayAdaptation(new)
        else:
            self.adaptation.configure(new)
        if new.delay_adaptation == 'follow' and new.delay_steps == user.delay_steps:
            return dataclasses.replace(new, delay_steps=self.config.delay_steps)
        return new

    def _switch(self, new, x1, x2, refs):
        """Change the configuration bumplessly: the old law's command is blended out."""
        if new == self.config:
            return
        before = self._law(self.config, x1, x2, refs)
        self._setup(new)
        self._blend += before - self._law(new, x1, x2, refs)
        if self._decay == 0.0:
            self._blend = 0.0

    @property
    def delay_in_use(self) -> int:
        """Return the N the predictor uses now."""
        return self.config.delay_steps

    def _law(self, config, x1, x2, refs):
        steps = config.delay_steps
        issued = None
        if config.predictor_inputs == 'issued' and steps > 0:
            issued = self._history[-steps:]
        return command(config, config.mode, steps, x1, x2, self.d_hat, refs, issued,
                       self._saturate)

    def compute(self, x1: float, x2: float, refs: Sequence[Sequence[float]],
                effort: float = 0.0) -> float:
        """
        Compute u_k from x(t_k) and the reference window; update the estimators.

        With ``delay_adaptation`` on, the delay estimator takes this sample's measurement
        first, and in ``follow`` a new N applies from this sample on, bumplessly.

        :param x1: position x1(t_k) (m)
        :param x2: rate x2(t_k) (m/s)
        :param refs: (x1D, x2D, x3D) sequences for t_k, t_k + T, ...; the last point is
            held beyond the end
        :param effort: the state's effort, A u_applied over the last sample (N); 0 when
            the state has none
        :returns: u_k (Pa), within [pressure_min, pressure_max]
        """
        if self._pending is not None:
            new, self._pending = self._pending, None
            self._switch(self._following(new), x1, x2, refs)
        adaptation = self.adaptation
        if adaptation is not None:
            z = adaptation.measurement(x2, effort, self.estimate)
            steps = adaptation.step(self.samples, z, self.config.delay_steps)
            if steps is not None:
                self._switch(dataclasses.replace(self.config, delay_steps=steps), x1, x2, refs)
        config = self.config
        pressure = self._law(config, x1, x2, refs)
        if self._blend != 0.0:
            pressure = self._saturate(config, pressure + self._blend)
            self._blend *= self._decay
            if abs(self._blend) < BLEND_FLOOR:
                self._blend = 0.0
        self.estimate = disturbance_estimate(config, self.d_hat, x2)
        steps = config.delay_steps
        acting = self._history[-steps] if config.mode in PREDICTIVE_MODES and steps > 0 \
            else pressure
        self.d_hat = estimator_update(config, acting, self.d_hat, x2)
        history = self._history
        if adaptation is not None:
            adaptation.push_command(pressure - history[-1])
        self.samples += 1
        history.append(pressure)
        if len(history) > 2 * MAX_DELAY_STEPS:
            del history[:-MAX_DELAY_STEPS]
        return pressure
