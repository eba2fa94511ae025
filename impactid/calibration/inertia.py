"""Physically consistent link inertias: the pseudo-inertia and its log-Cholesky parametrization.

A rigid body's ten standard parameters about a frame -- mass m, first moment h = m c, rotational inertia
I about the frame's origin (Pinocchio's order: m, mcx, mcy, mcz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz) -- are
*physically consistent* (some mass density realizes them: a positive mass, a positive-definite inertia at
the centre of mass within the triangle inequality) exactly when the pseudo-inertia

    J = [[Sigma, h], [h^T, m]],   Sigma = tr(I) / 2 * 1 - I   (the second moment of the mass, int r r^T dm)

is positive definite (Wensing, Kim and Slotine, RA-L 2018).  Rucker and Wensing (RA-L 2022, "Smooth
parameterization of rigid-body inertia") write every positive-definite J as J = U U^T with

    U = e^alpha [[e^d1, s12, s13, t1],
                 [0,    e^d2, s23, t2],
                 [0,    0,    e^d3, t3],
                 [0,    0,    0,    1 ]]

and ten unconstrained numbers theta = (alpha, d1, d2, d3, s12, s23, s13, t1, t2, t3): a smooth bijection
between R^10 and the physically consistent parameters, so an unconstrained least-squares solver (scipy's
``least_squares``) on theta can only return consistent inertias.  The map theta -> phi and its Jacobian are
here, vectorized over links.
"""

from __future__ import annotations

import numpy as np

THETA_NAMES = ("alpha", "d1", "d2", "d3", "s12", "s23", "s13", "t1", "t2", "t3")
"""The log-Cholesky coordinates of one link, in order."""

MIN_THICKNESS_M = 1e-3
"""Smallest e^d_i, m.  With J = U U^T, the mass is e^(2 alpha), the centre of mass is t, and the second moment
about the centre of mass divided by the mass is L L^T, L the upper-left 3 x 3 block of U / e^alpha: the e^d_i
are lengths, the body's spread along the factor's axes.  Keeping them above 1 mm keeps every fitted link a
margin inside the physical set (a body flat to rounding error would pass or fail the loader's check by chance);
the nominal links of the named robots are at least 2.7 mm thick this way (the Panda's link 2)."""
LOWER = np.array([-20.0] + [float(np.log(MIN_THICKNESS_M))] * 3 + [-np.inf] * 6)
UPPER = np.array([10.0] + [float(np.log(10.0))] * 3 + [np.inf] * 6)
"""Bounds of the coordinates: masses from e^-40 to e^20 kg (alpha in [-20, 10]), spreads from
:data:`MIN_THICKNESS_M` to 10 m; s and t are free."""

_PIN_I = ((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2))
"""Entries of the 3 x 3 inertia in Pinocchio's order (Ixx, Ixy, Iyy, Ixz, Iyz, Izz)."""


def pseudo_inertia(phi: np.ndarray) -> np.ndarray:
    """The pseudo-inertia J (..., 4, 4) of standard parameters ``phi`` (..., 10) (Pinocchio's order)."""
    phi = np.asarray(phi, dtype=float)
    inertia = np.empty(phi.shape[:-1] + (3, 3))
    for k, (i, j) in enumerate(_PIN_I):
        inertia[..., i, j] = inertia[..., j, i] = phi[..., 4 + k]
    trace = np.trace(inertia, axis1=-2, axis2=-1)
    out = np.zeros(phi.shape[:-1] + (4, 4))
    out[..., :3, :3] = 0.5 * trace[..., None, None] * np.eye(3) - inertia
    out[..., :3, 3] = out[..., 3, :3] = phi[..., 1:4]
    out[..., 3, 3] = phi[..., 0]
    return out


