"""Fixtures shared by the test modules."""
import pytest

from tiny_run import skip_figures


@pytest.fixture
def no_figures(monkeypatch):
    """DEM runs in this test write no figures (everything else as usual)."""
    import granbreak.dem.run as dem_run
    monkeypatch.setattr(dem_run, "write_figures", skip_figures)
