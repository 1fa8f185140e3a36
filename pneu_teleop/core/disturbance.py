r"""
Interaction force models: the force ``d`` of Eq. 1 (positive opposes insertion).

The force is the sum of the paper's terms and, when tissue layers are configured, a layered
needle-insertion model::

    d = offset + stiffness x1 + damping x2 + square_amplitude sign(sin(2 pi f t))
        + f_elastic + f_cutting + f_friction

With ``offset = 1``, ``stiffness = 100``, ``damping = 10`` this is the paper's
``d = 1 + 100 x1 + 10 x2``; adding ``square_amplitude = 0.1`` at ``f = 0.5 Hz`` and
``stiffness = 200`` gives the robustness case ``d' = 1 + 200 x1 + 10 x2 + 0.1 sign(sin(pi t))``.
The square wave is computed from the exact phase ``fmod(f t, 1)`` (+1 on (0, 1/2), -1 on
(1/2, 1), 0 at the switching instants), so it has no rounding error of a floating-point sine.

Layered needle model
--------------------
It follows the decomposition of needle insertion force into stiffness, friction and cutting
by Okamura, Simone and O'Leary (IEEE Trans. Biomed. Eng. 51(10), 2004), with the layered
puncture behaviour reported for percutaneous insertion (skin, fat, muscle, liver capsule;
van Gerwen, Dankelman and van den Dobbelsteen, Med. Eng. Phys. 34(6), 2012; Maurin et al.,
IEEE IROS 2004). Layer ``j`` has its surface at depth ``s_j`` (``layer_depths``, strictly
increasing) and extends to ``s_{j+1}`` (the last one without end). With ``a`` layers already
punctured (they are punctured in order) and ``x_max`` the deepest tip position since the
first puncture:

- **elastic (pre-puncture):** the tip loads the surface of layer ``a``::

      f_elastic = k_a (x1 - s_a)        if x1 > s_a, else 0

  When ``k_a (x1 - s_a) >= F_puncture,a`` the surface ruptures: ``a <- a + 1`` and the
  elastic force vanishes (the force drop a clinician feels as a "pop");
- **cutting:** advancing into fresh tissue of the last punctured layer::

      f_cutting = F_cut,a-1             if a >= 1, x2 > 0, x1 >= x_max and x1 <= s_a

- **friction:** along the shaft inside every punctured layer (Karnopp-like, with a linear
  stiction band ``v_eps = friction_velocity`` instead of a discontinuous sign)::

      f_friction = sum_{j < a} L_j (mu_j sat(x2 / v_eps) + nu_j x2),
      L_j = clip(x1 - s_j, 0, s_{j+1} - s_j)

The needle may go in and back out: retracting removes the cutting force and reverses the
friction, punctured layers stay punctured (the hole remains), and re-inserting along the
path meets only friction until the tip passes ``x_max``.

The force is a pure function of the state (``force``); the puncture state changes only in
``advance``, which the plant calls after each Euler substep.
"""

import math

import numpy as np


def square_sign(t: float, frequency: float) -> float:
    """
    Return sign(sin(2 pi f t)) from the exact phase, for t >= 0.

    :param t: time (s)
    :param frequency: f (Hz)
    :returns: 1.0, -1.0 or 0.0
    """
    # fmod(f t, 1), exact; Python's % is fmod for f t >= 0, and numba compiles % (not fmod)
    phase = (t * frequency) % 1.0
    if phase == 0.0 or phase == 0.5:
        return 0.0
    return 1.0 if phase < 0.5 else -1.0


def square_sign_array(t: float, frequency: np.ndarray) -> np.ndarray:
    """
    Vector form of :func:`square_sign` (identical results element by element).

    :param t: time (s), a float
    :param frequency: f (Hz), an array
    :returns: an array of 1.0, -1.0 or 0.0
    """
    phase = np.fmod(t * frequency, 1.0)
    signs = np.where(phase < 0.5, 1.0, -1.0)
    return np.where((phase == 0.0) | (phase == 0.5), 0.0, signs)


