"""The breakage criterion (§2.2): the merge tree of the energy landscape — damaged domains
(Eq. 2), their joins and connection points (Eq. 7) — in `tree`, and the averaged-stress baselines
(Eq. 1) it is compared with in `averaged`."""
from granbreak.criterion.averaged import AVERAGED, averaged_calibration, averaged_measure, averaged_stress, averaged_verdict
from granbreak.criterion.tree import (Join, arc_segments, contact_zones, forest, joins, merge_tree, refine_saddles,
                                      saddle_steps, seed_masks, tree_path)

CRITERIA = ("landscape",) + AVERAGED   # what BreakageModel(criterion=...) and a scenario accept

__all__ = ["AVERAGED", "CRITERIA", "Join", "arc_segments", "contact_zones", "averaged_calibration", "averaged_measure", "averaged_stress",
           "averaged_verdict", "forest", "joins", "merge_tree", "refine_saddles", "saddle_steps", "seed_masks",
           "tree_path"]
