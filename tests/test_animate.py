"""The compression movie, drawn from a run's VTK files: one frame per file, read back."""
import csv

import imageio.v2 as imageio
import numpy as np
import pytest

from granbreak.dem.animate import animate, render_frames
from granbreak.dem.vtk import read_pvd
from tiny_run import tiny_run


@pytest.fixture(scope="module")
def movie_run():
    return tiny_run(movie=True)            # movie = true writes the VTK files it is drawn from


def test_movie_true_writes_mp4_with_one_frame_per_stage(movie_run):
    stages = list(csv.DictReader(open(movie_run / "ncl.csv")))
    assert len(read_pvd(movie_run / "grains.pvd")) == len(stages) == 3
    reader = imageio.get_reader(movie_run / "compression.mp4")
    assert reader.count_frames() == 3
    assert reader.get_meta_data()["size"] == (800, 800)


def test_gif_and_colours(movie_run, tmp_path):
    path = animate(movie_run, color="load_factor", fmt="gif")
    assert path.name == "compression.gif"
    frames = imageio.mimread(path)
    assert len(frames) == 3
    # the frames differ (the piston moves, grains break), and colouring changes the pixels
    by_gen = render_frames(movie_run, "generation")
    by_d = render_frames(movie_run, "d")
    assert not np.array_equal(by_gen[0], by_gen[-1])
    assert not np.array_equal(by_gen[-1], by_d[-1])


def test_bad_arguments(movie_run, tmp_path):
    with pytest.raises(ValueError, match="color"):
        render_frames(movie_run, "colour")
    with pytest.raises(ValueError, match="grains.pvd"):
        animate(tmp_path)
    with pytest.raises(ValueError, match="fps"):
        animate(movie_run, fps=0)
    with pytest.raises(ValueError, match="fmt"):
        animate(movie_run, fmt="avi")