class Disturbance:
    """
    The interaction force of one scenario, with its puncture state.

    :param config: a :class:`~pneu_teleop.core.node_configs.DisturbanceConfig`
    """

    def __init__(self, config):
        self.config = config
        self.offset = config.offset
        self.stiffness = config.stiffness
        self.damping = config.damping
        self.square_amplitude = config.square_amplitude
        self.square_frequency = config.square_frequency
        self.layer_count = config.layer_count
        self.depths = list(config.layer_depths) + [math.inf]
        self.layer_stiffness = list(config.layer_stiffness) + [0.0]
        self.puncture_force = list(config.layer_puncture_force) + [math.inf]
        self.cutting_force = list(config.layer_cutting_force)
        self.thickness = [b - a for a, b in zip(self.depths, self.depths[1:])]
        self.friction = list(config.layer_friction)
        self.viscous_friction = list(config.layer_viscous_friction)
        self.friction_velocity = config.friction_velocity
        self.linear_only = self.square_amplitude == 0.0 and self.layer_count == 0
        self.reset()

    def reset(self) -> None:
        """Restore intact tissue (nothing punctured)."""
        self.punctured = 0
        self.deepest = -math.inf

    def force(self, x1: float, x2: float, t: float) -> float:
        """
        Evaluate the force for the current puncture state (no state change).

        :param x1: depth (m)
        :param x2: rate (m/s)
        :param t: time (s)
        :returns: d (N)
        """
        return interaction_force(self, self.punctured, self.deepest, x1, x2, t)

    def tissue_force(self, x1: float, x2: float) -> float:
        """
        Evaluate the layered needle model alone (elastic + cutting + friction).

        :param x1: depth (m)
        :param x2: rate (m/s)
        :returns: force (N)
        """
        return tissue_force(self, self.punctured, self.deepest, x1, x2)

    def advance(self, x1: float) -> None:
        """
        Update the puncture state after the tip moved to x1.

        :param x1: the new depth (m)
        """
        self.punctured, self.deepest = puncture(self, self.punctured, self.deepest, x1)


# The model as plain functions of a parameter object (a Disturbance, or the named tuple of
# arrays the numba engine compiles them with) and the puncture state (layers, x_max).

def interaction_force(model, punctured: int, deepest: float, x1: float, x2: float,
                      t: float) -> float:
    """
    Evaluate d for a puncture state (no state change).

    :param model: the model's parameters (the attributes of :class:`Disturbance`)
    :param punctured: layers punctured so far
    :param deepest: x_max (m)
    :param x1: depth (m)
    :param x2: rate (m/s)
    :param t: time (s)
    :returns: d (N)
    """
    total = model.offset + model.stiffness * x1 + model.damping * x2
    if model.square_amplitude != 0.0:
        total = total + model.square_amplitude * square_sign(t, model.square_frequency)
    if model.layer_count:
        total = total + tissue_force(model, punctured, deepest, x1, x2)
    return total


def tissue_force(model, punctured: int, deepest: float, x1: float, x2: float) -> float:
    """
    Evaluate the layered needle model alone (elastic + cutting + friction).

    :param model: the model's parameters (the attributes of :class:`Disturbance`)
    :param punctured: layers punctured so far
    :param deepest: x_max (m)
    :param x1: depth (m)
    :param x2: rate (m/s)
    :returns: force (N)
    """
    layers = punctured
    surface = model.depths[layers]
    elastic = model.layer_stiffness[layers] * (x1 - surface) if x1 > surface else 0.0
    cutting = 0.0
    if layers >= 1 and x2 > 0.0 and x1 >= deepest and x1 <= surface:
        cutting = model.cutting_force[layers - 1]
    ratio = x2 / model.friction_velocity
    # min(max(ratio, -1.0), 1.0), as the comparisons Python makes (see control_laws.clamp)
    ratio = -1.0 if -1.0 > ratio else ratio
    stiction = 1.0 if 1.0 < ratio else ratio
    friction = 0.0
    for j in range(layers):
        inside = x1 - model.depths[j]
        inside = 0.0 if 0.0 > inside else inside
        length = model.thickness[j] if model.thickness[j] < inside else inside
        friction = friction + length * (model.friction[j] * stiction
                                        + model.viscous_friction[j] * x2)
    return elastic + cutting + friction


def puncture(model, punctured: int, deepest: float, x1: float) -> tuple[int, float]:
    """
    Return the puncture state after the tip moved to x1.

    :param model: the model's parameters (the attributes of :class:`Disturbance`)
    :param punctured: layers punctured so far
    :param deepest: x_max (m)
    :param x1: the new depth (m)
    :returns: (punctured, deepest) after the move
    """
    layers = punctured
    surface = model.depths[layers]
    if x1 > surface and model.layer_stiffness[layers] * (x1 - surface) >= \
            model.puncture_force[layers]:
        punctured = layers + 1
    if punctured >= 1 and x1 > deepest:
        deepest = x1
    return punctured, deepest


