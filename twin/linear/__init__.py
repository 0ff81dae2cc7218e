"""The linear model: state space, modes, critical speeds, and the harmonic steady state.

Built by summing what each effect declares of its linear part; it never names an effect."""
