"""Checkpoints of an oedometer run, and the World rebuilt from one.

A checkpoint is the run's state as plain data in one numpy archive, DIR/checkpoint.npz: numpy
arrays (the grains' vertices and convex collision pieces as flat arrays with offsets, positions,
velocities, the stages' diameters and areas, the packing, the snapshots) and one member `meta`,
a UTF-8 JSON record of everything else (the scenario, stage counters, the world's scalars, the
strength generator's state — its big integers held exactly by JSON —, the events, cases and
counters of the RunResult). Floats in JSON are written by repr, which reads back to the same
double; NaN and infinities as {"$float": "nan" | "inf" | "-inf"}. It is read with
`allow_pickle=False`: no member can hold a Python object, and loading a checkpoint runs no code
(a run directory is something people send each other). Every field is checked on load (dtype,
shape, finiteness where the run needs it, counts that agree, the format version); a failure is
one ValueError naming the file and the field. The archive is written through a temporary file
and `os.replace`, so a kill during the write leaves the previous checkpoint whole.

The checkpoints of granbreak before this format were pickles (checkpoint.pkl, fault.pkl): they
are never loaded; reading a directory that holds one says so.

pymunk keeps contact arbiters and their warm-start impulses in the space, but a rebuilt space is
not the space that was saved: shapes get new addresses, and the arbiter cache and the solver's
order follow them. So the run itself rebuilds its World from the captured state wherever a
checkpoint may be written — at every stage end and after every breakage cycle but a stage's last
— and an uninterrupted run and one resumed from any of its checkpoints step the same freshly
built worlds and end with identical CSVs. What is lost at each rebuild is the warm start of one
step.

The breakage model's per-shape cache changes only how fast a check is, not its result (a
shape's first and later checks compute the stress by the same products), so a resumed run's
cold model gives the same verdicts as the warm one of the uninterrupted run.

This module knows the Oedometer only by the attributes it reads (`capture`, `restore`) and does
not import it; the Oedometer of a checkpoint, to look at or step, is `Oedometer.from_checkpoint`.
"""
from __future__ import annotations

import io
import json
import math
import os
import tempfile
import zipfile
from dataclasses import MISSING, fields
from pathlib import Path

import numpy as np

from granbreak.dem.protocol.packing import Packing
from granbreak.dem.protocol.results import EVENT_COLUMNS, RunResult, StageRecord

FORMAT = 2
NAME = "checkpoint.npz"
FAULT_NAME = "fault.npz"
UNSAFE_NAMES = ("checkpoint.pkl", "fault.pkl")      # format 1: pickles, never loaded
KINDS = ("checkpoint", "fault")
MAGIC = "granbreak run state"
_UMASK = os.umask(0o022)
os.umask(_UMASK)


# --- capture and rebuild ----------------------------------------------------------------------
def capture(oed, next_stage: int, sigma_prev: float, broken_total: int, partial: dict | None = None) -> dict:
    """The state of Oedometer `oed` between stages, as plain data; or, with `partial` (the stage's
    next cycle, its first step, its events and relaxation counts so far), between two breakage
    cycles of stage next_stage."""
    w = oed.world
    grains, pos, ang, vel, om = w.grain_state()
    # mass and moment as add_grain takes them: the grain's own, before density scaling
    rows = [dict(gid=g.gid, vertices=np.array(g.vertices, dtype=float), mass=float(g.area),
                 moment=float(g.body.moment) / w.inertia_density(g.area), generation=g.generation, eps=float(g.eps),
                 parent=g.parent, last_lf=g.last_lf, last_load=float(g.last_load),
                 pieces=[np.array([tuple(q) for q in s.get_vertices()], dtype=float) for s in g.shapes])
            for g in grains]
    p = w.piston
    world = dict(width=w.width, wall_height=oed.wall_height, steps=w.steps, dt=w.dt,
                 collision_bias=w.space.collision_bias, damping=w.space.damping,
                 piston_force=w.piston_force, next_gid=w.next_gid,
                 piston=dict(mass=float(p.mass), position=tuple(p.position), velocity=tuple(p.velocity)))
    return dict(format=FORMAT, scenario=oed.sc.as_toml_dict(), source=oed.sc.source,
                next_stage=int(next_stage), sigma_prev=float(sigma_prev), broken_total=int(broken_total),
                partial=None if partial is None else dict(partial),
                grains=rows, position=pos.copy(), angle=ang.copy(), velocity=vel.copy(),
                angular_velocity=om.copy(), world=world, rng=oed.rng.bit_generator.state,
                initial_area=oed.initial_area, initial_mass=oed.initial_mass,
                result=oed.result)


