"""The model against a measurement: reading records, signals, compare, bode, diagnosis."""
