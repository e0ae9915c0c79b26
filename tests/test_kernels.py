"""The numba BEM kernels against a plain transcription of the Kelvin kernels integrated by quad."""
import numpy as np
import pytest
from scipy.integrate import quad

from granbreak.bem import kernels

NODES = np.array([[0.0, 0.0], [1.0, 0.1], [1.3, 0.9], [0.4, 1.2], [-0.2, 0.6]])     # CCW pentagon
d = np.eye(2)


def U(x, y, nu):
    r = y - x
    rr = np.linalg.norm(r)
    dr = r / rr
    return (-(3 - 4 * nu) * np.log(rr) * d + np.outer(dr, dr)) / (8 * np.pi * (1 - nu))


def T(x, y, n, nu):
    r = y - x
    rr = np.linalg.norm(r)
    dr = r / rr
    drdn = dr @ n
    return -1 / (4 * np.pi * (1 - nu) * rr) * (drdn * ((1 - 2 * nu) * d + 2 * np.outer(dr, dr))
                                              - (1 - 2 * nu) * (np.outer(dr, n) - np.outer(n, dr)))


def D(x, y, nu):
    """Eq. 5: D[k, i, j]."""
    r = y - x
    rr = np.linalg.norm(r)
    dr = r / rr
    out = np.zeros((2, 2, 2))
    for k in range(2):
        for i in range(2):
            for j in range(2):
                out[k, i, j] = ((1 - 2 * nu) * (d[k, i] * dr[j] + d[k, j] * dr[i] - d[i, j] * dr[k])
                                + 2 * dr[i] * dr[j] * dr[k]) / (4 * np.pi * (1 - nu) * rr)
    return out


def S(x, y, n, nu):
    """Eq. 6 (with shear modulus 1): S[k, i, j]."""
    r = y - x
    rr = np.linalg.norm(r)
    dr = r / rr
    drdn = dr @ n
    out = np.zeros((2, 2, 2))
    for k in range(2):
        for i in range(2):
            for j in range(2):
                out[k, i, j] = 2 / rr**2 * (
                    2 * drdn * ((1 - 2 * nu) * d[i, j] * dr[k] + nu * (d[i, k] * dr[j] + d[j, k] * dr[i])
                                - 4 * dr[i] * dr[j] * dr[k])
                    + 2 * nu * (n[i] * dr[j] * dr[k] + n[j] * dr[i] * dr[k])
                    + (1 - 2 * nu) * (2 * n[k] * dr[i] * dr[j] + n[j] * d[i, k] + n[i] * d[j, k])
                    - (1 - 4 * nu) * n[k] * d[i, j]) / (4 * np.pi * (1 - nu))
    return out


def element(e):
    a, b = NODES[e], NODES[(e + 1) % len(NODES)]
    L = np.linalg.norm(b - a)
    tau = (b - a) / L
    return a, b, L, np.array([tau[1], -tau[0]])


def integrate(f, a, b, L, end):
    shape = (lambda s: 1 - s) if end == 0 else (lambda s: s)
    return quad(lambda s: f(a + s * (b - a)) * shape(s) * L, 0, 1, limit=200, epsabs=1e-12, epsrel=1e-11)[0]


@pytest.mark.parametrize("x", [np.array([0.5, 0.5]), np.array([0.02, 0.05]), np.array([1.0, 0.12])])
def test_interior_maps_equal_quadrature_of_eqs_5_and_6(x):
    nu = 0.3
    Dm, Sm = kernels.interior(x[None], NODES, nu)
    ij = [(0, 0), (1, 1), (0, 1)]
    ref_D = np.zeros_like(Dm)
    ref_S = np.zeros_like(Sm)
    n_el = len(NODES)
    for e in range(n_el):
        a, b, L, n = element(e)
        for end in (0, 1):
            node = (e + end) % n_el
            for c, (i, j) in enumerate(ij):
                for k in range(2):
                    ref_D[c, 4 * e + 2 * end + k] = integrate(lambda y: D(x, y, nu)[k, i, j], a, b, L, end)
                    ref_S[c, 2 * node + k] += integrate(lambda y: S(x, y, n, nu)[k, i, j], a, b, L, end)
    np.testing.assert_allclose(Dm, ref_D, atol=1e-9 * np.abs(ref_D).max())
    np.testing.assert_allclose(Sm, ref_S, atol=1e-9 * np.abs(ref_S).max())


