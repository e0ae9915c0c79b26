"""The boundary element method for a loaded grain: the sub-particle stress (Eq. 4–6).

`mesh`: the graded boundary mesh; `kernels`: the numba integrals of the kernels D and S over
straight elements; `operator`: the cached operator of a shape, the contact loads on it and the
solve (`Analysis`, `solve`, `sub_particle_stress`).
"""
from granbreak.bem.operator import (DEFAULT_ELEMENTS, MIN_ELEMENTS, MIN_WIDTH, NARROW, ON_RESIDUAL, RESIDUAL_TOL, Analysis,
                                    Loading, Operator, PieceLoading, Solution, check_elements, check_residual,
                                    contact_intervals, default_width, kernel_nu, load, load_pieces, lu_solve,
                                    narrow, one_blas_thread, overlap_shares, per_element, resultant_matrix, scaled_elements,
                                    sliver_scale, solve,
                                    sub_particle_stress)

__all__ = ["DEFAULT_ELEMENTS", "MIN_ELEMENTS", "MIN_WIDTH", "NARROW", "ON_RESIDUAL", "RESIDUAL_TOL", "Analysis", "Loading",
           "Operator", "PieceLoading", "Solution", "check_elements", "check_residual", "contact_intervals",
           "default_width", "kernel_nu", "load", "load_pieces", "lu_solve", "narrow", "one_blas_thread", "overlap_shares",
           "per_element", "resultant_matrix", "scaled_elements", "sliver_scale", "solve", "sub_particle_stress"]
