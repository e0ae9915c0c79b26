"""Fixtures shared by the test modules."""
import pytest

from tiny_run import skip_figures


@pytest.fixture
def no_figures(monkeypatch):
    """DEM runs in this test write no figures (everything else as usual)."""
    from granbreak.dem.outputs import figures
    monkeypatch.setattr(figures, "write_figures", skip_figures)


# modules that read the shared tiny run (tests/tiny_run.py): one pytest-xdist worker runs them all,
# so the run is made once a session
TINY_RUN_READERS = {"test_animate", "test_benchmarks_dem_scale", "test_dem", "test_docs", "test_sweep",
                    "test_vtk"}


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(items):
    """Under pytest-xdist (--dist loadgroup) the tests of a module run on one worker, so its
    module fixtures run once; the readers of the tiny run share one worker."""
    for item in items:
        name = item.module.__name__
        item.add_marker(pytest.mark.xdist_group("tiny_run" if name in TINY_RUN_READERS else name))
