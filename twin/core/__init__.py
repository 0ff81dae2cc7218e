"""The core: machine file, state layout, speed profile, slip, result, errors, units.

It imports nothing else of twin."""
