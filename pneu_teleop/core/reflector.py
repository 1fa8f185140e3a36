"""
Haptic force feedback (the ``force_reflector`` node's numerics).

Each sample the measured (or estimated) interaction force f goes through, in order:

1. scaling: ``y = force_scale f``;
2. a first-order low-pass filter, discretised exactly for a held input:
   ``s <- s + a (y - s)`` with ``a = 1 - exp(-2 pi f_c dt)``;
3. saturation to ``[-force_limit, force_limit]``;
4. a slew-rate limit: the output moves by at most ``rate_limit dt`` per step.

When the input is stale (older than ``timeout``) or absent, the target is 0: the feedback
fades to zero through the same filter and rate limit, never jumps. Non-finite inputs are
rejected by the caller and count as absent.
"""

import math

from pneu_teleop.core.node_configs import ReferenceConfig, ReflectorConfig


class ForceReflector:
    """
    Scale, filter, saturate and rate-limit a force for the operator.

    :param config: a :class:`~pneu_teleop.core.node_configs.ReflectorConfig`
    """

    def __init__(self, config):
        self.configure(config)
        self.reset()

    def configure(self, config: ReflectorConfig) -> None:
        """
        Apply new settings (the filter and output state carry over).

        :param config: a :class:`~pneu_teleop.core.node_configs.ReflectorConfig`
        """
        self.config = config

    def reset(self) -> None:
        """Return to zero output."""
        self.filtered = 0.0
        self.output = 0.0

    def step(self, force: float | None, dt: float) -> float:
        """
        Advance by dt with a new input.

        :param force: the interaction force (N), or ``None`` when stale: fade to zero
        :param dt: the time since the previous step (s)
        :returns: the force to render on the operator (N)
        """
        config = self.config
        target = 0.0 if force is None else config.force_scale * force
        alpha = 1.0 - math.exp(-2.0 * math.pi * config.cutoff_frequency * dt)
        self.filtered += alpha * (target - self.filtered)
        limit = config.force_limit
        bounded = min(max(self.filtered, -limit), limit)
        slew = config.rate_limit * dt
        self.output += min(max(bounded - self.output, -slew), slew)
        return self.output


class DeviceMapping:
    """
    Map a master device position to the slave reference (``trajectory: device``).

    ``x1D = clip(motion_scale (q - device_offset), workspace_min, workspace_max)``, then
    moved towards that target by at most ``velocity_limit T`` per sample; ``x2D`` is the
    resulting rate (with feed-forward) and ``x3D = 0``.

    :param config: the master's :class:`~pneu_teleop.core.node_configs.ReferenceConfig`
    """

    def __init__(self, config):
        self.configure(config)
        self.position = None

    def configure(self, config: ReferenceConfig) -> None:
        """
        Apply new settings.

        :param config: the master's :class:`~pneu_teleop.core.node_configs.ReferenceConfig`
        """
        device = config.device
        self.scale = device.motion_scale
        self.offset = device.offset
        self.low = device.workspace_min
        self.high = device.workspace_max
        self.max_step = device.velocity_limit * config.sample_period
        self.period = config.sample_period
        self.feedforward = config.feedforward

    def step(self, device_position: float | None) -> tuple[float, float, float]:
        """
        Advance one sample.

        :param device_position: the device position q, or ``None`` to hold
        :returns: (x1D, x2D, x3D)
        """
        if self.position is None:
            if device_position is None:
                return 0.0, 0.0, 0.0
            self.position = min(max(0.0, self.low), self.high)
        if device_position is None:
            return self.position, 0.0, 0.0
        target = min(max(self.scale * (device_position - self.offset), self.low), self.high)
        move = min(max(target - self.position, -self.max_step), self.max_step)
        self.position += move
        rate = move / self.period if self.feedforward else 0.0
        return self.position, rate, 0.0
