"""Exception classes of pneu_teleop (each derives from the built-in it refines)."""


class ConfigError(ValueError):
    """
    A scenario file, an override or a parameter value breaks a rule.

    The message names the file (when there is one), the parameter and the rule.
    """


class StabilityError(ConfigError):
    """A gain set violates one of the paper's stability conditions (Eqs. 10, 15, 35)."""
