"""The run directory: one run per directory, and nothing foreign in it.

Output names are a contract (OUTPUT_NAMES, OUTPUT_PATTERNS): ncl.csv, psd.csv, events.csv,
run.json, ncl.png, psd.png, packing_stageNN.png, cases.json, checkpoint.npz, fault.npz,
fault.png, grains.pvd, contacts.pvd, vtk/, compression.mp4 (.gif), diagnostics.md (.png, of
`granbreak diagnose`); the control run's files go to
DIR/control/.

A run holds an exclusive lock on DIR/.granbreak.lock (fcntl.flock: released when the run ends, and
by the system when its process dies) for its whole life: a second run into the same directory is
refused at once, naming the holder's pid. A directory holding another run's files (finished or
not) is refused unless `overwrite=True` (`--overwrite`), which first removes that run's files —
granbreak's output names only (`own_files`), never a file it does not know. The directory is
checked before the first step (`check_out`): writable, free, of the right kind.
"""
from __future__ import annotations

import fcntl
import os
import re
import tempfile
from pathlib import Path

from granbreak.dem.outputs.info import run_status
from granbreak.dem.protocol import checkpoint

LOCK_NAME = ".granbreak.lock"
# the files a run writes into its directory (and DIR/control/); vtk/ holds VTK_PATTERNS
OUTPUT_NAMES = ("ncl.csv", "psd.csv", "events.csv", "run.json", "ncl.png", "psd.png", "cases.json",
                checkpoint.NAME, checkpoint.FAULT_NAME, *checkpoint.UNSAFE_NAMES, "fault.png",
                "grains.pvd", "contacts.pvd", "compression.mp4", "compression.gif", "sweep.json",
                "diagnostics.md", "diagnostics.png")
OUTPUT_PATTERNS = (re.compile(r"packing_stage\d+\.png"),)
VTK_PATTERNS = (re.compile(r"(grains|contacts)_\d+\.vtu"),)
# what a write that was stopped half-way leaves: atomic_write's temporary files, the .pvd's, the
# writable-directory probe of check_out
_TEMP_PATTERNS = (re.compile(r"\.(" + "|".join(re.escape(n) for n in OUTPUT_NAMES) + r")-\w+\.tmp"),
                  re.compile(r"(grains|contacts)\.pvd\.tmp"), re.compile(r"\.write-test-\w+"))



def _dir_path(out) -> Path:
    if not isinstance(out, (str, Path)):
        raise TypeError(f"out must be a directory path, got {type(out).__name__}.")
    if str(out).strip() == "":
        raise ValueError("out must be a directory path, got ''.")
    return Path(out)


def _holder(path: Path) -> str:
    """' (pid N)' of the run holding the lock of directory `path`, as it wrote it ('' unknown)."""
    try:
        text = (path / LOCK_NAME).read_text().strip()
    except OSError:
        return ""
    return f" (pid {text})" if text.isdigit() else ""


def lock(path: Path) -> int:
    """Take the run lock of directory `path` (exclusive fcntl.flock of path/.granbreak.lock, the
    pid written into it); the file descriptor holding it. ValueError at once, naming the
    directory and the holder's pid, when another run holds it."""
    try:
        fd = os.open(path / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as err:
        raise ValueError(f"output directory {str(path)!r} cannot be written: {err.strerror or err}.") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise ValueError(f"output directory {str(path)!r} is in use by another granbreak run"
                         f"{_holder(path)}; wait for it to end or choose another directory.") from None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return fd


def unlock(fd: int):
    """Release a lock taken by `lock` (the lock file stays: removing it would let a third run lock
    a new file while a second still waits on the old one)."""
    try:
        fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def own_files(path: Path, temporary: bool = True) -> list[Path]:
    """The files granbreak's runs write that are in directory `path` (OUTPUT_NAMES,
    OUTPUT_PATTERNS, and those of control/ and vtk/; temporary: also the leftovers of an
    interrupted write), sorted; never anything else."""
    if not path.is_dir():
        return []
    found = []
    for entry in sorted(path.iterdir()):
        name = entry.name
        if entry.is_symlink():
            continue
        if entry.is_dir():
            if name == "control" and path.name != "control":
                found += own_files(entry, temporary)
            elif name == "vtk":
                found += [e for e in sorted(entry.iterdir())
                          if e.is_file() and any(p.fullmatch(e.name) for p in VTK_PATTERNS)]
        elif name in OUTPUT_NAMES or any(p.fullmatch(name) for p in OUTPUT_PATTERNS):
            found.append(entry)
        elif temporary and any(p.fullmatch(name) for p in _TEMP_PATTERNS):
            found.append(entry)
    return found


def remove_own_files(path: Path) -> list[Path]:
    """Remove granbreak's output files from directory `path` (see `own_files`), and the folders
    vtk/ and control/ when that leaves them empty; the files it does not know stay. Returns
    the files removed."""
    gone = own_files(path)
    for f in gone:
        f.unlink(missing_ok=True)
    for folder in (path / "control" / "vtk", path / "control", path / "vtk"):
        if folder.is_dir() and not folder.is_symlink() and not any(folder.iterdir()):
            folder.rmdir()
    return gone


def refuse_other_run(path: Path):
    """ValueError when directory `path` holds another run's files (see `own_files`)."""
    found = own_files(path, temporary=False)
    if not found:
        return
    status = run_status(path, strict=False)
    names = ", ".join(str(f.relative_to(path)) for f in found[:4]) + (", ..." if len(found) > 4 else "")
    if status in ("running", "interrupted"):
        what = (f"holds an unfinished run (status {status!r}); continue it with --resume "
                f"(granbreak run --resume {path}), replace it with --overwrite, or choose another directory")
    else:
        what = (f"holds another run ({'status ' + repr(status) if status else names}); replace it "
                f"with --overwrite (overwrite=True: its granbreak files are removed first) or choose "
                f"another directory")
    raise ValueError(f"output directory {str(path)!r} {what}.")


def check_out(out, resume: bool = False, overwrite: bool = False) -> Path:
    """The output directory, proven writable and free before any work; ValueError naming it
    otherwise. Without resume it is created if needed, and must not hold another run's files
    unless `overwrite` (they are removed when the run starts, not here); with resume it must
    exist. A directory another run is writing (its lock held) is refused in every case."""
    path = _dir_path(out)
    if resume and overwrite:
        raise ValueError("resume and overwrite exclude each other: resume continues the run in the "
                         "directory, overwrite replaces it.")
    if path.exists() and not path.is_dir():
        raise ValueError(f"output directory {str(path)!r} exists and is not a directory.")
    if resume and not path.is_dir():
        raise ValueError(f"{str(path)!r}: no such directory; nothing to resume.")
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise ValueError(f"output directory {str(path)!r} cannot be written: "
                         f"{err.strerror or err}.") from None
    unlock(lock(path))                               # in use by another run: said at once
    for name in ("ncl.csv", "psd.csv", "events.csv", "run.json", "control"):
        target = path / name
        if name == "control":
            if target.exists() and not target.is_dir():
                raise ValueError(f"{str(target)!r} exists and is not a directory (the control "
                                 f"run's outputs go there).")
        elif target.is_dir():
            raise ValueError(f"{str(target)!r} is a directory; the run writes a file of that name.")
    if not resume and not overwrite:
        refuse_other_run(path)
    return path
