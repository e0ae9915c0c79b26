"""`granbreak disc`: files written, diametric normalisation, F_c grows from "2" to "4-90", Fig. 3 data."""
import csv

import numpy as np
import pytest

from granbreak import cli
from granbreak.lab import figures as disc_cli

FILES = ("fig3_diametric.png", "fig3_diametric.csv", "fig5_configurations.png", "fig5_lines.csv",
         "fig6_critical_force.png", "fig6_critical_force.csv")


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    d = tmp_path_factory.mktemp("disc")
    assert disc_cli.main(["2", "4-90", "--out", str(d), "--dpi", "50", "--quiet"]) == 0
    return d


def test_files_written(out):
    for name in FILES:
        assert (out / name).stat().st_size > 0, name


def test_fig6_diametric_is_one_for_every_criterion(out):
    fig6 = rows(out / "fig6_critical_force.csv")
    diam = {r["criterion"]: float(r["normalised"]) for r in fig6 if r["config"] == "2"}
    assert set(diam) == set(disc_cli.CRITERIA)
    assert all(v == pytest.approx(1.0, abs=1e-12) for v in diam.values())
    assert {r["config"] for r in fig6} == {"2", "4-90"}
    assert all(int(r["N"]) == (2 if r["config"] == "2" else 4) for r in fig6)


def test_landscape_critical_force_grows_with_supports(out):
    fc = {r["config"]: float(r["critical_force"]) for r in rows(out / "fig6_critical_force.csv")
          if r["criterion"] == "landscape"}
    assert fc["2"] == pytest.approx(1.0, rel=0.02)      # ε calibrated on the diametric test
    assert fc["4-90"] > fc["2"]


def test_fig3_damaged_domain_exists(out):
    r = np.array([float(x["psi_over_eps"]) for x in rows(out / "fig3_diametric.csv")])
    assert r.max() > 1.0
    assert r.min() > 0.0


def test_fig5_lines_per_config(out):
    lines = rows(out / "fig5_lines.csv")
    n = {c: len({r["line"] for r in lines if r["config"] == c}) for c in ("2", "4-90")}
    assert n["2"] >= 1 and n["4-90"] >= 1


def test_bad_name_is_a_value_error(tmp_path):
    with pytest.raises(ValueError, match="not of the form"):
        disc_cli.main(["4x90", "--out", str(tmp_path)])
    assert cli.main(["disc", "4x90", "--out", str(tmp_path)]) == 2


def test_fig6_line_is_the_mean_per_number_of_contacts(out, capsys):
    """`granbreak disc` prints the Fig. 6 ratios the README quotes: F_c/F_c(2) per N, the mean over
    the configurations of each N."""
    recs = [{"N": 2, "normalised": {"landscape": 1.0}}, {"N": 4, "normalised": {"landscape": 1.5}},
            {"N": 4, "normalised": {"landscape": 1.7}}, {"N": 3, "normalised": {"landscape": 1.444}}]
    assert disc_cli.by_n(recs) == ("Fig. 6, landscape: F_c/F_c(2) by N (mean over its configurations): "
                                   "N=2 1.00, N=3 1.44, N=4 1.60")
    fc = {r["config"]: float(r["normalised"]) for r in rows(out / "fig6_critical_force.csv")
          if r["criterion"] == "landscape"}
    assert disc_cli.main(["2", "4-90", "--out", str(out), "--dpi", "50", "--quiet"]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("Fig. 6"))
    assert line.endswith(f"N=2 {fc['2']:.2f}, N=4 {fc['4-90']:.2f}")
