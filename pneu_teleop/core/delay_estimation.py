"""
Online estimation of the input delay D (samples) from the issued commands and a measurement.

Method: a least-squares lag search over a sliding window, evaluated for every candidate lag
L in ``[delay_min, delay_max]`` (Azaria and Hertz 1984, "Time delay estimation by
generalized cross correlation methods", IEEE Trans. ASSP 32(2); Chen, Benesty and Huang
2006, "Time delay estimation in room acoustic environments: an overview", EURASIP J.
Applied Signal Processing, the normalised cross-correlation and its peak interpolation).
At sample k the measurement z_k carries the pressure that acted over the last sample,
``u_{k-1-D}``; for each L the window's first differences are fitted as
``dz_j = g du_{j-1-L} + c`` (free gain g and offset c), and the lag with the smallest
normalised residual

    J(L) = 1 - rho(L)^2,  rho(L) = S_zu / sqrt(S_zz S_uu)  (centred sums over the window)

wins (minimising the least-squares residual is maximising the squared normalised
cross-correlation). Why these choices:

- first differences prewhiten the commands (a smooth command has a broad autocorrelation,
  its differences a narrow one: the peak is sharp), and remove a slowly varying offset
  (the disturbance, a sensor bias); the free gain g makes the search blind to the
  piston-area and sensor scale, and only a positive g (rho > 0) is accepted;
- the sums are updated incrementally (one product added, the one leaving the window
  subtracted, for all lags at once with numpy): a few vector operations per sample,
  whatever the window, instead of recomputing W x lags products (``scipy.signal.correlate``
  on every sample would cost that);
- ``J`` of the neighbours of the best lag refines it to a fraction of a sample (parabolic
  peak interpolation); the follow logic rounds it.

Sources of z:

- ``force``: the actuator force ``effort = A u_applied`` of ``/slave/joint_states``
  (a pressure sensor at the cylinder); no model is needed;
- ``position``: the Euler model (Eq. 2) with the controller's estimate F of the disturbance,
  ``z_k = m (x2_k - x2_{k-1}) / T + b x2_{k-1} + F_{k-1}``, which is ``A u_{k-1-D}``
  when the model holds: the one-step prediction of x2 for every candidate lag, compared
  with the measured x2 (the equation-error form of the model prediction).

Confidence: ``(J_2 - J_1) / max(J_2, 1e-6)`` with J_1 the best lag's normalised residual
and J_2 the best of the lags more than one sample away from it (a +-1 sample ambiguity is
within the lock tolerance, the neighbours of a sharp peak always come close): the gap,
relative to the second-best residual, in [0, 1]; 1 = the best lag explains the window far
better than any other, 0 = no preference. The floor keeps two fits that are both exact to
rounding (J = 0 and 1e-15, a periodic command) ambiguous rather than certain. (The plain
gap ``rho_1^2 - rho_2^2`` was tried: on the closed loop's smooth commands far lags also
correlate well; a right estimate's gap was 0.01-0.1, and with the random delay a wrong
one's reached 0.07, so no fixed threshold separates them.)

No excitation: when the centred variance of the command differences over the
window is below ``delay_excitation``^2 (constant or saturated commands, a pure ramp), or
the measurement does not vary, or the confidence is below ``delay_min_confidence``, the
estimate holds its last value and :attr:`DelayEstimator.holding` says why. It never jumps
on data without information.

Every operation is element-wise on numpy arrays whose first axis is the lag, so the same
class serves one controller (arrays of shape (lags,)) and the batch engine (shape (lags,
scenarios)), bit for bit alike (no reductions over the lag axis but ``argmin``).
"""

import numpy as np

# why the estimate holds (DelayEstimator.holding)
FILLING = 'filling'            # the window is not full yet
NO_EXCITATION = 'no_excitation'  # commands or measurement without variation
LOW_CONFIDENCE = 'low_confidence'  # the best lag is not clearly better than another
TRACKING = ''                  # the estimate follows the data

SOURCES = ('force', 'position')

# sums at or below this are "no variation" (they are >= 0 but for rounding)
FLOOR = 1e-300
# the smallest second-best residual the confidence is relative to
J_FLOOR = 1e-6


