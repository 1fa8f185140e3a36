"""
The batch engine's compiled kernel: one scenario's closed loop, compiled by numba.

The kernel calls the very functions the scalar path runs in Python: the control laws
(:mod:`pneu_teleop.core.control_laws`), the Euler substeps
(:func:`pneu_teleop.core.plant.euler_substeps`) and the interaction force
(:mod:`pneu_teleop.core.disturbance`). They are not copied: ``numba.extending.register_jitable``
lets compiled code call each of them, compiling its own source. The loop around them follows
the order of :func:`~pneu_teleop.core.simulation.simulate` and ``Controller.compute``.

No ``fastmath``: numba then keeps IEEE semantics and the order of operations, and LLVM does
not contract ``a * b + c`` into a fused multiply-add, so every trajectory equals
``simulate()`` bit for bit (the test suite checks it on random scenarios of every kind).

The compiled kernel is cached on disk (``cache=True``): next to this file when that is
writable, else in numba's user-wide cache (``~/.cache/numba``, or ``NUMBA_CACHE_DIR``). The
cache key includes a digest of the compiled sources, so an edit of any of them recompiles.
When numba is missing or cannot compile, :func:`kernel` says so in one warning and returns
``None``; the batch engine then runs its numpy code.
"""

import collections
import hashlib
import pathlib
import time
import types
import warnings

import numpy as np

from pneu_teleop.core import control_laws, disturbance, plant
# The loop's callees, as globals: ``clamp`` is handed on to ``command`` as its ``saturate``;
# a registered function is a compile-time constant there, where a dispatcher passed as a
# value would be a run-time address, which numba refuses to cache.
from pneu_teleop.core.control_laws import (
    clamp, command, disturbance_estimate as estimate, estimator_update as update)
from pneu_teleop.core.disturbance import interaction_force as force_at
from pneu_teleop.core.plant import euler_substeps as substeps_of

Gains = collections.namedtuple('Gains', (
    'c1', 'c2', 'c3', 'damping', 'mass', 'piston_area', 'known_disturbance', 'pressure_min',
    'pressure_max', 'sample_period'))
Model = collections.namedtuple('Model', (
    'offset', 'stiffness', 'damping', 'square_amplitude', 'square_frequency', 'layer_count',
    'linear_only', 'depths', 'layer_stiffness', 'puncture_force', 'cutting_force',
    'thickness', 'friction', 'viscous_friction', 'friction_velocity'))

# the shared functions the kernel calls, by module
SHARED = {control_laws: ('clamp', 'control_law', 'disturbance_estimate', 'innovation',
                         'estimator_update', 'command'),
          disturbance: ('square_sign', 'interaction_force', 'tissue_force', 'puncture'),
          plant: ('euler_substeps',)}

_registered = []  # once per process: numba keeps every registration
_state = types.SimpleNamespace(kernel=None, tried=False, compile_seconds=None, cached=None)


class EngineUnavailableWarning(RuntimeWarning):
    """numba is missing or could not compile the kernel: the numpy engine runs instead."""


def kernel(quiet: bool = False):
    """
    Return the compiled kernel, compiling (or loading it from the cache) on first use.

    :param quiet: no warning when it is unavailable (the worker processes' warm-up)
    :returns: the kernel, or ``None`` when numba is missing or failed (one warning, once)
    """
    if not _state.tried:
        _state.tried = True
        try:
            _state.kernel = _build()
        except ImportError as error:
            _unavailable(quiet, f'numba is not installed ({error})')
        except _numba_errors() as error:
            _unavailable(quiet, f'numba failed to compile it: {type(error).__name__}: '
                                f'{str(error).splitlines()[0] if str(error) else ""}')
    return _state.kernel


def compile_report() -> dict:
    """
    Return how the kernel came to be in this process.

    :returns: ``{'seconds': first-call time, 'from_cache': bool}``, ``None`` values when the
        kernel was never built here
    """
    return {'seconds': _state.compile_seconds, 'from_cache': _state.cached}


def _unavailable(quiet, why):
    if not quiet:
        warnings.warn(f'batch engine: {why}; using the numpy engine (same results, slower)',
                      EngineUnavailableWarning, stacklevel=3)


def _numba_errors():
    import numba.core.errors
    return numba.core.errors.NumbaError, numba.core.errors.UnsupportedError


def _register_shared(numba):
    # register_jitable leaves each function as it is for Python and lets compiled code call
    # it: numba compiles the function's own source, its callees resolved the same way.
    from numba.extending import register_jitable
    if _registered:
        return
    _registered.append(True)
    for module, names in SHARED.items():
        for name in names:
            register_jitable(getattr(module, name))


def _digest():
    text = b''.join(pathlib.Path(module.__file__).read_bytes() for module in SHARED)
    digest = hashlib.sha256(text + pathlib.Path(__file__).read_bytes()).digest()
    return int.from_bytes(digest[:7], 'little')


