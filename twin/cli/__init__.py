"""The command line (``twin``, ``python -m twin``)."""