class DelayEstimator:
    """
    The sliding-window least-squares lag search (one estimator, or one per scenario).

    Cost per sample: the command side's sums over a window are the same for every lag, only
    shifted, so they are kept once per sample (scalars) and read for all lags as a slice;
    the one per-lag sum, the cross term S_zu, takes four vector operations. The sums are
    running sums (one term in, one out): deterministic, so lockstep and offline agree.

    :param delay_min: smallest candidate lag (samples)
    :param delay_max: largest candidate lag (samples)
    :param window: window length W (samples, >= 3)
    :param initial: the estimate before the first confident one (samples)
    :param excitation: minimum rms of the centred command differences (Pa per sample); a
        float, or (batch form) an array per scenario
    :param min_confidence: minimum confidence to update the estimate (float or array)
    :param scenarios: ``None`` (scalar form) or the number of scenarios (batch form)
    """

    def __init__(self, delay_min, delay_max, window, initial, excitation, min_confidence,
                 scenarios=None):
        self.delay_min, self.delay_max, self.window = delay_min, delay_max, window
        self.lags = delay_max - delay_min + 1
        self.excitation_sq = excitation * excitation * window
        self.min_confidence = min_confidence
        self.batch = scenarios is not None
        tail = (scenarios,) if self.batch else ()
        self.estimate = np.full(tail, float(initial)) if self.batch else float(initial)
        self.confidence = np.zeros(tail) if self.batch else 0.0
        self.holding = np.full(tail, FILLING) if self.batch else FILLING
        # per command sample j: du_j, and the sum and centred square sum of du over the
        # window ending at j, in linear buffers compacted when full
        self._keep = delay_max + window + 2
        self._du = np.zeros((4 * self._keep,) + tail)
        self._p = np.zeros_like(self._du)
        self._c = np.full_like(self._du, FLOOR)
        self._end = self._keep  # zeros before: commands before sample 0 are 0
        zero = np.zeros(tail) if self.batch else 0.0
        self._q_now, self._p_now = zero, zero  # the window ending at the newest du
        self._dz = np.zeros((window,) + tail)  # ring of the window's measurement changes
        self._z_last, self._szz, self._sz = zero, zero, zero
        self._szu = np.zeros((self.lags,) + tail)
        self.samples = 0

    def push_command(self, difference):
        """
        Append du_k = u_k - u_{k-1}, the newest issued command's change.

        :param difference: a float (scalar form) or an array per scenario
        """
        if self._end == len(self._du):
            keep, end = self._keep, self._end
            for buffer in (self._du, self._p, self._c):
                buffer[:keep] = buffer[end - keep:end]
            self._end = keep
        end = self._end
        leaving = self._du[end - self.window]
        self._q_now = self._q_now + difference * difference - leaving * leaving
        self._p_now = self._p_now + difference - leaving
        self._du[end] = difference
        self._p[end] = self._p_now
        centred = self._q_now - self._p_now * self._p_now / self.window
        self._c[end] = np.maximum(centred, FLOOR) if self.batch else max(centred, FLOOR)
        self._end = end + 1

    def update(self, z):
        """
        Take z_k (which carries u_{k-1-D}) and update the estimate and its confidence.

        Call once per sample, before :meth:`push_command` of u_k.

        :param z: the measurement at sample k (N)
        """
        dz = z - self._z_last
        self._z_last = z
        slot = self.samples % self.window
        dz_old = self._dz[slot]
        end, lo, hi, window = self._end, self.delay_min, self.delay_max, self.window
        # index i <-> lag delay_max - i (the slices run oldest first)
        new = self._du[end - 1 - hi:end - lo]
        old = self._du[end - 1 - hi - window:end - lo - window]
        self._szz = self._szz + dz * dz - dz_old * dz_old
        self._sz = self._sz + dz - dz_old
        self._szu += dz * new - dz_old * old
        self._dz[slot] = dz
        self.samples += 1
        if self.samples <= window:
            return
        centred_z = self._szz - self._sz * self._sz / window
        cross = self._szu - self._p[end - 1 - hi:end - lo] * (self._sz / window)
        # rho^2 S_zz, signed: the ordering of the lags by their least-squares residual
        score = cross * np.abs(cross) / self._c[end - 1 - hi:end - lo]
        if self.batch:
            self._choose_batch(score, centred_z, end)
        else:
            self._choose(score, centred_z, end)

    def _choose(self, score, centred_z, end):
        best = int(np.argmax(score))
        signal = centred_z > FLOOR
        excited = signal and self._c[end - 1 - self.delay_max + best] > self.excitation_sq
        if not excited:
            self.confidence, self.holding = 0.0, NO_EXCITATION
            return
        cost = _cost(float(score[best]), centred_z)
        far = max(float(score[:best - 1].max(initial=-np.inf)),
                  float(score[best + 2:].max(initial=-np.inf)))
        second = _cost(far, centred_z)
        self.confidence = (second - cost) / max(second, J_FLOOR) if second > cost else 0.0
        if self.confidence < self.min_confidence:
            self.holding = LOW_CONFIDENCE
            return
        offset = 0.0
        if 0 < best < self.lags - 1:
            left = _cost(float(score[best - 1]), centred_z)
            right = _cost(float(score[best + 1]), centred_z)
            offset = _vertex(left, cost, right)
        self.estimate = self.delay_max - best - offset
        self.holding = TRACKING

    def _choose_batch(self, score, centred_z, end):
        lags = self.lags
        best = np.argmax(score, axis=0)
        columns = np.arange(score.shape[1])
        signal = centred_z > FLOOR
        excited = signal & (self._c[end - 1 - self.delay_max + best, columns] >
                            self.excitation_sq)
        cost = _cost(score[best, columns], centred_z)
        rows = np.arange(lags).reshape(lags, 1)
        far = np.where(np.abs(rows - best) > 1, score, -np.inf).max(axis=0)
        second = _cost(far, centred_z)
        confidence = np.where(second > cost, (second - cost) / np.maximum(second, J_FLOOR),
                              0.0)
        inside = (best > 0) & (best < lags - 1)
        left = _cost(score[np.maximum(best - 1, 0), columns], centred_z)
        right = _cost(score[np.minimum(best + 1, lags - 1), columns], centred_z)
        offset = np.where(inside, _vertex(left, cost, right), 0.0)
        self.confidence = np.where(excited, confidence, 0.0)
        accept = excited & (self.confidence >= self.min_confidence)
        self.estimate = np.where(accept, self.delay_max - best - offset, self.estimate)
        self.holding = np.where(accept, TRACKING,
                                np.where(excited, LOW_CONFIDENCE, NO_EXCITATION))