def test_collocation_matrices_equal_quadrature():
    nu = 0.25
    H, G = kernels.assemble(NODES, nu)
    n_el = len(NODES)
    for i in range(n_el):
        x = NODES[i]
        for e in range(n_el):
            a, b, L, n = element(e)
            for end in (0, 1):
                for l in range(2):
                    for k in range(2):
                        g = integrate(lambda y: U(x, y, nu)[l, k], a, b, L, end)      # log-singular: quad copes
                        assert G[2 * i + l, 4 * e + 2 * end + k] == pytest.approx(g, abs=1e-10)
    # off-diagonal H blocks of non-adjacent nodes are plain integrals of T
    for i in range(n_el):
        x = NODES[i]
        for j in range(n_el):
            if j in (i, (i + 1) % n_el, (i - 1) % n_el):
                continue
            ref = np.zeros((2, 2))
            for e, end in ((j, 0), ((j - 1) % n_el, 1)):
                a, b, L, n = element(e)
                for l in range(2):
                    for k in range(2):
                        ref[l, k] += integrate(lambda y: T(x, y, n, nu)[l, k], a, b, L, end)
            np.testing.assert_allclose(H[2 * i:2 * i + 2, 2 * j:2 * j + 2], ref, atol=1e-10)
    # rigid translations produce no traction: every row of H sums to zero per component
    np.testing.assert_allclose(H[:, 0::2].sum(axis=1), 0, atol=1e-12)
    np.testing.assert_allclose(H[:, 1::2].sum(axis=1), 0, atol=1e-12)


def test_per_element_interior_map_sums_the_two_ends():
    pts = np.array([[0.1, 0.2], [-0.3, 0.05], [0.0, -0.4]])
    D, S = kernels.interior(pts, NODES, 0.3)
    De, Se = kernels.interior(pts, NODES, 0.3, per_element=True)
    ends = D.reshape(len(D), -1, 2, 2)                 # columns 4e + 2a + k: element e, end a, component k
    np.testing.assert_allclose(De, (ends[:, :, 0] + ends[:, :, 1]).reshape(len(D), -1), rtol=1e-13,
                               atol=1e-13 * np.abs(D).max())
    np.testing.assert_array_equal(Se, S)


def test_double_layer_kernel_equals_the_interior_kernel():
    """The S-only kernel a cached shape builds its map with is the interior kernel's S."""
    rng = np.random.default_rng(4)
    pts = rng.uniform(-0.4, 0.4, size=(40, 2))
    _, S = kernels._interior_serial(pts, NODES, 0.3, False, True)
    D0, S0 = kernels.interior(pts, NODES, 0.3, direct=False)
    assert D0.shape == (3 * len(pts), 0)
    np.testing.assert_allclose(S0, S, rtol=1e-12, atol=1e-13 * np.abs(S).max())
    S32 = kernels.double_layer(pts, NODES, 0.3, np.float32)        # a cached shape's: rounded once
    assert S32.dtype == np.float32
    np.testing.assert_allclose(S32, S, rtol=2 ** -23, atol=1e-12 * np.abs(S).max())



def test_double_layer_applied_without_its_map_equals_the_map_times_u():
    """S u without forming S (a refined check's shape keeps no map) is the map times u: at points
    far inside, and at points a hair inside the outline (near elements by the adaptive rule; the
    far rule's terms there are not added, however large). (It
    sums element by element where the map sums each node's two elements first: near a node their
    1/r parts cancel in the running sum — a millionth of the way in, to 1e-10 of the result; the
    samples it serves lie h/10 inside or more.)"""
    t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    nodes = np.column_stack([np.cos(t) * (1 + 0.3 * np.cos(3 * t)), 0.6 * np.sin(t)])
    rng = np.random.default_rng(5)
    u = rng.normal(size=2 * len(nodes))
    mid = 0.5 * (nodes + np.roll(nodes, -1, axis=0))
    pts = np.vstack([rng.uniform(-0.3, 0.3, size=(50, 2)), 0.999 * mid, (1 - 1e-6) * nodes[::5]])
    S = kernels.double_layer(pts, nodes, 0.3)
    got = kernels.double_layer_apply(pts, nodes, 0.3, u)
    ref = (S @ u).reshape(-1, 3)
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())


