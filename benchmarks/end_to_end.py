"""Section 5: end to end on a shipped scenario, the landscape criterion against the averaged-stress
baseline. The measurement is benchmarks/dem.py (also runnable alone); this module gives it the
driver's contract: its sizes per mode and its target row."""
from __future__ import annotations

import dem
from harness import target

SIZES = {"full": dict(dem_scenario="oedometer_small", dem_grains=None, repeats_dem=2, dem_warmup=True),
         "quick": dict(repeats_dem=1),
         "tiny": dict(dem_grains=8, repeats_dem=1, dem_warmup=False)}   # the code path only
TARGETS = {"dem_ratio": dem.TARGET}   # end-to-end wall time, landscape / averaged stress (≤)


def section(cfg, res):
    """Markdown of section 5; res["dem"] gets the wall-time ratio (and the ratio per DEM step)."""
    return dem.section(cfg, res)


def targets(res):
    if "dem" not in res:
        return []
    return [target("end to end, landscape / averaged-stress wall time", res["dem"]["ratio"],
                   TARGETS["dem_ratio"], "x")]
