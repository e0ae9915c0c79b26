"""Section 4: BEM against FEM (scikit-fem P2) on the Brazilian disc — each method's coarsest
discretisation reaching a stress error of 1e-3, and the ratio of their times."""
from __future__ import annotations

import time

import numpy as np

import granbreak as gb
from granbreak.testing import disc_points
from harness import ms, rounds, table, target
from problems import NU, R, brazilian, michell, rel_error

SIZES = {"full": dict(repeats_fem=3, fem_bem_elements=(16, 24, 32, 48, 64, 96, 128, 192, 256),
                      fem_nref=(4, 5, 6, 7)),
         "quick": dict(fem_nref=(4, 5, 6), repeats_fem=1),
         "tiny": dict(fem_bem_elements=(16, 32), fem_nref=(4,), repeats_fem=1)}
TARGETS = {"fem_ratio": 20.0}   # FEM time / BEM time at equal accuracy (≥)
W_FEM = 0.1 * R
GOAL = 1e-3
def fem_stress(nref, pts):
    """scikit-fem P2 plane-stress solution of the Brazilian disc, stress (M,3) at pts.

    MeshTri.init_circle(nref); the boundary nodes nearest the four arc ends are moved onto them so
    the loaded facets are exactly the arcs' chords; uniform traction F/(chord length) on them;
    rigid modes removed by pinning the centre node (both components) and the y-component of the
    node at (R, 0) (the load is exactly equilibrated, so the pins carry no force). The gradient of
    P2 is P1 per triangle, so its L2 projection on discontinuous P1 is exact; probed at the points.
    """
    from skfem import (Basis, ElementTriDG, ElementTriP1, ElementTriP2, ElementVector, FacetBasis,
                       LinearForm, MeshTri, asm, condense, solve)
    from skfem.helpers import sym_grad
    from skfem.models.elasticity import linear_elasticity

    m = MeshTri.init_circle(nref)
    p = m.p.copy()
    b = m.boundary_nodes()
    ang = np.arctan2(p[1, b], p[0, b])
    half = W_FEM / (2 * R)
    for c in (np.pi / 2, -np.pi / 2):
        for e in (c - half, c + half):
            k = b[np.argmin(np.abs(np.angle(np.exp(1j * (ang - e)))))]
            p[:, k] = R * np.cos(e), R * np.sin(e)
    m = MeshTri(p, m.t)
    el = ElementVector(ElementTriP2())
    basis = Basis(m, el, intorder=4)
    E = 1.0
    lam = E * NU / (1 - NU**2)              # plane-stress λ*
    mu = E / (2 * (1 + NU))
    K = asm(linear_elasticity(lam, mu), basis)
    bf = m.boundary_facets()
    mid = m.p[:, m.facets[:, bf]].mean(axis=1)
    fang = np.arctan2(mid[1], mid[0])
    f = np.zeros(basis.N)
    for c, F in ((np.pi / 2, (0.0, -1.0)), (-np.pi / 2, (0.0, 1.0))):
        sel = bf[np.abs(np.angle(np.exp(1j * (fang - c)))) < half]
        if len(sel) == 0:
            raise ValueError(f"init_circle({nref}) is too coarse for a contact of width {W_FEM}; use n >= 4.")
        L = np.linalg.norm(m.p[:, m.facets[0, sel]] - m.p[:, m.facets[1, sel]], axis=0).sum()
        tr = np.array(F) / L

        @LinearForm
        def traction(v, w, tr=tr):
            return tr[0] * v[0] + tr[1] * v[1]

        f += asm(traction, FacetBasis(m, el, facets=sel, intorder=4))
    ic = int(np.argmin(np.linalg.norm(m.p, axis=0)))
    ir = int(np.argmin(np.linalg.norm(m.p - np.array([[R], [0.0]]), axis=0)))
    nd = basis.nodal_dofs
    u = solve(*condense(K, f, D=np.array([nd[0, ic], nd[1, ic], nd[1, ir]])))
    b0 = basis.with_element(ElementTriDG(ElementTriP1()))
    eps = sym_grad(basis.interpolate(u))
    tr_e = eps[0, 0] + eps[1, 1]
    comps = [b0.project(2 * mu * eps[0, 0] + lam * tr_e), b0.project(2 * mu * eps[1, 1] + lam * tr_e),
             b0.project(2 * mu * eps[0, 1])]
    P = b0.probes(pts.T)
    return np.column_stack([P @ s for s in comps]), m.t.shape[1]


