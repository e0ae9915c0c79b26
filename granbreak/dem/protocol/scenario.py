"""TOML scenario files: load, validate, fill defaults.

A scenario is a TOML file with a few top-level keys (`name`, `description`) and one table per
record below (`[packing]` → `PackingSpec`, ...); a validated one is a frozen `Scenario` of those
records (`sc.packing.n_grains`). Every key has a default, so an empty file is the default scenario.
An unknown key, a value of the wrong type or a value out of range raises `ValueError` naming the key
and the file; so does a scenario whose run could not work on this machine (a name that is not one
safe path component, every grain finer than d_min, a spatial-hash cell so fine that the run never
ends, a run needing more memory than the machine has: `memory_estimate`). `SCHEMA` is the same
table as plain data (section -> key -> type, default, check), for sweeps and docs. Lengths are in
m, stresses in Pa, densities in kg/m³.
"""
from __future__ import annotations

import copy
import math
import os
import re
import tomllib
from dataclasses import asdict, dataclass, field, fields
from importlib import resources
from pathlib import Path

from granbreak.criterion import CRITERIA
from granbreak.model import CONFIRM, DEFAULT_ELEMENTS, DEFAULT_GRID, refined_resolution

RELAX_CRITERIA = ("kinetic", "unbalanced")

# [numerics] hash_cell, when > 0, is at least this fraction of d_small. pymunk's spatial hash
# visits every cell a shape's box covers, each step: on 300 grains of oedometer_small a step took
# 0.19 ms with the tree (hash_cell 0), 0.38 ms with cells of 0.5 d_small, 1.2 ms at 0.25, 14 ms at
# 0.1 and 930 ms at 0.05 (the run "never ends"); below 0.25 the hash is never the faster choice.
HASH_CELL_MIN = 0.25
# a scenario name is one safe path component (the default output folder is out/<name>)
NAME_PATTERN = re.compile(r"\w[\w.+=-]{0,99}")


def _positive(v):
    return v > 0


def _nonneg(v):
    return v >= 0


def _fraction(v):
    return 0 < v < 1


def _one_of(options):
    def check(v):
        return v in options
    check.__doc__ = f"one of {options}"
    return check


def _hash_cell(v):
    return v == 0 or v >= HASH_CELL_MIN


_RULE_TEXT = {_positive: "> 0", _nonneg: ">= 0", _fraction: "in (0, 1)",
              _hash_cell: f"0 (pymunk's tree) or >= {HASH_CELL_MIN} (cells finer than a quarter of "
                          f"d_small make every step crawl)"}


def _key(default, check=None):
    """A scenario key: its default and its admissible range (a predicate documented in _RULE_TEXT
    or by its docstring; None: any value of the type). float keys accept TOML integers."""
    return field(default=default, metadata={"check": check})


# One frozen record per TOML table; the field's comment says what the key means.
@dataclass(frozen=True)
class PackingSpec:
    """[packing]: the grains and their gravity deposition."""
    n_grains: int = _key(300, _positive)
    d_small: float = _key(1.0e-3, _positive)          # smallest area-equivalent diameter [m]
    d_large: float = _key(2.0e-3, _positive)          # largest [m]; d uniform in [d_small, d_large]
    n_vertices_min: int = _key(5, lambda v: v >= 3)
    n_vertices_max: int = _key(10, lambda v: v >= 3)
    aspect_max: float = _key(1.5, lambda v: v >= 1)   # largest axis ratio of a grain
    width: float = _key(0.0, _nonneg)                 # box width [m]; 0: square packing
    density: float = _key(2650.0, _positive)          # grain density [kg/m³]
    friction: float = _key(0.5, _nonneg)              # grain–grain and grain–floor
    wall_friction: float = _key(0.0, _nonneg)         # grain–side wall and grain–piston
    seed: int = _key(1, _nonneg)
    deposit_steps: int = _key(4000, _positive)        # gravity deposition