def test_piece_direct_term_in_closed_form_equals_quadrature_of_eq_5():
    """∫D t over straight pieces (closed form) against quad of Eq. 5, at points far from, near to,
    beside the line of, and very close to a piece; and against the kernels' adaptive quadrature."""
    nu = 0.3
    pieces = np.array([[0.0, 0.0, 1.0, 0.1], [1.3, 0.9, 0.4, 1.2], [-0.2, 0.6, 0.0, 0.0]])
    traction = np.array([[0.3, -1.0], [1.0, 0.5], [-0.4, 0.2]])
    pts = np.array([[0.5, 0.5], [0.5, 0.06], [1.5, 0.15], [0.02, 0.05], [0.45, 0.0451], [3.0, -2.0]])
    got = kernels.load_stress(pts, pieces, traction, nu)
    ref = np.zeros_like(got)
    for p, x in enumerate(pts):
        for (ax, ay, bx, by), t in zip(pieces, traction):
            a, b = np.array([ax, ay]), np.array([bx, by])
            L = np.linalg.norm(b - a)
            for c, (i, j) in enumerate([(0, 0), (1, 1), (0, 1)]):
                f = lambda s: np.einsum("k,k->", D(x, a + s * (b - a), nu)[:, i, j], t) * L
                ref[p, c] += quad(f, 0, 1, limit=400, epsabs=1e-13, epsrel=1e-12, points=[0.45])[0]
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-11 * np.abs(ref).max())
    np.testing.assert_allclose(got, kernels.load_stress_quadrature(pts, pieces, traction, nu), rtol=1e-8,
                               atol=1e-10 * np.abs(ref).max())


def test_piece_rhs_in_closed_form_equals_quadrature_of_the_kelvin_displacement():
    """∫U t over pieces (closed form) at nodes off a piece, at its end and inside it (the log
    singularity), against quad of U."""
    nu = 0.3
    pieces = np.array([[0.0, 0.0, 1.0, 0.1], [1.3, 0.9, 0.4, 1.2]])
    traction = np.array([[0.3, -1.0], [1.0, 0.5]])
    nodes = np.array([[0.5, 0.05], [1.0, 0.1], [0.2, 0.6], [1.3, 0.9], [-0.5, -0.3]])
    got = kernels.load_rhs(nodes, pieces, traction, nu)
    ref = np.zeros_like(got)
    for i, x in enumerate(nodes):
        for (ax, ay, bx, by), t in zip(pieces, traction):
            a, b = np.array([ax, ay]), np.array([bx, by])
            L = np.linalg.norm(b - a)
            for l in range(2):
                f = lambda s: (U(x, a + s * (b - a), nu) @ t)[l] * L
                ref[2 * i + l] += quad(f, 0, 1, limit=400, epsabs=1e-13, epsrel=1e-12, points=[0.5])[0]
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-11 * np.abs(ref).max())
    np.testing.assert_allclose(got, kernels.load_rhs_quadrature(nodes, pieces, traction, nu), rtol=1e-9,
                               atol=1e-11 * np.abs(ref).max())


def test_float32_matvec_sums_in_double():
    rng = np.random.default_rng(7)
    A = rng.normal(size=(37, 23)).astype(np.float32)
    x = rng.normal(size=23) * 1e3
    np.testing.assert_allclose(kernels.matvec32(A, x), A.astype(float) @ x, rtol=1e-13, atol=1e-12)


def test_collocation_H_alone_equals_the_full_assembly():
    """A cached shape's H (the vectorised kernel, no G) is the full assembly's H."""
    t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    nodes = np.column_stack([np.cos(t) * (1 + 0.3 * np.cos(3 * t)), 0.6 * np.sin(t)])
    H, G = kernels.assemble(nodes, 0.3)
    H0, G0 = kernels.assemble(nodes, 0.3, with_G=False)
    assert G0.shape == (80, 0)
    np.testing.assert_allclose(H0, H, rtol=1e-12, atol=1e-13 * np.abs(H).max())