def rebuild(oed, state: dict):
    """A new World for `oed` holding exactly the state of a checkpoint (grains in the same order,
    with the same gids, collision shapes, masses, moments, positions, angles and velocities,
    piston and stepping). The collision shapes are taken as they were, not cut again from the
    polygons: convex decomposition was 4.9 s of a 6.7 s rebuild of 840 grains."""
    ws = state["world"]
    w = oed._world(ws["width"], ws["wall_height"])
    for k, row in enumerate(state["grains"]):
        g = w.add_grain(row["vertices"], state["position"][k], float(state["angle"][k]),
                        state["velocity"][k], float(state["angular_velocity"][k]), mass=row["mass"],
                        moment=row["moment"], generation=row["generation"], eps=row["eps"],
                        parent=row["parent"], pieces=row.get("pieces"))
        g.gid, g.last_lf, g.last_load = row["gid"], row["last_lf"], row["last_load"]
    w.next_gid = ws["next_gid"]
    pk = ws["piston"]
    w.add_piston(0.0, pk["mass"])
    w.piston.position, w.piston.velocity = tuple(pk["position"]), tuple(pk["velocity"])
    w.steps, w.dt, w.piston_force = ws["steps"], ws["dt"], ws["piston_force"]
    w.space.collision_bias, w.space.damping = ws["collision_bias"], ws["damping"]
    old = getattr(oed, "world", None)
    if old is not None and hasattr(old, "step_hooks"):      # observers of the old world stay on
        w.step_hooks = list(old.step_hooks)
    return w


def restore(oed, state: dict):
    """Put checkpoint `state` into a freshly constructed Oedometer (in place of `build`)."""
    oed.wall_height = state["world"]["wall_height"]
    oed.world = rebuild(oed, state)
    try:
        oed.rng.bit_generator.state = state["rng"]
    except (TypeError, ValueError, KeyError) as err:
        raise ValueError(f"checkpoint field 'rng' is not a state of the run's generator: {err}") from None
    oed.initial_area, oed.initial_mass = state["initial_area"], state["initial_mass"]
    oed.result = state["result"]
    oed.packing = oed.result.packing


# --- files ------------------------------------------------------------------------------------
def atomic_write(path: str | Path, data: bytes):
    """Write `data` to `path` through a temporary file in the same directory, fsync and
    os.replace: a reader, or a kill at any moment, finds the old file or the new one whole."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}-", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)          # mkstemp's 0600 would hide the file from others
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write(directory: str | Path, state: dict, name: str = NAME, run_id: str = "",
          kind: str = "checkpoint") -> Path:
    """Write `state` (as `capture` returns it) to directory/name atomically; run_id: the run the
    state belongs to (run.json's), kind: "checkpoint" (resumable) or "fault" (a failing state,
    for inspection)."""
    path = Path(directory) / name
    atomic_write(path, encode(state, run_id, kind))
    return path


def read(directory: str | Path, name: str = NAME) -> dict | None:
    """The state in directory/name (as `capture` returned it, with its "run_id" and "kind"), or
    None when there is none; ValueError (one line naming the file and the field) when the file is
    not a sound checkpoint of this format, or when the directory holds a checkpoint of the old
    pickle format instead."""
    data = read_raw(directory, name)
    return None if data is None else decode(data, str(Path(directory) / name))


def read_raw(directory: str | Path, name: str = NAME) -> bytes | None:
    """The bytes of directory/name, None when there is none; ValueError when the directory holds
    the old pickle checkpoint (checkpoint.pkl, fault.pkl) in its place: it is never loaded."""
    directory = Path(directory)
    path = directory / name
    if not path.is_file():
        old = directory / (UNSAFE_NAMES[0] if name == NAME else UNSAFE_NAMES[1])
        if name in (NAME, FAULT_NAME) and old.is_file():
            raise ValueError(f"{old}: a checkpoint in the old pickle format, which can run code when "
                             f"loaded; granbreak no longer loads it (start the run again).")
        return None
    try:
        return path.read_bytes()
    except OSError as err:
        raise ValueError(f"{path}: cannot be read: {err.strerror or err}.") from None


def load(path: str | Path) -> dict:
    """The state in checkpoint file `path`, every field checked (see `read`)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise ValueError(f"{path}: cannot be read: {err.strerror or err}.") from None
    return decode(data, str(path))


