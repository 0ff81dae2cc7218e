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


_HELPERS: dict = {}        # each helper -> the options numba compiles it with
_REGISTERED: set = set()   # the helpers numba has been told of


def helper(fn=None, **options):
    """Mark a function that laws call (``@helper``, or ``@helper(inline="always")``). It
    stays the plain function, so importing the effects does not import numba; the engine,
    before it compiles laws, lets numba compile every helper where compiled code calls it
    (``compile_helpers``)."""
    if fn is None:
        return lambda f: helper(f, **options)
    _HELPERS[fn] = options
    return fn


def compile_helpers() -> bool:
    """Tell numba of every helper (numba's ``register_jitable``: compiled where compiled code
    calls it, plain Python elsewhere); False when numba is not installed."""
    try:
        from numba.extending import register_jitable
    except ImportError:
        return False
    for fn, options in _HELPERS.items():
        if fn not in _REGISTERED:
            register_jitable(error_model="numpy", **options)(fn)
            _REGISTERED.add(fn)
    return True


@helper
def station(x, zeta):
    """Radial displacement (X, Y) of the rotor axis at axial station zeta, m."""
    return x[X] + zeta * x[R02], x[Y] + zeta * x[R12]


