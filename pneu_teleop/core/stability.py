"""
The paper's stability conditions as a validator.

Enforced (a gain set that breaks one is rejected, with the condition named):

- all gains > 0 (Eqs. 5, 9, 15);
- ``c2 T < 1`` (Eq. 10: V1 decreases by (1 - c2 T)^2 each step);
- ``c3 T < 1`` (Eq. 15 with beta = -c3: z decreases by (1 - c3 T) each step);
- ``(c2 + c3) T < 1`` (Eq. 35, third inequality: the estimation error term of the
  adaptive-predictive Lyapunov function).

Advisory only (warned about, not enforced): ``c1 < 1 / (3 N T)`` for a delay of N samples
(Slotine and Li, quoted after Eq. 10).
"""


def stability_violations(c1: float, c2: float, c3: float, sample_period: float) -> list[str]:
    """
    List the enforced conditions that a gain set breaks.

    :param c1: sliding-variable bandwidth (1/s)
    :param c2: sliding-variable convergence gain (1/s)
    :param c3: adaptation gain (1/s)
    :param sample_period: T (s)
    :returns: one message per broken condition, each naming the condition and its numbers;
        empty when the gains are admissible
    """
    period = sample_period
    problems = []
    for name, gain in (('c1', c1), ('c2', c2), ('c3', c3)):
        if not gain > 0.0:
            problems.append(f'{name} > 0 (Eqs. 5, 9, 15): {name} = {gain:g} 1/s')
    if not c2 * period < 1.0:
        problems.append(
            f'c2 T < 1 (Eq. 10): c2 = {c2:g} 1/s with T = {period:g} s gives '
            f'c2 T = {c2 * period:g}')
    if not c3 * period < 1.0:
        problems.append(
            f'c3 T < 1 (Eq. 15): c3 = {c3:g} 1/s with T = {period:g} s gives '
            f'c3 T = {c3 * period:g}')
    if not (c2 + c3) * period < 1.0:
        problems.append(
            f'(c2 + c3) T < 1 (Eq. 35): c2 + c3 = {c2 + c3:g} 1/s with T = {period:g} s '
            f'gives (c2 + c3) T = {(c2 + c3) * period:g}')
    return problems


def stability_advisories(c1: float, delay_steps: int, sample_period: float) -> list[str]:
    """
    List the advisory conditions a gain set breaks (these are warnings, not errors).

    :param c1: sliding-variable bandwidth (1/s)
    :param delay_steps: the nominal delay N (samples)
    :param sample_period: T (s)
    :returns: messages for the advisory ``c1 < 1 / (3 N T)``; empty when it holds or N = 0
    """
    if delay_steps <= 0:
        return []
    bound = 1.0 / (3.0 * delay_steps * sample_period)
    if c1 < bound:
        return []
    return [
        f'advisory c1 < 1 / (3 N T) (after Eq. 10): c1 = {c1:g} 1/s, but N = {delay_steps} '
        f'and T = {sample_period:g} s give 1 / (3 N T) = {bound:.4g} 1/s; expect oscillations']
