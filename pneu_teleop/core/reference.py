"""
Scripted master trajectories and their preview windows (DESIGN section 5.1).

Every trajectory is 0 before ``start_time`` (t0). From t0 on:

- ``step``: x1D = amplitude, x2D = x3D = 0 (no shaping);
- ``ramp``: x1D = velocity (t - t0), x2D = velocity, x3D = 0, to the end of the run;
- ``sine``: x1D = a sin(w (t - t0)), x2D = a w cos(.), x3D = -a w^2 sin(.), w = 2 pi f;
- ``hold``: x1D = x2D = x3D = 0 throughout (regulation against the disturbance);
- ``waypoints``: piecewise linear from (t0, 0 m) through (t0 + t_i, p_i), then holds the
  last position; x2D is the segment's slope, x3D = 0.

With ``feedforward: false``, x2D = x3D = 0 whatever the trajectory.

Sample k refers to t_k = k T; the window published at sample k holds the points for
k, k + 1, ..., k + preview_steps (DESIGN section 3, ``/master/reference``).
"""

import bisect
import math


class Reference:
    """
    A scripted reference trajectory.

    :param config: a :class:`~pneu_teleop.core.node_configs.ReferenceConfig`
    """

    def __init__(self, config):
        self.config = config
        self._period = config.sample_period
        self._kind = config.trajectory
        self._times = list(config.waypoint_times)
        self._positions = list(config.waypoint_positions)

    def at_sample(self, k: int) -> tuple[float, float, float]:
        """
        Evaluate the reference at sample k.

        :param k: sample index (t = k T)
        :returns: (x1D, x2D, x3D) in m, m/s, m/s^2
        """
        config = self.config
        t = k * self._period
        if t < config.start_time or self._kind == 'hold':
            return 0.0, 0.0, 0.0
        tau = t - config.start_time
        if self._kind == 'step':
            point = (config.amplitude, 0.0, 0.0)
        elif self._kind == 'ramp':
            point = (config.velocity * tau, config.velocity, 0.0)
        elif self._kind == 'sine':
            omega = 2.0 * math.pi * config.frequency
            phase = omega * tau
            point = (config.amplitude * math.sin(phase),
                     config.amplitude * omega * math.cos(phase),
                     -config.amplitude * omega * omega * math.sin(phase))
        else:
            point = self._waypoint(tau)
        if not config.feedforward:
            return point[0], 0.0, 0.0
        return point

    def _waypoint(self, tau):
        times, positions = self._times, self._positions
        index = bisect.bisect_right(times, tau)
        if index >= len(times):
            return positions[-1], 0.0, 0.0
        t_start = times[index - 1] if index > 0 else 0.0
        p_start = positions[index - 1] if index > 0 else 0.0
        slope = (positions[index] - p_start) / (times[index] - t_start)
        return p_start + slope * (tau - t_start), slope, 0.0

    def table(self, samples: int) -> tuple[list[float], list[float], list[float]]:
        """
        Tabulate the reference for samples 0 .. samples - 1.

        :param samples: how many samples
        :returns: three lists (x1D, x2D, x3D)
        """
        points = [self.at_sample(k) for k in range(samples)]
        return ([p[0] for p in points], [p[1] for p in points], [p[2] for p in points])

    def window(self, k: int, preview_steps: int) -> tuple[list[float], list[float], list[float]]:
        """
        Return the preview window published at sample k.

        :param k: sample index
        :param preview_steps: points ahead of k (the window has preview_steps + 1 points)
        :returns: three lists (x1D, x2D, x3D) for samples k .. k + preview_steps
        """
        points = [self.at_sample(k + i) for i in range(preview_steps + 1)]
        return ([p[0] for p in points], [p[1] for p in points], [p[2] for p in points])
