"""Test support shared by the tests and the benchmarks: seeded grains (grains), closed-form
solutions (oracles) and plain twins of the numba kernels (references)."""
from .grains import (D_GRAIN, KINDS, SUITE, Case, cases, ellipse_polygon, equilibrate, grain,  # noqa: F401
                     random_contacts, suite)
from .oracles import (disc_points, equilibrated, hondros_horizontal, hondros_vertical, michell,  # noqa: F401
                      michell_spread, spread)
from .references import (derivatives_reference, merge_tree_reference, smallest_piece_reference,  # noqa: F401
                         trace_ridge_reference, tree_path_reference)