# --- encoding ---------------------------------------------------------------------------------
def _plain(x):
    """x as JSON values: numpy scalars to Python, tuples to lists, non-finite floats tagged."""
    if x is None or isinstance(x, (bool, str)):
        return x
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else {"$float": repr(x)}
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_plain(v) for v in (x.tolist() if isinstance(x, np.ndarray) else x)]
    raise TypeError(f"a checkpoint holds plain data only, not {type(x).__name__}.")


_NONFINITE = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


def _unplain(x):
    if isinstance(x, dict):
        if len(x) == 1 and "$float" in x and x["$float"] in _NONFINITE:
            return _NONFINITE[x["$float"]]
        return {k: _unplain(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_unplain(v) for v in x]
    return x


def _ragged(items, width: int = 2):
    """Offsets (k+1,) int64 and the rows of all `items` stacked ((n, width) float)."""
    counts = [len(a) for a in items]
    off = np.zeros(len(items) + 1, dtype=np.int64)
    np.cumsum(counts, out=off[1:])
    flat = (np.concatenate([np.asarray(a, dtype=float).reshape(-1, width) for a in items])
            if items else np.zeros((0, width)))
    return off, flat


_ARRAY_FIELDS = {"d", "area"}             # the StageRecord fields held as arrays


def encode(state: dict, run_id: str = "", kind: str = "checkpoint") -> bytes:
    """The .npz bytes of a captured state (see the module docstring for the layout)."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}.")
    rows, res = state["grains"], state["result"]
    a = {}
    a["grain_gid"] = np.array([r["gid"] for r in rows], dtype=np.int64)
    a["grain_generation"] = np.array([r["generation"] for r in rows], dtype=np.int64)
    a["grain_parent"] = np.array([r["parent"] for r in rows], dtype=np.int64)
    for key in ("mass", "moment", "eps", "last_load"):
        a[f"grain_{key}"] = np.array([r[key] for r in rows], dtype=float)
    a["grain_checked"] = np.array([r["last_lf"] is not None for r in rows], dtype=bool)
    a["grain_last_lf"] = np.array([0.0 if r["last_lf"] is None else r["last_lf"] for r in rows], dtype=float)
    a["grain_vertex_offsets"], a["grain_vertices"] = _ragged([r["vertices"] for r in rows])
    a["grain_piece_offsets"] = _counts_offsets([len(r["pieces"]) for r in rows])
    a["piece_vertex_offsets"], a["piece_vertices"] = _ragged([p for r in rows for p in r["pieces"]])
    a["position"] = np.asarray(state["position"], dtype=float).reshape(-1, 2)
    a["angle"] = np.asarray(state["angle"], dtype=float).reshape(-1)
    a["velocity"] = np.asarray(state["velocity"], dtype=float).reshape(-1, 2)
    a["angular_velocity"] = np.asarray(state["angular_velocity"], dtype=float).reshape(-1)
    stages = res.stages
    a["stage_offsets"] = _counts_offsets([len(s.d) for s in stages])
    a["stage_d"] = np.concatenate([np.asarray(s.d, dtype=float) for s in stages]) if stages else np.zeros(0)
    a["stage_area"] = (np.concatenate([np.asarray(s.area, dtype=float) for s in stages])
                       if stages else np.zeros(0))
    snaps = res.snapshots
    a["snapshot_offsets"] = _counts_offsets([len(s[2]) for s in snaps])
    a["snapshot_vertex_offsets"], a["snapshot_vertices"] = _ragged([p for s in snaps for p in s[2]])
    a["snapshot_generations"] = np.array([g for s in snaps for g in s[3]], dtype=np.int64)
    pk = res.packing
    a["packing_vertex_offsets"], a["packing_vertices"] = _ragged([] if pk is None else pk.polygons)
    a["packing_positions"] = (np.zeros((0, 2)) if pk is None else
                              np.asarray(pk.positions, dtype=float).reshape(-1, 2))
    a["packing_angles"] = np.zeros(0) if pk is None else np.asarray(pk.angles, dtype=float).reshape(-1)
    scalars = {f.name: getattr(res, f.name) for f in fields(RunResult)
               if f.name not in ("stages", "snapshots", "packing")}
    scalars["stages"] = [{f.name: getattr(s, f.name) for f in fields(StageRecord)
                          if f.name not in _ARRAY_FIELDS} for s in stages]
    scalars["snapshots"] = [dict(stage=s[0], sigma_v=s[1], width=s[4], height=s[5]) for s in snaps]
    scalars["packing"] = None if pk is None else dict(width=pk.width, top=pk.top)
    meta = dict(magic=MAGIC, format=FORMAT, kind=kind, run_id=str(run_id), scenario=state["scenario"],
                source=state["source"], next_stage=state["next_stage"], sigma_prev=state["sigma_prev"],
                broken_total=state["broken_total"], partial=state.get("partial"), world=state["world"],
                rng=state["rng"], initial_area=state["initial_area"], initial_mass=state["initial_mass"],
                result=scalars)
    text = json.dumps(_plain(meta), allow_nan=False, ensure_ascii=False)
    a["meta"] = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
    buf = io.BytesIO()
    np.savez(buf, **a)
    return buf.getvalue()


def _counts_offsets(counts) -> np.ndarray:
    off = np.zeros(len(counts) + 1, dtype=np.int64)
    np.cumsum(np.asarray(counts, dtype=np.int64), out=off[1:])
    return off


# --- decoding and its checks ------------------------------------------------------------------
ARRAYS = {  # name: (dtype kind, trailing shape after the leading count)
    "meta": ("u", ()), "grain_gid": ("i", ()), "grain_generation": ("i", ()), "grain_parent": ("i", ()),
    "grain_mass": ("f", ()), "grain_moment": ("f", ()), "grain_eps": ("f", ()),
    "grain_last_load": ("f", ()), "grain_checked": ("b", ()), "grain_last_lf": ("f", ()),
    "grain_vertex_offsets": ("i", ()), "grain_vertices": ("f", (2,)),
    "grain_piece_offsets": ("i", ()), "piece_vertex_offsets": ("i", ()), "piece_vertices": ("f", (2,)),
    "position": ("f", (2,)), "angle": ("f", ()), "velocity": ("f", (2,)), "angular_velocity": ("f", ()),
    "stage_offsets": ("i", ()), "stage_d": ("f", ()), "stage_area": ("f", ()),
    "snapshot_offsets": ("i", ()), "snapshot_vertex_offsets": ("i", ()), "snapshot_vertices": ("f", (2,)),
    "snapshot_generations": ("i", ()),
    "packing_vertex_offsets": ("i", ()), "packing_vertices": ("f", (2,)), "packing_positions": ("f", (2,)),
    "packing_angles": ("f", ()),
}


class _Checker:
    """One-line ValueErrors naming the file and the field."""

    def __init__(self, where: str):
        self.where = where

    def fail(self, field: str, what: str):
        raise ValueError(f"{self.where}: field '{field}' {what}.")

    def int(self, field, v, lo=None, hi=None) -> int:
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(field, f"must be an integer, got {_short(v)}")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            self.fail(field, f"= {v} is out of range [{lo}, {hi if hi is not None else '∞'}]")
        return v

    def float(self, field, v, lo=-math.inf, hi=math.inf, finite=True, nan=False, open_lo=False) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(field, f"must be a number, got {_short(v)}")
        v = float(v)
        if math.isnan(v):
            if not nan:
                self.fail(field, "is NaN")
            return v
        if finite and not math.isfinite(v):
            self.fail(field, f"must be finite, got {v!r}")
        if v < lo or v > hi or (open_lo and v == lo):
            self.fail(field, f"= {v!r} is out of range {'(' if open_lo else '['}{lo!r}, {hi!r}]")
        return v

    def bool(self, field, v) -> bool:
        if not isinstance(v, bool):
            self.fail(field, f"must be true or false, got {_short(v)}")
        return v

    def str(self, field, v) -> str:
        if not isinstance(v, str):
            self.fail(field, f"must be a string, got {_short(v)}")
        return v

    def dict(self, field, v, keys, optional=()) -> dict:
        if not isinstance(v, dict):
            self.fail(field, f"must be a record, got {_short(v)}")
        missing = [k for k in keys if k not in v]
        if missing:
            self.fail(f"{field}.{missing[0]}", "is missing")
        extra = [k for k in v if k not in keys and k not in optional]
        if extra:
            self.fail(f"{field}.{extra[0]}", "is unknown")
        return v

    def list(self, field, v) -> list:
        if not isinstance(v, list):
            self.fail(field, f"must be a list, got {_short(v)}")
        return v

    def offsets(self, field, off, n_items: int, total: int, min_count: int = 0):
        if off.shape != (n_items + 1,):
            self.fail(field, f"has {len(off)} entries for {n_items} items (expected {n_items + 1})")
        if off[0] != 0 or off[-1] != total:
            self.fail(field, f"must run from 0 to {total} (the rows it indexes), runs from {off[0]} to {off[-1]}")
        if np.any(np.diff(off) < min_count):
            self.fail(field, f"gives an item fewer than {min_count} rows")

    def finite(self, field, arr):
        if not np.all(np.isfinite(arr)):
            self.fail(field, f"holds {int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))} NaN or infinite value(s)")


def _short(v) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _split(off, flat):
    return [flat[off[k]:off[k + 1]] for k in range(len(off) - 1)]


def _memory_bytes() -> int:
    from granbreak.dem.protocol.scenario import machine_memory
    return machine_memory()


def decode(data: bytes, where: str = "<checkpoint>") -> dict:
    """The state held by checkpoint bytes `data` (read with allow_pickle=False), every field
    checked; ValueError naming `where` and the field otherwise."""
    ck = _Checker(where)
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
        members = zf.infolist()
    except (zipfile.BadZipFile, OSError, ValueError) as err:
        raise ValueError(f"{where}: not a granbreak checkpoint (not a numpy .npz archive: {err}).") from None
    declared = sum(m.file_size for m in members)
    if declared > _memory_bytes():
        raise ValueError(f"{where}: declares {declared / 2**30:.3g} GiB of arrays, more than this "
                         f"machine's memory; not loaded.")
    names = [m.filename[:-4] if m.filename.endswith(".npy") else m.filename for m in members]
    for name in names:
        if name not in ARRAYS:
            ck.fail(name, "is unknown to this checkpoint format")
    for name in ARRAYS:
        if name not in names:
            ck.fail(name, "is missing")
    arrays = {}
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            for name, (kind, tail) in ARRAYS.items():
                try:
                    arr = z[name]
                except ValueError as err:
                    ck.fail(name, f"cannot be read without unpickling ({err})")
                if arr.dtype.kind != kind or arr.dtype.hasobject:
                    ck.fail(name, f"has dtype {arr.dtype}, expected {dict(u='uint8', i='int64', f='float64', b='bool')[kind]}")
                if arr.ndim != 1 + len(tail) or arr.shape[1:] != tail:
                    ck.fail(name, f"has shape {arr.shape}, expected (n{''.join(f', {t}' for t in tail)})")
                arrays[name] = arr
    except ValueError:
        raise
    except Exception as err:                    # noqa: BLE001 — any unreadable member is the same error
        raise ValueError(f"{where}: not a readable granbreak checkpoint ({type(err).__name__}: {err}).") from None
    try:
        meta = _unplain(json.loads(arrays["meta"].tobytes().decode("utf-8")))
    except (UnicodeDecodeError, ValueError) as err:
        ck.fail("meta", f"is not UTF-8 JSON ({err})")
    return _state(ck, meta, arrays)


def _state(ck: _Checker, meta, a: dict) -> dict:
    from granbreak.dem.protocol import scenario as scn
    ck.dict("meta", meta, ("magic", "format", "kind", "run_id", "scenario", "source", "next_stage",
                           "sigma_prev", "broken_total", "partial", "world", "rng", "initial_area",
                           "initial_mass", "result"))
    if meta["magic"] != MAGIC:
        ck.fail("magic", f"is {_short(meta['magic'])}, not a granbreak checkpoint's")
    if meta["format"] != FORMAT:
        ck.fail("format", f"is {_short(meta['format'])}; this granbreak reads format {FORMAT}")
    kind = meta["kind"]
    if kind not in KINDS:
        ck.fail("kind", f"is {_short(kind)}, expected one of {KINDS}")
    fault = kind == "fault"
    ck.str("run_id", meta["run_id"])
    source = ck.str("source", meta["source"])
    if not isinstance(meta["scenario"], dict):
        ck.fail("scenario", "must be a record")
    try:
        sc = scn.validate(meta["scenario"], source)
    except ValueError as err:
        ck.fail("scenario", f"is not a valid scenario ({err})")
    n_stages = sc.loading.n_stages
    next_stage = ck.int("next_stage", meta["next_stage"], -1 if fault else 0, n_stages)
    sigma_prev = ck.float("sigma_prev", meta["sigma_prev"], 0.0, nan=fault)
    broken_total = ck.int("broken_total", meta["broken_total"], 0)
    partial = meta["partial"]
    if partial is not None:
        ck.dict("partial", partial, ("cycle", "start", "n_events", "n_relaxations", "n_unrelaxed"))
        ck.int("partial.cycle", partial["cycle"], 1, sc.breakage.max_cycles)
        for key in ("start", "n_events", "n_relaxations", "n_unrelaxed"):
            ck.int(f"partial.{key}", partial[key], 0)
        if next_stage >= n_stages:
            ck.fail("partial", f"is set, but next_stage {next_stage} is past the last stage")

    # grains
    n = len(a["grain_gid"])
    for name in ("grain_generation", "grain_parent", "grain_mass", "grain_moment", "grain_eps",
                 "grain_last_load", "grain_checked", "grain_last_lf", "position", "angle",
                 "velocity", "angular_velocity"):
        if len(a[name]) != n:
            ck.fail(name, f"has {len(a[name])} entries for {n} grains (grain_gid)")
    ck.offsets("grain_vertex_offsets", a["grain_vertex_offsets"], n, len(a["grain_vertices"]), 3)
    n_pieces = len(a["piece_vertex_offsets"]) - 1
    ck.offsets("grain_piece_offsets", a["grain_piece_offsets"], n, n_pieces, 1)
    ck.offsets("piece_vertex_offsets", a["piece_vertex_offsets"], n_pieces, len(a["piece_vertices"]), 3)
    for name in ("grain_vertices", "piece_vertices", "grain_mass", "grain_moment", "grain_last_load"):
        ck.finite(name, a[name])
    for name in ("grain_mass", "grain_moment"):
        if np.any(a[name] <= 0):
            ck.fail(name, "holds a value <= 0")
    if np.any(np.isnan(a["grain_eps"])) or np.any(a["grain_eps"] <= 0):
        ck.fail("grain_eps", "must be > 0 (inf: unbreakable), holds NaN or a value <= 0")
    if np.any(a["grain_last_load"] < 0):
        ck.fail("grain_last_load", "holds a negative force")
    if np.any(np.isnan(a["grain_last_lf"][a["grain_checked"]])):
        ck.fail("grain_last_lf", "holds NaN")
    if np.any(a["grain_generation"] < 0):
        ck.fail("grain_generation", "holds a negative generation")
    if np.any(a["grain_parent"] < -1):
        ck.fail("grain_parent", "holds a value below -1 (no parent)")
    gid = a["grain_gid"]
    if np.any(gid < 0) or len(np.unique(gid)) != n:
        ck.fail("grain_gid", "must hold distinct ids >= 0")
    if not fault:
        for name in ("position", "angle", "velocity", "angular_velocity"):
            ck.finite(name, a[name])

    world = ck.dict("world", meta["world"], ("width", "wall_height", "steps", "dt", "collision_bias",
                                             "damping", "piston_force", "next_gid", "piston"))
    for key in ("width", "wall_height", "dt"):
        ck.float(f"world.{key}", world[key], 0.0, open_lo=True)
    ck.int("world.steps", world["steps"], 0)
    ck.float("world.collision_bias", world["collision_bias"], 0.0, 1.0)
    ck.float("world.damping", world["damping"], 0.0, 1.0)
    ck.float("world.piston_force", world["piston_force"], nan=fault)
    ck.int("world.next_gid", world["next_gid"], int(gid.max()) + 1 if n else 0)
    piston = ck.dict("world.piston", world["piston"], ("mass", "position", "velocity"))
    ck.float("world.piston.mass", piston["mass"], 0.0, open_lo=True)
    for key in ("position", "velocity"):
        v = ck.list(f"world.piston.{key}", piston[key])
        if len(v) != 2:
            ck.fail(f"world.piston.{key}", f"must be 2 numbers, got {len(v)}")
        for i, x in enumerate(v):
            ck.float(f"world.piston.{key}[{i}]", x, finite=not fault, nan=fault)

    rng = ck.dict("rng", meta["rng"], ("bit_generator", "state", "has_uint32", "uinteger"))
    if rng["bit_generator"] != "PCG64":
        ck.fail("rng.bit_generator", f"is {_short(rng['bit_generator'])}, the run's is PCG64")
    st = ck.dict("rng.state", rng["state"], ("state", "inc"))
    for key in ("state", "inc"):
        ck.int(f"rng.state.{key}", st[key], 0, 2 ** 128 - 1)
    ck.int("rng.has_uint32", rng["has_uint32"], 0, 1)
    ck.int("rng.uinteger", rng["uinteger"], 0, 2 ** 32 - 1)
    initial_area = ck.float("initial_area", meta["initial_area"], 0.0, open_lo=True)
    initial_mass = ck.float("initial_mass", meta["initial_mass"], 0.0, open_lo=True)

    result = _result(ck, meta["result"], a)
    if not fault and len(result.stages) != next_stage:
        ck.fail("result.stages", f"holds {len(result.stages)} stages, next_stage says {next_stage} are done")
    if not fault and result.packing is None:
        ck.fail("result.packing", "is missing")

    vo, po, pieces_off = a["grain_vertex_offsets"], a["piece_vertex_offsets"], a["grain_piece_offsets"]
    verts, pverts = a["grain_vertices"], a["piece_vertices"]
    rows = []
    for k in range(n):
        pieces = [pverts[po[j]:po[j + 1]] for j in range(pieces_off[k], pieces_off[k + 1])]
        rows.append(dict(gid=int(gid[k]), vertices=verts[vo[k]:vo[k + 1]], mass=float(a["grain_mass"][k]),
                         moment=float(a["grain_moment"][k]), generation=int(a["grain_generation"][k]),
                         eps=float(a["grain_eps"][k]), parent=int(a["grain_parent"][k]),
                         last_lf=float(a["grain_last_lf"][k]) if a["grain_checked"][k] else None,
                         last_load=float(a["grain_last_load"][k]), pieces=pieces))
    return dict(format=FORMAT, kind=kind, run_id=meta["run_id"], scenario=meta["scenario"], source=source,
                next_stage=next_stage, sigma_prev=sigma_prev, broken_total=broken_total, partial=partial,
                grains=rows, position=a["position"], angle=a["angle"], velocity=a["velocity"],
                angular_velocity=a["angular_velocity"], world=world, rng=rng,
                initial_area=initial_area, initial_mass=initial_mass, result=result)


_RESULT_INTS = ("n_initial", "n_fragments", "n_parents", "escaped", "check_errors", "rejected_fragments",
                "n_checks", "n_screened")
_RESULT_FLOATS = ("model_time", "peak_ke_ratio", "width", "wall_time")


def _result(ck: _Checker, r, a: dict) -> RunResult:
    names = [f.name for f in fields(RunResult)]
    ck.dict("result", r, names)
    out = RunResult()
    for key in _RESULT_INTS:
        setattr(out, key, ck.int(f"result.{key}", r[key], 0))
    for key in _RESULT_FLOATS:
        setattr(out, key, ck.float(f"result.{key}", r[key], 0.0))
    cons = r["conservation"]
    if not isinstance(cons, dict):
        ck.fail("result.conservation", f"must be a record, got {_short(cons)}")
    for key, v in cons.items():
        ck.float(f"result.conservation.{key}", v, 0.0, finite=False)
    out.conservation = dict(cons)
    out.resumed_at = [ck.int(f"result.resumed_at[{i}]", v, 0) for i, v in enumerate(ck.list("result.resumed_at", r["resumed_at"]))]
    events = ck.list("result.events", r["events"])
    for i, ev in enumerate(events):
        f = f"result.events[{i}]"
        ck.dict(f, ev, EVENT_COLUMNS)
        for key in ("step", "stage", "parent", "generation", "n_fragments"):
            ck.int(f"{f}.{key}", ev[key], 0)
        ck.float(f"{f}.d", ev["d"], 0.0, open_lo=True)
        ck.float(f"{f}.load_factor", ev["load_factor"], finite=False)
    out.events = events
    cases = ck.list("result.cases", r["cases"])
    for i, case in enumerate(cases):
        if not isinstance(case, dict):
            ck.fail(f"result.cases[{i}]", "must be a record")
    out.cases = cases

    # stages: their scalars from the JSON record, d and area from the arrays
    recs = ck.list("result.stages", r["stages"])
    off = a["stage_offsets"]
    ck.offsets("stage_offsets", off, len(recs), len(a["stage_d"]), 1)
    if len(a["stage_area"]) != len(a["stage_d"]):
        ck.fail("stage_area", f"has {len(a['stage_area'])} entries, stage_d {len(a['stage_d'])}")
    ck.finite("stage_d", a["stage_d"])
    ck.finite("stage_area", a["stage_area"])
    spec = {f.name: f for f in fields(StageRecord) if f.name not in _ARRAY_FIELDS}
    required = [k for k, f in spec.items() if f.default is MISSING]
    for i, rec in enumerate(recs):
        f = f"result.stages[{i}]"
        ck.dict(f, rec, required, optional=tuple(spec))
        kw = {}
        for key, v in rec.items():
            kind = spec[key].type
            if kind == "bool":
                kw[key] = ck.bool(f"{f}.{key}", v)
            elif kind == "int":
                kw[key] = ck.int(f"{f}.{key}", v, 0)
            else:
                kw[key] = ck.float(f"{f}.{key}", v)
        if kw["stage"] != i:
            ck.fail(f"{f}.stage", f"is {kw['stage']}, expected {i}")
        if kw["n_grains"] != off[i + 1] - off[i]:
            ck.fail(f"{f}.n_grains", f"is {kw['n_grains']}, stage_offsets give {off[i + 1] - off[i]} diameters")
        out.stages.append(StageRecord(d=a["stage_d"][off[i]:off[i + 1]], area=a["stage_area"][off[i]:off[i + 1]], **kw))

    snaps = ck.list("result.snapshots", r["snapshots"])
    so, svo = a["snapshot_offsets"], a["snapshot_vertex_offsets"]
    ck.offsets("snapshot_offsets", so, len(snaps), len(svo) - 1)
    ck.offsets("snapshot_vertex_offsets", svo, len(svo) - 1, len(a["snapshot_vertices"]), 3)
    if len(a["snapshot_generations"]) != len(svo) - 1:
        ck.fail("snapshot_generations", f"has {len(a['snapshot_generations'])} entries for {len(svo) - 1} polygons")
    ck.finite("snapshot_vertices", a["snapshot_vertices"])
    polys = _split(svo, a["snapshot_vertices"])
    gens = a["snapshot_generations"].tolist()
    for i, s in enumerate(snaps):
        f = f"result.snapshots[{i}]"
        ck.dict(f, s, ("stage", "sigma_v", "width", "height"))
        out.snapshots.append((ck.int(f"{f}.stage", s["stage"], 0), ck.float(f"{f}.sigma_v", s["sigma_v"], 0.0),
                              polys[so[i]:so[i + 1]], gens[so[i]:so[i + 1]],
                              ck.float(f"{f}.width", s["width"], 0.0), ck.float(f"{f}.height", s["height"], 0.0)))

    pk = r["packing"]
    pvo = a["packing_vertex_offsets"]
    m = len(pvo) - 1
    ck.offsets("packing_vertex_offsets", pvo, m, len(a["packing_vertices"]), 3)
    for name in ("packing_positions", "packing_angles"):
        if len(a[name]) != m:
            ck.fail(name, f"has {len(a[name])} entries for {m} packing polygons")
        ck.finite(name, a[name])
    ck.finite("packing_vertices", a["packing_vertices"])
    if pk is None:
        if m:
            ck.fail("result.packing", f"is empty, but the packing arrays hold {m} polygons")
    else:
        ck.dict("result.packing", pk, ("width", "top"))
        out.packing = Packing(width=ck.float("result.packing.width", pk["width"], 0.0, open_lo=True),
                              polygons=_split(pvo, a["packing_vertices"]), positions=a["packing_positions"],
                              angles=a["packing_angles"], top=ck.float("result.packing.top", pk["top"]))
    return out