def parameters_of(pseudo: np.ndarray) -> np.ndarray:
    """Standard parameters (..., 10) of pseudo-inertias ``pseudo`` (..., 4, 4): I = tr(Sigma) 1 - Sigma."""
    pseudo = np.asarray(pseudo, dtype=float)
    sigma = pseudo[..., :3, :3]
    inertia = np.trace(sigma, axis1=-2, axis2=-1)[..., None, None] * np.eye(3) - sigma
    out = np.empty(pseudo.shape[:-2] + (10,))
    out[..., 0] = pseudo[..., 3, 3]
    out[..., 1:4] = pseudo[..., :3, 3]
    for k, (i, j) in enumerate(_PIN_I):
        out[..., 4 + k] = inertia[..., i, j]
    return out


def consistency_margin(phi: np.ndarray) -> np.ndarray:
    """Smallest eigenvalue of each link's pseudo-inertia (..., ) divided by its largest: positive exactly
    when the link is physically consistent."""
    eig = np.linalg.eigvalsh(pseudo_inertia(phi))
    return eig[..., 0] / np.maximum(np.abs(eig[..., -1]), 1e-300)


def _factor(theta: np.ndarray) -> np.ndarray:
    theta = np.asarray(theta, dtype=float)
    alpha, d1, d2, d3, s12, s23, s13, t1, t2, t3 = np.moveaxis(theta, -1, 0)
    u = np.zeros(theta.shape[:-1] + (4, 4))
    u[..., 0, 0], u[..., 1, 1], u[..., 2, 2], u[..., 3, 3] = np.exp(d1), np.exp(d2), np.exp(d3), 1.0
    u[..., 0, 1], u[..., 1, 2], u[..., 0, 2] = s12, s23, s13
    u[..., 0, 3], u[..., 1, 3], u[..., 2, 3] = t1, t2, t3
    return np.exp(alpha)[..., None, None] * u


def to_parameters(theta: np.ndarray) -> np.ndarray:
    """Standard parameters (..., 10) of log-Cholesky coordinates ``theta`` (..., 10): always consistent."""
    u = _factor(theta)
    return parameters_of(u @ np.swapaxes(u, -1, -2))


def from_parameters(phi: np.ndarray) -> np.ndarray:
    """Log-Cholesky coordinates (..., 10) of physically consistent standard parameters ``phi`` (..., 10).

    Raises
    ------
    ValueError
        A link's pseudo-inertia is not positive definite (the parameters are not physical).
    """
    pseudo = pseudo_inertia(phi)
    flip = pseudo[..., ::-1, ::-1]  # J = U U^T with U upper triangular <=> P J P = L L^T, U = P L P
    try:
        lower = np.linalg.cholesky(flip)
    except np.linalg.LinAlgError:
        raise ValueError("a link's pseudo-inertia is not positive definite (its parameters are not physical)") from None
    u = lower[..., ::-1, ::-1]
    scale = u[..., 3, 3]
    out = np.empty(np.shape(phi))
    out[..., 0] = np.log(scale)
    for k in range(3):
        out[..., 1 + k] = np.log(u[..., k, k] / scale)
    out[..., 4], out[..., 5], out[..., 6] = u[..., 0, 1] / scale, u[..., 1, 2] / scale, u[..., 0, 2] / scale
    out[..., 7:10] = u[..., :3, 3] / scale[..., None]
    return out


def jacobian(theta: np.ndarray) -> np.ndarray:
    """d phi / d theta, shape (..., 10, 10) (rows: standard parameters, columns: log-Cholesky coordinates)."""
    theta = np.asarray(theta, dtype=float)
    u = _factor(theta)
    scale = np.exp(theta[..., 0])
    du = np.zeros(theta.shape[:-1] + (10, 4, 4))
    du[..., 0, :, :] = u  # d/d alpha
    for k in range(3):
        du[..., 1 + k, k, k] = u[..., k, k]
    for k, (i, j) in enumerate(((0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3))):
        du[..., 4 + k, i, j] = scale
    ut = np.swapaxes(u, -1, -2)[..., None, :, :]
    dj = du @ ut
    dj = dj + np.swapaxes(dj, -1, -2)
    return np.swapaxes(parameters_of(dj), -1, -2)


__all__ = ["THETA_NAMES", "consistency_margin", "from_parameters", "jacobian", "parameters_of", "pseudo_inertia",
           "to_parameters"]
