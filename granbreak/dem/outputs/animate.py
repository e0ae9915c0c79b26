"""A movie of a compression run, drawn from its ParaView files (not by re-running the DEM).

One frame per file of DIR/grains.pvd (each stage end, and every `vtk_every` steps if the run
wrote those): grains coloured by generation (or d, strength, load factor), the contact-force
network over them (line width ∝ force), σ_v, e and the stage in a corner. Written with imageio to
DIR/compression.mp4 through the ffmpeg that imageio-ffmpeg ships, or to DIR/compression.gif where
no ffmpeg can be had.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from granbreak.dem.outputs.vtk import read_pvd

COLORS = ("generation", "d", "strength", "load_factor")
FRAME_PX = 800                      # frames are FRAME_PX square (a multiple of 16 for H.264)


def _ffmpeg_available() -> bool:
    try:
        import imageio_ffmpeg
        return Path(imageio_ffmpeg.get_ffmpeg_exe()).is_file()
    except (ImportError, RuntimeError, OSError):
        return False


def _frames(run_dir: Path):
    """(grain mesh, contact mesh or None, fields dict) for each data set of the run's series."""
    import meshio
    grains = read_pvd(run_dir / "grains.pvd")
    contacts = read_pvd(run_dir / "contacts.pvd") if (run_dir / "contacts.pvd").is_file() else []
    by_time = dict(contacts)
    for t, path in grains:
        g = meshio.read(path)
        c = meshio.read(by_time[t]) if t in by_time else None
        fields = {k: float(np.ravel(v)[0]) for k, v in g.field_data.items()}
        yield g, c, fields


def _polygons_and_values(mesh, color: str):
    polys, vals = [], []
    for block, values in zip(mesh.cells, mesh.cell_data[color]):
        xy = mesh.points[block.data][..., :2]
        polys.extend(xy)
        vals.append(np.asarray(values, dtype=float))
    return polys, (np.concatenate(vals) if vals else np.zeros(0))


def _norm(color: str, frames_values: list):
    """A colour map and norm fixed over the whole movie (log scale for strength, load factor)."""
    from matplotlib import colors as mcolors, colormaps
    allv = np.concatenate(frames_values) if frames_values else np.zeros(0)
    finite = allv[np.isfinite(allv) & (allv > 0 if color in ("strength", "load_factor") else True)]
    if color == "generation":
        top = int(finite.max()) if len(finite) else 0
        cmap = colormaps["viridis"].resampled(top + 1)
        return cmap, mcolors.BoundaryNorm(np.arange(-0.5, top + 1.5), top + 1)
    cmap = colormaps["viridis" if color != "load_factor" else "magma"].with_extremes(
        bad="lightgrey")                               # inf: unbreakable / never checked
    lo, hi = (float(finite.min()), float(finite.max())) if len(finite) else (1.0, 2.0)
    hi = hi if hi > lo else lo * 1.01 + 1e-30
    if color in ("strength", "load_factor"):
        return cmap, mcolors.LogNorm(lo, hi)
    return cmap, mcolors.Normalize(lo, hi)


_LABEL = {"generation": "generation", "d": "d [m]", "strength": "strength ε [Pa]",
          "load_factor": "load factor at last check"}


def render_frames(run_dir, color: str = "generation"):
    """RGB frames (list of (FRAME_PX, FRAME_PX, 3) uint8 arrays) of a run's VTK series."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection, PolyCollection
    from matplotlib.patches import Rectangle
    if color not in COLORS:
        raise ValueError(f"color must be one of {', '.join(COLORS)}, got {color!r}.")
    run_dir = Path(run_dir)
    if not (run_dir / "grains.pvd").is_file():
        raise ValueError(f"{run_dir}: no grains.pvd; run the scenario with [output] vtk = true "
                         "(or granbreak run --vtk) to write the files the movie is drawn from.")
    frames = list(_frames(run_dir))
    if not frames:
        raise ValueError(f"{run_dir / 'grains.pvd'} lists no files.")
    data = [(_polygons_and_values(g, color), c, f) for g, c, f in frames]
    cmap, norm = _norm(color, [v for (_, v), _, _ in data])
    width = max(f["box_width"] for _, _, f in data)
    height = max(f["box_height"] for _, _, f in data)
    fmax = max((float(c.cell_data["force"][0].max()) for _, c, _ in data
                if c is not None and len(c.cell_data["force"][0])), default=1.0)
    dpi = 100
    out = []
    for (polys, vals), contacts, f in data:
        fig = plt.figure(figsize=(FRAME_PX / dpi, FRAME_PX / dpi), dpi=dpi)
        ax = fig.add_axes([0.11, 0.07, 0.68, 0.88])
        cax = fig.add_axes([0.82, 0.12, 0.03, 0.6])
        shown = np.where(np.isfinite(vals), vals, np.nan)
        pc = PolyCollection(polys, array=np.ma.masked_invalid(shown), cmap=cmap, norm=norm,
                            edgecolors="k", linewidths=0.3)
        ax.add_collection(pc)
        if contacts is not None and len(contacts.cells[0].data):
            seg = contacts.points[contacts.cells[0].data][..., :2]
            force = contacts.cell_data["force"][0]
            ax.add_collection(LineCollection(seg, linewidths=0.3 + 4.0 * force / fmax,
                                             colors="firebrick", alpha=0.85))
        ax.add_patch(Rectangle((0, f["box_height"]), width, 0.04 * height, color="dimgrey"))
        ax.plot([0, 0, width, width], [1.05 * height, 0, 0, 1.05 * height], "k-", lw=1.5)
        ax.set_xlim(-0.03 * width, 1.03 * width)
        ax.set_ylim(-0.03 * height, 1.08 * height)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        fig.text(0.79, 0.95, f"σ_v = {f['sigma_v']:.3g} Pa\ne = {f['void_ratio']:.4f}\n"
                 f"stage {int(f['stage'])}\nstep {int(f['step'])}", va="top", ha="left",
                 fontsize=9, bbox=dict(boxstyle="round", facecolor="white", alpha=0.85))
        cb = fig.colorbar(pc, cax=cax, label=_LABEL[color])
        if color == "generation":
            cb.set_ticks(np.arange(norm.Ncmap))
        fig.canvas.draw()
        out.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
        plt.close(fig)
    return out


def animate(run_dir, color: str = "generation", fps: float | None = None,
            fmt: str | None = None) -> Path:
    """Write DIR/compression.mp4 (or .gif: fmt "gif", or no ffmpeg) from the run's VTK series.

    fps: frames per second (default 2 for up to 20 frames, else 10). Returns the file written."""
    if fmt not in (None, "mp4", "gif"):
        raise ValueError(f"fmt must be 'mp4', 'gif' or None (mp4 where ffmpeg exists), got {fmt!r}.")
    if fps is not None and not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}.")
    import imageio.v2 as imageio
    frames = render_frames(run_dir, color)
    fps = fps or (2 if len(frames) <= 20 else 10)
    fmt = fmt or ("mp4" if _ffmpeg_available() else "gif")
    path = Path(run_dir) / f"compression.{fmt}"
    if fmt == "mp4":
        with imageio.get_writer(path, fps=fps, codec="libx264", quality=8,
                                macro_block_size=16, ffmpeg_log_level="error") as wr:
            for fr in frames:
                wr.append_data(fr)
    else:
        imageio.mimsave(path, frames, duration=1000.0 / fps, loop=0)
    return path