@dataclass(frozen=True)
class LoadingSpec:
    """[loading]: the log-spaced stages of vertical stress."""
    sigma_min: float = _key(1.0e5, _positive)         # first stage σ_v [Pa]
    sigma_max: float = _key(1.0e7, _positive)         # last stage σ_v [Pa]
    n_stages: int = _key(7, lambda v: v >= 2)         # log-spaced between the two
    ramp_steps: int = _key(300, _positive)
    piston_mass_ratio: float = _key(1.0, _positive)   # piston mass / total grain mass


@dataclass(frozen=True)
class RelaxSpec:
    """[relax]: when a packing counts as balanced."""
    criterion: str = _key("kinetic", _one_of(RELAX_CRITERIA))
    tolerance: float = _key(1.0e-8, _positive)        # KE ratio or unbalanced-force ratio
    min_steps: int = _key(200, _nonneg)
    max_steps: int = _key(4000, _positive)
    check_every: int = _key(20, _positive)
    average_steps: int = _key(40, _positive)          # contact forces averaged over these


@dataclass(frozen=True)
class NumericsSpec:
    """[numerics]: time step, contact solver and collision shapes."""
    dt_factor: float = _key(0.03, _positive)          # σ dt² / (ρ d_min²)
    slop: float = _key(0.005, _positive)              # collision_slop / d_small
    bias: float = _key(0.2, _fraction)                # overlap fraction corrected per step
    damping: float = _key(0.02, _fraction)            # velocity fraction lost per step
    iterations: int = _key(40, _positive)             # pymunk solver iterations
    shape_tolerance: float = _key(0.5, lambda v: 0 <= v <= 1)   # collision-shape simplification
                                                      # / collision_slop; 0: exact shapes
    hull_tolerance: float = _key(0.02, lambda v: 0 <= v < 1)    # collision pieces' area excess
                                                      # over a fragment's; 0: exact pieces
    hash_cell: float = _key(0.0, _hash_cell)          # spatial-hash cell / d_small; 0: pymunk's
                                                      # bounding-box tree
    d_scale: float = _key(0.0, lambda v: 0 <= v <= 1)   # density scaling below d_scale·d_small
                                                      # (time step of that size); 0: off


@dataclass(frozen=True)
class MaterialSpec:
    """[material]: the grains' strength (granbreak.Material of the scenario: material_of)."""
    nu: float = _key(0.2, lambda v: -1 < v < 0.5)
    eps: float = _key(3.0e7, _positive)               # damage threshold ε at d_ref [Pa]
    tensile_strength: float = _key(0.0, _nonneg)      # > 0: ε from a Brazilian test instead
    b: float = _key(0.0, _nonneg)                     # size effect ε(d) = ε (d/d_ref)^(-b)
    d_ref: float = _key(0.0, _nonneg)                 # [m]; 0: packing d_large
    lam: float = _key(0.75, lambda v: 0 < v <= 1)
    plane: str = _key("stress", _one_of(("stress", "strain")))
    thickness: float = _key(1.0e-3, _positive)        # out-of-plane thickness [m]
    weibull_m: float = _key(0.0, _nonneg)             # 0: no strength scatter
    min_fragment: float = _key(0.03, lambda v: 0 <= v < 0.5)
    d_min: float = _key(2.5e-4, _nonneg)              # fragments below: unbreakable [m]
    seed: int = _key(-1, lambda v: v >= -1)           # strength scatter seed; -1: packing seed
    d_cap: float = _key(0.0, _nonneg)                 # the size law stops below this d [m]; 0: never
    fragment_strength: float = _key(1.0, _positive)   # fragments' ε × this (a second strength set)
    fragment_weibull_m: float = _key(0.0, _nonneg)    # their Weibull modulus; 0: weibull_m


@dataclass(frozen=True)
class BreakageSpec:
    """[breakage]: which criterion, and how many check/replace/relax cycles a stage gets."""
    enabled: bool = _key(True)
    criterion: str = _key("landscape", _one_of(CRITERIA))
    max_cycles: int = _key(6, _nonneg)                # break/relax cycles per stage
    control: bool = _key(False)                       # also run with breakage off
    min_contacts: int = _key(2, _positive)            # grains with fewer are not checked
    screen: float = _key(0.0, _nonneg)                # re-checks within a stage skip grains
                                                      # with extrapolated λ above; 0: off


