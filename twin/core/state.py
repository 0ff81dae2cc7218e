"""The state vector x that every law reads, and the helpers laws call.

Indices into x (SI units):
t s; x, y, z centre of gravity m; r02, r12, r22 the spin axis (r02, r12 = slopes dX/dz,
dY/dz for small tilt); theta rotor angle from the keyphasor mark rad; omega spin speed
rad/s; alpha d(omega)/dt rad/s^2; slip_angle pi * int slip_hz dt rad; slip_hz field minus
shaft frequency Hz; reading x1, y1, x2, y2, z the probe readings m (reading laws add to
them); then the internal states of the effects, each at its offset ``at[name]``.
"""
T, X, Y, Z, R02, R12, R22, THETA, OMEGA, ALPHA, SLIP_ANGLE, SLIP_HZ = range(12)
READ = 12
N_COMMON = READ + 5


def helper(fn):
    """Mark a function that laws call: compiled with numba where numba is installed (the
    engine compiles the laws themselves, see twin.sim.kernel)."""
    try:
        import numba
    except ImportError:
        return fn
    return numba.njit(error_model="numpy")(fn)


@helper
def station(x, zeta):
    """Radial displacement (X, Y) of the rotor axis at axial station zeta, m."""
    return x[X] + zeta * x[R02], x[Y] + zeta * x[R12]


