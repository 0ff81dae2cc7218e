"""A store of computed results by key, the least recently used going first past its size:
the evaluators' linear models and anchor coefficients, a linear model's loop matrices."""
from __future__ import annotations


def kept(cache: dict, key, compute, size: int):
    """cache[key], computed by ``compute()`` when missing; past ``size`` entries the least
    recently used goes. A key of None is never kept."""
    if key is None:
        return compute()
    if key in cache:
        cache[key] = cache.pop(key)       # now the most recently used
        return cache[key]
    cache[key] = compute()
    while len(cache) > size:
        cache.pop(next(iter(cache)))
    return cache[key]