@dataclass(frozen=True)
class ModelSpec:
    """[model]: the resolution of granbreak.BreakageModel (its keyword arguments)."""
    elements: int = _key(DEFAULT_ELEMENTS, lambda v: v >= 8)    # boundary elements per grain
    grid: int = _key(DEFAULT_GRID, lambda v: v >= 8)            # sample spacings across a grain
    screen: bool = _key(False)                        # skip provably holding grains' lines
    workers: int = _key(0, _nonneg)                   # check processes (0: one per core, 1: none)


@dataclass(frozen=True)
class OutputSpec:
    """[output]: what a run writes besides its CSVs and plots."""
    snapshots: int = _key(3, _nonneg)                 # packing pictures at a few stages
    progress: bool = _key(True)
    vtk: bool = _key(False)                           # ParaView files at each stage end
    vtk_every: int = _key(0, _nonneg)                 # and every so many steps; 0: stage ends
    movie: bool = _key(False)                         # compression.mp4 (.gif without ffmpeg)
    checkpoint_minutes: float = _key(10.0, _nonneg)   # a checkpoint between breakage cycles too,
                                                      # this long after the last (0: every cycle)


@dataclass(frozen=True)
class FaultsSpec:
    """[faults]: the run stops with status "failed" past these."""
    overlap_max: float = _key(0.05, _fraction)        # overlap area / solid area
    ke_ratio_max: float = _key(0.5, _positive)        # 2 KE / (M σ/ρ), when growing


SECTIONS = {"packing": PackingSpec, "loading": LoadingSpec, "relax": RelaxSpec,
            "numerics": NumericsSpec, "material": MaterialSpec, "breakage": BreakageSpec,
            "model": ModelSpec, "output": OutputSpec, "faults": FaultsSpec}
_TYPES = {"int": int, "float": float, "str": str, "bool": bool}


def _schema(cls) -> dict:
    return {f.name: (_TYPES[f.type], f.default, f.metadata.get("check")) for f in fields(cls)}


