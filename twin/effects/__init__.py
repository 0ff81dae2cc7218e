"""Physical effects of the catalogue, one module each, registered by name.

To add an effect: write a module with an ``Effect`` subclass decorated with
``@register`` and import it here (or anywhere before the model is built).
"""
from twin.effects.base import (ALWAYS_ON, REGISTRY, Effect, Param, build_effects,
                               check_effect_params, lookup, register, unregister)
from twin.effects import (amb, amplifier_lag, anisotropy, delay, runout, sensor_lag, touchdown,  # noqa: F401
                          ump, ump_eddy, unbalance)  # (registration)

__all__ = ["ALWAYS_ON", "REGISTRY", "Effect", "Param", "build_effects",
           "check_effect_params", "lookup", "register", "unregister"]