class DisturbanceArray:
    """
    The same model for many scenarios at once (numpy arrays, one element per scenario).

    Every operation is the element-wise twin of :class:`Disturbance`, in the same order, so
    each element equals the scalar model's result to the last bit.

    :param configs: one :class:`~pneu_teleop.core.node_configs.DisturbanceConfig` per scenario,
        all with the same layer count and the square wave either in all or in none
    """

    def __init__(self, configs):
        def column(name):
            return np.array([getattr(c, name) for c in configs], dtype=float)

        self.offset = column('offset')
        self.stiffness = column('stiffness')
        self.damping = column('damping')
        self.square_amplitude = column('square_amplitude')
        self.square_frequency = column('square_frequency')
        self.has_square = bool(configs[0].square_amplitude != 0.0)
        self.layer_count = configs[0].layer_count
        count = len(configs)
        self.rows = np.arange(count)

        def layer_matrix(name, pad=None):
            rows = [list(getattr(c, name)) + ([] if pad is None else [pad]) for c in configs]
            return np.array(rows, dtype=float).reshape(count, -1)

        self.depths = layer_matrix('layer_depths', math.inf)
        self.layer_stiffness = layer_matrix('layer_stiffness', 0.0)
        self.puncture_force = layer_matrix('layer_puncture_force', math.inf)
        # index a -> cutting force of layer a - 1 (0 for a = 0)
        self.cutting_force = np.concatenate(
            [np.zeros((count, 1)), layer_matrix('layer_cutting_force')], axis=1)
        self.thickness = self.depths[:, 1:] - self.depths[:, :-1]
        self.friction = layer_matrix('layer_friction')
        self.viscous_friction = layer_matrix('layer_viscous_friction')
        self.friction_velocity = column('friction_velocity')
        self.punctured = np.zeros(count, dtype=np.int64)
        self.deepest = np.full(count, -math.inf)

    def force(self, x1: np.ndarray, x2: np.ndarray, t: float) -> np.ndarray:
        """
        Evaluate the force of every scenario.

        :param x1: depths (m)
        :param x2: rates (m/s)
        :param t: time (s), common to all
        :returns: d (N), one per scenario
        """
        total = self.offset + self.stiffness * x1 + self.damping * x2
        if self.has_square:
            total = total + self.square_amplitude * square_sign_array(t, self.square_frequency)
        if self.layer_count:
            total = total + self.tissue_force(x1, x2)
        return total

    def tissue_force(self, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
        """
        Evaluate the layered needle model alone.

        :param x1: depths (m)
        :param x2: rates (m/s)
        :returns: force (N), one per scenario
        """
        layers = self.punctured
        surface = self.depths[self.rows, layers]
        with np.errstate(invalid='ignore'):
            loaded = self.layer_stiffness[self.rows, layers] * (x1 - surface)
        elastic = np.where(x1 > surface, loaded, 0.0)
        cutting_now = (layers >= 1) & (x2 > 0.0) & (x1 >= self.deepest) & (x1 <= surface)
        cutting = np.where(cutting_now, self.cutting_force[self.rows, layers], 0.0)
        stiction = np.minimum(np.maximum(x2 / self.friction_velocity, -1.0), 1.0)
        friction = np.zeros_like(x1)
        for j in range(self.layer_count):
            length = np.minimum(np.maximum(x1 - self.depths[:, j], 0.0), self.thickness[:, j])
            term = length * (self.friction[:, j] * stiction + self.viscous_friction[:, j] * x2)
            friction = friction + np.where(j < layers, term, 0.0)
        return elastic + cutting + friction

    def advance(self, x1: np.ndarray) -> None:
        """
        Update every scenario's puncture state after the tips moved to x1.

        :param x1: the new depths (m)
        """
        layers = self.punctured
        surface = self.depths[self.rows, layers]
        with np.errstate(invalid='ignore'):
            loaded = self.layer_stiffness[self.rows, layers] * (x1 - surface)
        ruptured = (x1 > surface) & (loaded >= self.puncture_force[self.rows, layers])
        self.punctured = layers + ruptured
        self.deepest = np.where((self.punctured >= 1) & (x1 > self.deepest), x1, self.deepest)