def _build():
    import numba
    _register_shared(numba)
    loop = _closed_loop(_digest())
    try:
        compiled = numba.njit(cache=True)(loop)
    except RuntimeError:  # no writable cache location: compile for this process only
        warnings.warn('batch engine: no writable numba cache (set NUMBA_CACHE_DIR); the '
                      'kernel is compiled in every process', EngineUnavailableWarning)
        compiled = numba.njit(loop)
    start = time.perf_counter()
    _warm_up(compiled)
    _state.compile_seconds = time.perf_counter() - start
    _state.cached = bool(compiled.stats.cache_hits)
    return compiled


def _closed_loop(digest):
    # ``digest`` is a closure constant: numba's cache key hashes it, so a change in any
    # compiled source (not only in this file) invalidates the cached kernel.
    def closed_loop(gains, mode, steps, use_issued, predictive, model, x1_table, x2_table,
                    x3_table, preview, delays, pad, substeps, h, gain, damping, area):
        samples = delays.shape[0]
        issued_log = np.zeros(pad + samples + digest * 0)
        x1_rec, x2_rec = np.empty(samples), np.empty(samples)
        applied_rec, force_rec = np.empty(samples), np.empty(samples)
        estimate_rec = np.empty(samples)
        x1 = x2 = d_hat = 0.0
        punctured, deepest = 0, -np.inf  # intact tissue (Disturbance.reset)
        period = gains.sample_period
        for k in range(samples):
            refs = (x1_table[k:k + preview + 1], x2_table[k:k + preview + 1],
                    x3_table[k:k + preview + 1])
            force_rec[k] = force_at(model, punctured, deepest, x1, x2, k * period)
            now = pad + k
            if use_issued:
                pressure = command(gains, mode, steps, x1, x2, d_hat, refs,
                                   issued_log[now - steps:now], clamp)
            else:
                pressure = command(gains, mode, steps, x1, x2, d_hat, refs, None, clamp)
            estimate_rec[k] = estimate(gains, d_hat, x2)
            acting = issued_log[now - steps] if predictive else pressure
            d_hat = update(gains, acting, d_hat, x2)
            issued_log[now] = pressure
            applied = issued_log[now - delays[k]]
            x1_rec[k], x2_rec[k], applied_rec[k] = x1, x2, applied
            x1, x2, punctured, deepest = substeps_of(
                model, punctured, deepest, x1, x2, area * applied, h, gain, damping,
                k * period, substeps)
        return x1_rec, x2_rec, issued_log[pad:], applied_rec, force_rec, estimate_rec
    return closed_loop


def run(compiled, scenario, tables) -> tuple[np.ndarray, ...]:
    """
    Run one scenario through the compiled kernel.

    :param compiled: what :func:`kernel` returned
    :param scenario: a :class:`~pneu_teleop.core.config.Scenario`
    :param tables: its reference (x1D, x2D, x3D) as float arrays of K + preview samples
    :returns: the delays D_k and the recorded x1, x2, command, applied, disturbance, estimate
    """
    controller, plant_config = scenario.controller, scenario.plant
    samples = scenario.reference.samples
    steps = controller.delay_steps
    gains = Gains(*(float(getattr(controller, name)) for name in Gains._fields))
    forces = disturbance.Disturbance(plant_config.disturbance)
    model = Model(*(np.asarray(value, dtype=float) if isinstance(value, list) else value
                    for value in (getattr(forces, name) for name in Model._fields)))
    delays = plant.DelaySchedule(plant_config).sequence(samples)
    pad = max(steps, int(delays.max(initial=0)))
    use_issued = controller.predictor_inputs == 'issued' and steps > 0
    predictive = controller.mode in control_laws.PREDICTIVE_MODES and steps > 0
    recorded = compiled(
        gains, controller.mode, steps, use_issued, predictive, model, *tables,
        scenario.reference.preview_steps, delays, pad, plant_config.substeps,
        plant_config.integration_step, plant_config.integration_step / plant_config.mass,
        plant_config.damping, plant_config.piston_area)
    return (delays,) + recorded


def _warm_up(compiled):
    gains = Gains(1.0, 1.0, 1.0, 0.0, 1.0, 1.0, 0.0, -np.inf, np.inf, 1e-3)
    empty = np.zeros(0)
    model = Model(0.0, 0.0, 0.0, 0.0, 0.0, 0, True, np.array([np.inf]), np.zeros(1),
                  np.array([np.inf]), empty, empty, empty, empty, 1.0)
    table = np.zeros(3)
    compiled(gains, 'baseline', 1, True, False, model, table, table, table, 1,
             np.ones(2, dtype=np.int64), 1, 1, 1e-5, 1e-5, 0.0, 1.0)
