"""granbreak diagnose: the cushioning measure against closed forms, and the run tables' counts."""
import csv
import math
import shutil

import numpy as np
import pytest

import granbreak as gb
from granbreak.dem.outputs import diagnostics as dx
from granbreak.psi import brazilian_psi

R = 0.5e-3
DISC = gb.disc_polygon(R, 256)


def test_mean_stress_of_the_brazilian_disc_is_its_tensile_stress():
    """Two diametral forces F on a disc: σ̄ = Σ r ⊗ f / V has p = F/(π R t) = σ_t(F), the stress
    the Brazilian test reports, so p_b / σ_t = 1 there (by any orientation)."""
    t, f = 1e-3, 3.0
    for a in (0.0, 0.7, 2.0):
        u = np.array([math.cos(a), math.sin(a)])
        cs = [gb.Contact(tuple(R * u), tuple(-f * u)), gb.Contact(tuple(-R * u), tuple(f * u))]
        assert dx._mean_stress(cs, math.pi * R ** 2 * t) == pytest.approx(f / (math.pi * R * t), rel=1e-12)
    assert math.isnan(dx._mean_stress([], 1.0))


@pytest.mark.parametrize("nu", [0.2, 0.3])
def test_cushioning_of_the_energy_landscape_is_capped_by_the_hydrostatic_state(nu):
    """60 equal radial forces: a uniform pressure, ψ = p √(2(1 − ν)) everywhere, so the disc breaks
    at p_b = ε / √(2(1 − ν)) and p_b / σ_t = brazilian_psi(ν) / √(2(1 − ν)): 2.65 at ν = 0.2, the
    most a grain of the energy landscape (Eq. 3, the full strain energy) gains by being bedded in
    many neighbours (2.90 at ν = 0.3). Two diametral forces: about 1 (the calibration)."""
    mat = gb.Material(nu=nu, eps=1e6, thickness=1e-3)
    model = gb.BreakageModel(mat)
    sigma_t = mat.eps / brazilian_psi(nu)
    volume = abs(gb.geometry.signed_area(DISC)) * mat.thickness
    th = 2 * np.pi * np.arange(60) / 60
    cs = [gb.Contact((R * np.cos(x), R * np.sin(x)), (-np.cos(x), -np.sin(x))) for x in th]
    cushion = model.check(DISC, cs).load_factor * dx._mean_stress(cs, volume) / sigma_t
    assert cushion == pytest.approx(brazilian_psi(nu) / math.sqrt(2 * (1 - nu)), rel=0.02)
    assert cushion < 3.0
    two = [gb.Contact((0.0, R), (0.0, -1.0)), gb.Contact((0.0, -R), (0.0, 1.0))]
    assert model.check(DISC, two).load_factor * dx._mean_stress(two, volume) / sigma_t == \
        pytest.approx(1.0, abs=0.15)


def test_diagnose_counts_every_grain_and_event_once(tmp_path):
    """On the tiny run: every initial grain is counted once in the survival table (unbroken or
    broken), the re-breakage table holds every event, and the files are written."""
    from tiny_run import ALL_OUTPUTS, tiny_run
    run = tmp_path / "run"
    shutil.copytree(tiny_run(**ALL_OUTPUTS), run, ignore=shutil.ignore_patterns("*.vtp", "*.pvd", "*.mp4",
                                                                                 "*.gif", ".granbreak.lock"))
    with open(run / "events.csv", newline="") as f:
        events = list(csv.DictReader(f))
    dg = dx.diagnose(run)
    n_initial = 12
    assert dg.survival.total.sum() == n_initial
    assert dg.survival.total.sum() - dg.survival.count.sum() == sum(int(e["generation"]) == 0 for e in events)
    assert dg.rebreakage.events.sum() + sum(int(e["generation"]) == 0 for e in events) == len(events)
    assert len(dg.d) == len(dg.load_factor) == len(dg.cushion) == len(dg.n_contacts)
    # by age: every fragment made is counted in the stage of its event, and every re-breakage once
    ba = dg.by_age
    assert ba.made.sum() == sum(int(e["n_fragments"]) for e in events)
    for s in range(len(ba.stage)):
        assert ba.made[s] == sum(int(e["n_fragments"]) for e in events if int(e["stage"]) == s)
    last = len(ba.stage) - 1
    rebroken = np.nansum([ba.made[s] * ba.broke[s, last - s] for s in range(last + 1)])
    assert rebroken == pytest.approx(sum(int(e["generation"]) > 0 for e in events))
    lp = dg.largest_piece                  # the tiny run keeps every piece in the box
    assert lp.shape == (len(events),) and np.all(np.isfinite(lp))
    assert np.all(lp <= 1 + 1e-9) and np.all(lp * np.array([int(e["n_fragments"]) for e in events]) >= 1 - 1e-9)
    checked = np.isfinite(dg.load_factor)
    assert checked.any() and np.all(dg.load_factor[checked] > 0)
    text = dx.write_diagnostics(run)
    assert text.startswith("# Diagnostics at ") and f": {len(dg.d)} grains" in text
    assert "Re-breakage by age" in text and "| made in stage | fragments | +0 |" in text
    assert "Pieces of a breakage" in text
    assert (run / "diagnostics.md").read_text() == text and (run / "diagnostics.png").stat().st_size > 10_000


def test_diagnose_names_a_directory_that_is_not_a_run(tmp_path):
    with pytest.raises(ValueError, match="events.csv"):
        dx.diagnose(tmp_path)
