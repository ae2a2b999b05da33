r"""Time-integration formulas: variable-step BDF coefficients, predictors, local error estimates
and the step-size controller.  Plain numbers (no dolfinx): the stepper feeds the results into
fem.Constants, so the compiled forms never change.

The dynamics row of the residual is  a0 phi_{n+1} + a1 phi_n + a2 phi_{n-1} = dt M lap(mu_{n+1}).

* backward Euler (order 1):  a = (1, -1, 0).
* variable-step BDF2 (order 2), omega = dt_n / dt_{n-1}:
      a = ((1 + 2 omega)/(1 + omega), -(1 + omega), omega^2/(1 + omega)).
  The coefficients sum to zero, so the scheme conserves int phi like backward Euler.  It is
  zero-stable for omega < 1 + sqrt(2); the stepper keeps omega <= OMEGA_MAX.

Local error estimate (Milne's device).  A predictor p of the same order as the scheme is
extrapolated from the accepted past states; with h = dt_n, h1 = dt_{n-1}, h2 = dt_{n-2},
Taylor expansion (done with sympy) of the scheme's and the predictor's errors gives

* BE   vs linear extrapolation through (phi_n, phi_{n-1}):
      e_BE   ~ h / (2h + h1)                                   * (phi_{n+1} - p)     (1/3 at h = h1)
* BDF2 vs quadratic extrapolation through (phi_n, phi_{n-1}, phi_{n-2}):
      e_BDF2 ~ h (h + h1) / (h (h + h1) + (2h + h1)(h + h1 + h2)) * (phi_{n+1} - p)  (2/11)

The error of a step is the max norm over the phi dofs (phi is O(1): an absolute tolerance).
"""
import math

OMEGA_MAX = 2.0          # BDF2 step ratio bound (zero stability needs < 1 + sqrt 2)
SAFETY = 0.9             # controller: aim a little below the tolerance
FACTOR_MIN, FACTOR_MAX = 0.2, 2.0

ORDER = {"be": 1, "bdf2": 2}


def bdf_coefficients(scheme, dt, dt_prev):
    """(a0, a1, a2) of the scheme; BE whenever there is no previous step (the first BDF2 step)."""
    if scheme == "be" or dt_prev is None:
        return 1.0, -1.0, 0.0
    w = dt / dt_prev
    return (1 + 2 * w) / (1 + w), -(1 + w), w * w / (1 + w)


def history_needed(scheme):
    """Past steps (besides phi_n) the error estimate of the scheme extrapolates from."""
    return ORDER[scheme]


def predictor_weights(dts):
    """Weights c_k of p = sum_k c_k phi_{n-k} extrapolating to t_{n+1}.

    ``dts`` = (dt_n, dt_{n-1}, ...): the current step followed by the past steps; len(dts) - 1
    past states beyond phi_n are used (1: linear, 2: quadratic Lagrange extrapolation)."""
    # node times relative to t_{n+1} = 0: t_n = -dt_n, t_{n-1} = -dt_n - dt_{n-1}, ...
    nodes, t = [], 0.0
    for d in dts:
        t -= d
        nodes.append(t)
    weights = []
    for j, tj in enumerate(nodes):
        w = 1.0
        for k, tk in enumerate(nodes):
            if k != j:
                w *= (0.0 - tk) / (tj - tk)
        weights.append(w)
    return weights


def milne_constant(scheme, dts):
    """Factor K with (local error) ~ K (phi_{n+1} - predictor); dts = (dt_n, dt_{n-1}[, dt_{n-2}])."""
    if scheme == "be":
        h, h1 = dts[0], dts[1]
        return h / (2 * h + h1)
    h, h1, h2 = dts[0], dts[1], dts[2]
    return h * (h + h1) / (h * (h + h1) + (2 * h + h1) * (h + h1 + h2))


def step_factor(error, tol, order):
    """dt_new / dt from a local error estimate (elementary controller), clipped."""
    if error <= 0.0 or not math.isfinite(error):
        return FACTOR_MAX if error == 0.0 else FACTOR_MIN
    return min(FACTOR_MAX, max(FACTOR_MIN, SAFETY * (tol / error) ** (1.0 / (order + 1))))


def level_up(error, tol, order, level):
    """True if dt x level would still meet tol: the controller's factor (unclipped) >= level."""
    return error * level ** (order + 1) <= tol * SAFETY ** (order + 1)
