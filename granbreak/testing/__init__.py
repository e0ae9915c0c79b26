"""Test support shared by the tests and the benchmarks: seeded grains (grains), closed-form
solutions (oracles) and plain twins of the numba kernels (references)."""
from granbreak.testing.grains import (D_GRAIN, KINDS, SUITE, Case, cases, ellipse_polygon, equilibrate, grain,  # noqa: F401
                     random_contacts, suite)
from granbreak.testing.oracles import (disc_points, equilibrated, hondros_horizontal, hondros_vertical, michell,  # noqa: F401
                      michell_spread, spread)
from granbreak.testing.references import (derivatives_reference, merge_tree_reference, project_many_reference,  # noqa: F401
                                          seed_masks_reference, trace_ridge_reference,
                                          tree_path_reference)
