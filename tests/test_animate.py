"""The compression movie, drawn from a run's VTK files: one frame per file, read back."""
import csv

import imageio.v2 as imageio
import numpy as np
import pytest

from granbreak.dem.outputs.animate import animate, render_frames
from granbreak.dem.outputs.vtk import read_pvd
from tiny_run import ALL_OUTPUTS, tiny_run


@pytest.fixture(scope="module")
def movie_run():
    return tiny_run(**ALL_OUTPUTS)


def test_movie_true_writes_mp4_with_one_frame_per_file(movie_run):
    files = read_pvd(movie_run / "grains.pvd")
    assert len(files) > len(list(csv.DictReader(open(movie_run / "ncl.csv")))) == 3
    reader = imageio.get_reader(movie_run / "compression.mp4")
    assert reader.count_frames() == len(files)
    assert reader.get_meta_data()["size"] == (800, 800)


def test_gif_and_colours(movie_run, tmp_path):
    path = animate(movie_run, color="load_factor", fmt="gif")
    assert path.name == "compression.gif"
    frames = imageio.mimread(path)
    assert len(frames) == len(read_pvd(movie_run / "grains.pvd"))
    # the frames differ (the piston moves, grains break), and the colouring changes the pixels
    assert not np.array_equal(frames[0], frames[-1])
    by_generation = imageio.get_reader(movie_run / "compression.mp4").get_data(len(frames) - 1)
    diff = np.abs(by_generation.astype(int) - np.asarray(frames[-1])[..., :3].astype(int))
    assert diff.mean() > 5


def test_bad_arguments(movie_run, tmp_path):
    with pytest.raises(ValueError, match="color"):
        render_frames(movie_run, "colour")
    with pytest.raises(ValueError, match="grains.pvd"):
        animate(tmp_path)
    with pytest.raises(ValueError, match="fps"):
        animate(movie_run, fps=0)
    with pytest.raises(ValueError, match="fmt"):
        animate(movie_run, fmt="avi")
