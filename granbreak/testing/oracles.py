"""Closed-form solutions the tests and benchmarks compare against (Michell's point-load disc, Hondros' arc pressure, and superpositions of them)."""
import numpy as np

from granbreak.bem import resultant_matrix


def michell(x, A, F, R, t=1.0):
    """Stress (M,3) in a disc of radius R centred at 0 under point forces F (K,2) acting on it at
    boundary points A (K,2), the set in force and moment equilibrium."""
    x = np.atleast_2d(x)
    s = np.zeros((len(x), 2, 2))
    for a, f in zip(A, F):
        d = x - a
        r = np.linalg.norm(d, axis=1)
        e = d / r[:, None]
        s += (-2.0 / (np.pi * t * r) * (e @ f))[:, None, None] * np.einsum("pi,pj->pij", e, e)
        s -= (f @ (a / R)) / (2 * np.pi * R * t) * np.eye(2)
    return np.column_stack([s[:, 0, 0], s[:, 1, 1], s[:, 0, 1]])


def spread(theta, F, R, w, m=600):
    """Sub-points and forces of a uniform traction vector F/w over the arc of length w at angle theta."""
    half = w / (2 * R)
    th = theta + np.linspace(-half, half, m + 1)
    th = 0.5 * (th[1:] + th[:-1])
    return R * np.column_stack([np.cos(th), np.sin(th)]), np.repeat(np.asarray(F, float)[None] / m, m, axis=0)


def michell_spread(x, angles, forces, R, w, t=1.0, m=600):
    """Exact stress of uniform tractions force/w over arcs of length w centred at the angles."""
    A, F = zip(*(spread(a, f, R, w, m) for a, f in zip(angles, forces)))
    return michell(x, np.vstack(A), np.vstack(F), R, t)


def hondros_vertical(rho, p, alpha):
    """(σxx, σyy) on the loaded (vertical) diameter; pressure p over arcs 2α at the poles."""
    k = (1 - rho**2) * np.sin(2 * alpha) / (1 - 2 * rho**2 * np.cos(2 * alpha) + rho**4)
    a = np.arctan((1 + rho**2) / (1 - rho**2) * np.tan(alpha))
    return 2 * p / np.pi * (k - a), -2 * p / np.pi * (k + a)


def hondros_horizontal(rho, p, alpha):
    """(σxx, σyy) on the horizontal diameter."""
    k = (1 - rho**2) * np.sin(2 * alpha) / (1 + 2 * rho**2 * np.cos(2 * alpha) + rho**4)
    a = np.arctan((1 - rho**2) / (1 + rho**2) * np.tan(alpha))
    return 2 * p / np.pi * (k - a), -2 * p / np.pi * (k + a)


def equilibrated(angles, forces, R, w):
    """Nearest forces whose distributed loads (arcs of length w) are in force and moment equilibrium."""
    half = w / (2 * R)
    arm = R * np.sin(half) / half
    K = len(angles)
    C = resultant_matrix(arm * np.column_stack([np.cos(angles), np.sin(angles)]))
    f = np.asarray(forces, float).reshape(-1)
    return (f - C.T @ np.linalg.solve(C @ C.T, C @ f)).reshape(K, 2)


def disc_points(n, rmax, seed=0):
    rng = np.random.default_rng(seed)
    r = rmax * np.sqrt(rng.uniform(0, 1, n))
    th = rng.uniform(0, 2 * np.pi, n)
    return np.column_stack([r * np.cos(th), r * np.sin(th)]), r