def _cost(score, centred_z):
    """Return J = 1 - rho^2 in [0, 1] from the signed score rho^2 S_zz (float or array)."""
    if isinstance(score, float):
        if centred_z <= FLOOR:
            return 1.0
        return min(1.0, max(0.0, 1.0 - score / centred_z))
    safe = np.where(centred_z > FLOOR, centred_z, 1.0)
    return np.where(centred_z > FLOOR, np.minimum(1.0, np.maximum(0.0, 1.0 - score / safe)),
                    1.0)


def _vertex(left, middle, right):
    """Return the parabola's vertex offset (in index units, within +-0.5) of three costs."""
    if isinstance(middle, float):
        curvature = left - 2.0 * middle + right
        if not curvature > 0.0:
            return 0.0
        return min(0.5, max(-0.5, 0.5 * (left - right) / curvature))
    curvature = left - 2.0 * middle + right
    positive = curvature > 0.0
    value = 0.5 * (left - right) / np.where(positive, curvature, 1.0)
    return np.where(positive, np.minimum(0.5, np.maximum(-0.5, value)), 0.0)


def position_measurement(mass, damping, period, x2, x2_previous, force_previous):
    """
    Return the position source's z_k = m (x2_k - x2_{k-1}) / T + b x2_{k-1} + F_{k-1}.

    The Euler model (Eq. 2) solved for the force the pressure made over the last sample.

    :param mass: model m (kg)
    :param damping: model b (N s/m)
    :param period: T (s)
    :param x2: x2_k (m/s)
    :param x2_previous: x2_{k-1} (m/s)
    :param force_previous: the disturbance estimate F_{k-1} (N)
    :returns: z_k (N)
    """
    return mass * (x2 - x2_previous) / period + damping * x2_previous + force_previous