def section(cfg, res):
    """Markdown of section 4; res["fem"]["ratio"] gets FEM time / BEM time at the goal accuracy."""
    try:
        import skfem
    except ImportError:
        return ("## 4. BEM vs FEM\n\nSkipped: scikit-fem is not installed "
                "(`pip install scikit-fem`, the `bench` extra).")
    goal = GOAL
    pts, _ = disc_points(1000, 0.5 * R, seed=3)
    exact, centre = michell(pts, W_FEM)
    v = gb.geometry.disc_polygon(R, 4096)
    contacts = brazilian(W_FEM)
    gb.bem.solve(v, contacts, pts[:10], NU, elements=16)
    bem_rows, bem_pick = [], None
    for n in cfg["fem_bem_elements"]:
        t0 = time.perf_counter()
        s = gb.bem.solve(v, contacts, pts, NU, elements=n).stress
        dt = time.perf_counter() - t0
        err = rel_error(s, exact, centre).max()
        bem_rows.append([n, err, ms(dt)])
        if err <= goal:
            bem_pick = (n, err)
            break
    fem_stress(4, pts[:5])                              # imports, first-call overheads
    fem_rows, fem_pick = [], None
    for nref in cfg["fem_nref"]:
        t0 = time.perf_counter()
        s, ntri = fem_stress(nref, pts)
        dt = time.perf_counter() - t0
        err = rel_error(s, exact, centre).max()
        fem_rows.append([nref, ntri, err, ms(dt)])
        if err <= goal:
            fem_pick = (nref, err, dt, ntri)
            break
    if fem_pick is None:            # not reached within the sizes tried: compare with the finest
        nref, ntri, err, dt = fem_rows[-1]
        fem_pick = (nref, err, float(dt) / 1e3, ntri)
    out = ["## 4. BEM vs FEM (Brazilian disc, contact width 0.1 R, error over r ≤ 0.5 R, 1000 points)", "",
           f"Goal: max error ≤ {goal:g} of the largest centre stress component vs the distributed Michell "
           f"solution. FEM: scikit-fem {skfem.__version__}, P2 triangles on `MeshTri.init_circle(n)`, plane stress, "
           "direct sparse solve (`skfem.solve`), stress by exact DG-P1 projection and probing. Both timings "
           "include everything from the geometry to the stress at the 1000 points.", "",
           "Search (single runs):", "",
           table(["BEM elements", "error", "time [ms]"], bem_rows), "",
           table(["FEM refinements n", "triangles", "error", "time [ms]"], fem_rows), ""]
    if bem_pick is None:
        out.append("BEM did not reach the goal within the element counts tried; no ratio.")
        return "\n".join(out)
    n, e_bem = bem_pick
    nref, e_fem, t_fem_single, ntri = fem_pick
    tasks = {"bem": lambda: gb.bem.solve(v, contacts, pts, NU, elements=n)}
    reps = cfg["repeats_fem"]
    if reps > 1 and t_fem_single < 30:
        tasks["fem"] = lambda: fem_stress(nref, pts)
        tm = rounds(tasks, reps)
        t_fem = tm["fem"]
    else:
        tm = rounds(tasks, cfg["repeats_big"])
        t_fem = t_fem_single
    ratio = t_fem / tm["bem"]
    res["fem"] = {"ratio": ratio}
    reached = "reached" if e_fem <= goal else "NOT reached (finest tried)"
    out += [table(["method", "size", "error", "time [ms]"],
                  [["BEM", f"{n} elements", e_bem, ms(tm["bem"])],
                   ["FEM P2", f"n = {nref} ({ntri} triangles), goal {reached}", e_fem, ms(t_fem)]]), "",
            f"FEM time / BEM time at the goal accuracy: **{ratio:.3g}** (target ≥ {TARGETS['fem_ratio']:g}; "
            f"medians of {reps if 'fem' in tasks else 1} FEM and {reps if 'fem' in tasks else cfg['repeats_big']} "
            "BEM runs, interleaved)."]
    return "\n".join(out)



def targets(res):
    if "fem" not in res:
        return []
    return [target("FEM / BEM time at 1e-3", res["fem"]["ratio"], TARGETS["fem_ratio"], "x", "min")]