# section -> key -> (type, default, check or None), derived from the records above; the
# top-level keys are under section "".
SCHEMA: dict[str, dict[str, tuple]] = {"": {"name": (str, "oedometer", None),
                                            "description": (str, "", None)},
                                       **{s: _schema(cls) for s, cls in SECTIONS.items()}}


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: one typed record per table (sc.packing.n_grains), and the file it
    came from."""

    name: str
    description: str
    packing: PackingSpec
    loading: LoadingSpec
    relax: RelaxSpec
    numerics: NumericsSpec
    material: MaterialSpec
    breakage: BreakageSpec
    model: ModelSpec
    output: OutputSpec
    faults: FaultsSpec
    source: str = "<dict>"

    def as_toml_dict(self) -> dict:
        """Plain nested dict in the layout of the TOML file (top-level keys unnested)."""
        return {"name": self.name, "description": self.description,
                **{s: asdict(getattr(self, s)) for s in SECTIONS}}

    def replace(self, **sections) -> "Scenario":
        """A copy with some keys changed: replace(breakage={"enabled": False}); re-validated."""
        raw = self.as_toml_dict()
        for section, values in sections.items():
            if section == "":
                raw.update(values)
            else:
                raw.setdefault(section, {}).update(values)
        return validate(raw, self.source)


def _type_name(t) -> str:
    return {float: "a number", int: "an integer", str: "a string", bool: "true/false"}[t]


def _coerce(value, typ, where: str):
    if typ is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{where} must be {_type_name(typ)}, got {value!r}.")
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"{where} must be finite, got {value!r}.")
        return value
    if typ is int and (isinstance(value, bool) or not isinstance(value, int)):
        raise ValueError(f"{where} must be {_type_name(typ)}, got {value!r}.")
    if not isinstance(value, typ):
        raise ValueError(f"{where} must be {_type_name(typ)}, got {value!r}.")
    return value


def validate(raw: dict, source: str = "<dict>") -> Scenario:
    """Check a parsed TOML dict against SCHEMA and fill defaults; ValueError names key and file."""
    data = {s: {k: spec[1] for k, spec in keys.items()} for s, keys in SCHEMA.items()}
    for key, value in raw.items():
        if key in SCHEMA and key != "":
            if not isinstance(value, dict):
                raise ValueError(f"{source}: [{key}] must be a table, got {value!r}.")
            items, section = value.items(), key
        else:
            items, section = [(key, value)], ""
        for k, v in items:
            where = f"{source}: key '{k}'" + (f" in [{section}]" if section else "")
            if k not in SCHEMA[section]:
                known = ", ".join(SCHEMA[section])
                raise ValueError(f"{where} is unknown; known keys: {known}.")
            typ, _, check = SCHEMA[section][k]
            v = _coerce(v, typ, where)
            if check is not None and not check(v):
                rule = _RULE_TEXT.get(check) or check.__doc__ or "in its admissible range"
                raise ValueError(f"{where} = {v!r} is out of range (must be {rule}).")
            data[section][k] = v
    p, ld, rx = data["packing"], data["loading"], data["relax"]
    pairs = [("packing", "d_small", p["d_small"] <= p["d_large"], "must be <= d_large"),
             ("packing", "n_vertices_min", p["n_vertices_min"] <= p["n_vertices_max"],
              "must be <= n_vertices_max"),
             ("loading", "sigma_min", ld["sigma_min"] < ld["sigma_max"], "must be < sigma_max"),
             ("relax", "min_steps", rx["min_steps"] <= rx["max_steps"], "must be <= max_steps")]
    for section, key, ok, rule in pairs:
        if not ok:
            raise ValueError(f"{source}: key '{key}' in [{section}] = {data[section][key]!r} {rule}.")
    if not NAME_PATTERN.fullmatch(data[""]["name"]):
        raise ValueError(f"{source}: key 'name' = {data['']['name']!r} must be one path component: "
                         f"letters, digits and . _ + = -, starting with a letter or digit, at most "
                         f"100 characters (the default output folder is out/<name>).")
    m = data["material"]
    if m["d_min"] >= p["d_large"]:
        raise ValueError(f"{source}: key 'd_min' in [material] = {m['d_min']!r} must be < d_large = "
                         f"{p['d_large']!r} of [packing]: grains finer than d_min are unbreakable, so "
                         f"every grain would be.")
    need = memory_estimate(p["n_grains"], data["model"]["elements"], data["model"]["grid"],
                           data["model"]["workers"], data["breakage"]["enabled"])
    have = machine_memory()
    if need["total"] > have:
        raise ValueError(f"{source}: the run needs at least {_gb(need['total'])} ([packing] n_grains = "
                         f"{p['n_grains']}: {_gb(need['grains'])}; [model] elements = "
                         f"{data['model']['elements']}, grid = {data['model']['grid']} on "
                         f"{need['processes']} check process(es): {_gb(need['model'])}), more than this "
                         f"machine's {_gb(have)} of memory.")
    top = data.pop("")
    return Scenario(**top, **{s: SECTIONS[s](**data[s]) for s in SECTIONS}, source=str(source))


# memory a run needs at least, measured: a built packing holds 4.8-5.7 kB per grain (2 000 to
# 32 000 grains); four times that covers the run's records and the checkpoint's copies (the
# fragments a run makes come on top). A breakage check holds about 100 elements² + 25 grid² elements
# bytes beyond a 60 MB process (443 MB at 2048 elements, 1.6 GB at 4096; +400 MB at grid 400).
GRAIN_BYTES = 20_000
PROCESS_BYTES = 60e6


def check_bytes(elements: int, grid: int) -> float:
    """Memory of one check process [bytes] at this [model] resolution (measured; see above), with
    the checks of grains near breakage at BreakageModel's refine resolution and its confirm
    resolution beside it."""
    fine = refined_resolution(elements, grid)
    third = refined_resolution(*fine, CONFIRM) if fine else None
    model = lambda e, g: 100.0 * e ** 2 + 25.0 * g ** 2 * e
    return PROCESS_BYTES + model(elements, grid) + sum(model(*r) for r in (fine, third) if r)


def cores() -> int:
    """The cores this process may run on (its CPU affinity, else the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def check_processes(workers: int) -> int:
    """The check processes [model] workers asks for on this machine: 1 for 1, one per core for 0
    (at most 8, granbreak.pool.default_workers), and never more than the cores (the Oedometer
    caps a larger count and says so)."""
    from granbreak.pool import default_workers
    if workers == 1:
        return 1
    return min(workers or default_workers(), cores())


def memory_estimate(n_grains: int, elements: int, grid: int, workers: int, breakage: bool = True) -> dict:
    """A lower bound of a run's memory [bytes]: {"grains", "model", "total", "processes"}."""
    procs = check_processes(workers) if breakage else 0
    grains = float(GRAIN_BYTES) * n_grains
    model = procs * check_bytes(elements, grid)
    return dict(grains=grains, model=model, total=grains + model, processes=procs)


def machine_memory() -> int:
    """Physical memory of this machine [bytes] (os.sysconf), or the cgroup's limit when lower."""
    try:
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        total = 1 << 62
    try:
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if limit.isdigit():
            total = min(total, int(limit))
    except OSError:
        pass
    return int(total)


def _gb(n: float) -> str:
    return f"{n / 1e9:.3g} GB"


def packaged_names() -> list[str]:
    """Names of the scenarios shipped inside the package (granbreak/scenarios/*.toml)."""
    root = resources.files("granbreak") / "scenarios"
    return sorted(f.name[:-5] for f in root.iterdir() if f.name.endswith(".toml"))


def read_text(path: Path) -> str:
    """The text of a TOML file (UTF-8, as TOML files are); ValueError naming the file otherwise."""
    data = path.read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ValueError(f"{path}: not UTF-8 text (byte 0x{data[err.start]:02x} at position "
                         f"{err.start}); TOML files are UTF-8, save it as such.") from None


def load(path_or_name: str | Path | None = None) -> Scenario:
    """Load a scenario from a TOML file path, or by name from the packaged scenarios.

    None loads the embedded default, "oedometer". Only a bare name (no directory part, no
    `.toml` suffix) looks in the package; anything else is a path and must be an existing file,
    so a mistyped path is an error instead of a packaged scenario of the same name.
    """
    if path_or_name is None:
        path_or_name = "oedometer"
    if not isinstance(path_or_name, (str, Path)):
        raise TypeError(f"scenario must be a file path or a packaged scenario name, "
                        f"got {type(path_or_name).__name__}.")
    text_arg = str(path_or_name)
    if text_arg.strip() == "":
        raise ValueError("scenario must be a file path or a packaged scenario name, got ''.")
    path = Path(path_or_name)
    bare = (isinstance(path_or_name, str) and "/" not in text_arg and "\\" not in text_arg
            and not text_arg.endswith(".toml"))
    if path.is_file():
        text, source = read_text(path), str(path)
    elif not bare:
        what = "is a directory, not a scenario file" if path.is_dir() else "does not exist"
        hint = (f" (the packaged scenario of that name is '{path.name[:-5]}')"
                if path.name.endswith(".toml") and path.name[:-5] in packaged_names() else "")
        raise ValueError(f"Scenario file {text_arg!r} {what}{hint}.")
    else:
        res = resources.files("granbreak") / "scenarios" / f"{text_arg}.toml"
        if not res.is_file():
            raise ValueError(f"Scenario {text_arg!r} is neither a file nor a packaged "
                             f"scenario; packaged: {', '.join(packaged_names())}.")
        text, source = res.read_text(encoding="utf-8"), f"<packaged {text_arg}.toml>"
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{source}: not valid TOML: {err}") from None
    return validate(copy.deepcopy(raw), source)
