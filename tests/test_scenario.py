"""Scenario files: validation errors name the key and the file; defaults; shipped copies."""
from pathlib import Path

import pytest

from granbreak.dem import scenario

ROOT = Path(__file__).resolve().parents[1]


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_empty_file_is_all_defaults(tmp_path):
    sc = scenario.load(write(tmp_path, ""))
    assert sc == scenario.validate({}, sc.source)
    for section, keys in scenario.SCHEMA.items():
        record = getattr(sc, section) if section else sc
        for key, (typ, default, _) in keys.items():
            assert getattr(record, key) == default and type(getattr(record, key)) is typ


def test_unknown_key_names_key_and_file(tmp_path):
    p = write(tmp_path, "[packing]\nn_grain = 10\n", "typo.toml")
    with pytest.raises(ValueError, match=r"typo\.toml.*'n_grain'.*\[packing\].*unknown"):
        scenario.load(p)


def test_unknown_section_is_an_error(tmp_path):
    with pytest.raises(ValueError, match=r"s\.toml.*'loadings'"):
        scenario.load(write(tmp_path, "[loadings]\nsigma_min = 1.0\n"))


@pytest.mark.parametrize("text,key", [
    ('[packing]\nn_grains = "many"\n', "n_grains"),
    ("[packing]\nn_grains = 10.5\n", "n_grains"),
    ("[loading]\nsigma_max = true\n", "sigma_max"),
    ("[breakage]\nenabled = 1\n", "enabled"),
    ("name = 3\n", "name"),
])
def test_wrong_type_names_key_and_file(tmp_path, text, key):
    with pytest.raises(ValueError, match=rf"s\.toml.*'{key}'.*must be"):
        scenario.load(write(tmp_path, text))


@pytest.mark.parametrize("text,key", [
    ("[packing]\nn_grains = 0\n", "n_grains"),
    ("[material]\nnu = 0.5\n", "nu"),
    ("[numerics]\ndamping = 1.0\n", "damping"),
    ('[breakage]\ncriterion = "tresca"\n', "criterion"),
    ('[relax]\ncriterion = "forever"\n', "criterion"),
    ("[loading]\nsigma_min = 1e7\nsigma_max = 1e6\n", "sigma_min"),
    ("[packing]\nd_small = 3e-3\n", "d_small"),
])
def test_out_of_range_names_key_and_file(tmp_path, text, key):
    with pytest.raises(ValueError, match=rf"s\.toml.*'{key}'"):
        scenario.load(write(tmp_path, text))


def test_integers_accepted_for_floats(tmp_path):
    sc = scenario.load(write(tmp_path, "[loading]\nsigma_min = 1\nsigma_max = 100\n"))
    assert sc.loading.sigma_min == 1.0 and isinstance(sc.loading.sigma_max, float)


def test_invalid_toml_names_file(tmp_path):
    with pytest.raises(ValueError, match=r"bad\.toml.*not valid TOML"):
        scenario.load(write(tmp_path, "[packing\n", "bad.toml"))


def test_default_is_embedded_oedometer():
    sc = scenario.load()
    assert sc.name == "oedometer"
    assert sc.breakage.criterion == "landscape" and sc.breakage.control
    ld = sc.loading
    # yield within the first decade (measured at 5.5 MPa), then half a decade of crushing
    assert ld.sigma_max / ld.sigma_min >= 10 ** 1.5
    assert sc.model.elements >= 128 and sc.model.grid >= 24    # the accurate resolution
    assert sc.material.d_min <= sc.packing.d_small / 20


def test_unknown_name_lists_packaged():
    with pytest.raises(ValueError, match="oedometer_small"):
        scenario.load("no_such_scenario")


def test_scenarios_folder_is_the_packaged_one():
    """One copy in git: the top-level scenarios/ is the package's folder, what `load(name)` reads."""
    assert (ROOT / "scenarios").resolve() == (ROOT / "granbreak" / "scenarios").resolve()
    names = {p.stem for p in (ROOT / "scenarios").glob("*.toml")}
    assert {"oedometer", "oedometer_small", "oedometer_unbreakable", "comminution"} <= names
    assert names == set(scenario.packaged_names())


def test_control_scenario_is_same_packing_without_breakage():
    a, b = scenario.load("oedometer"), scenario.load("oedometer_unbreakable")
    assert b.breakage.enabled is False
    for section in ("packing", "loading", "relax", "numerics", "material"):
        assert getattr(a, section) == getattr(b, section), section


def test_replace_revalidates():
    sc = scenario.load("oedometer_small")
    off = sc.replace(breakage={"enabled": False})
    assert off.breakage.enabled is False and sc.breakage.enabled is True
    with pytest.raises(ValueError, match="'eps'"):
        sc.replace(material={"eps": -1.0})


# --- bounds: what validation refuses before anything is allocated ---------------------------------
@pytest.mark.parametrize("text, words", [
    ("[numerics]\nhash_cell = 1e-12\n", ["'hash_cell'", ">= 0.25"]),
    ("[numerics]\nhash_cell = 0.2\n", ["'hash_cell'"]),
    ("[material]\nd_min = 3e-3\n", ["'d_min'", "d_large", "unbreakable"]),
    ("[material]\nd_min = 2e-3\n", ["'d_min'", "d_large"]),
    ("[packing]\nn_grains = 1000000000\n", ["n_grains = 1000000000", "more than this machine's"]),
    ("[model]\nelements = 1000000\n", ["elements = 1000000", "more than this machine's"]),
    ('name = "../../x"\n', ["'name'", "'../../x'", "one path component"]),
    ('name = "a/b"\n', ["'name'"]),
    ('name = ".hidden"\n', ["'name'"]),
    ('name = ""\n', ["'name'"]),
])
def test_bounds_name_key_and_file(tmp_path, text, words):
    with pytest.raises(ValueError) as err:
        scenario.load(write(tmp_path, text))
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(str(tmp_path / "s.toml")), msg
    for w in words:
        assert w in msg, (w, msg)


def test_bounds_admit_what_runs():
    sc = scenario.load("oedometer_small")
    assert sc.replace(numerics={"hash_cell": 0.25}).numerics.hash_cell == 0.25
    assert sc.replace(numerics={"hash_cell": 0.0}).numerics.hash_cell == 0.0
    assert sc.replace(**{"": {"name": "oedometer_small-b=0.3_packing.seed=1"}}).name.endswith("seed=1")
    assert sc.replace(**{"": {"name": "sable_fin_é"}}).name == "sable_fin_é"
    assert sc.replace(material={"d_min": 1.9e-3}).material.d_min == 1.9e-3


def test_memory_estimate_against_the_machine(monkeypatch):
    """The estimate: 20 kB per grain and, per check process, 60 MB + 100 elements² +
    25 grid² elements bytes, and as much again at the refine and confirm resolutions (384/48 and
    768/64: the checks of grains near breakage) where they are finer; a scenario needing more than
    the machine's memory is refused."""
    part = lambda e, g: 100 * e ** 2 + 25 * g ** 2 * e
    est = scenario.memory_estimate(1000, 128, 24, 1)
    assert est["processes"] == 1 and est["grains"] == 2e7
    assert est["model"] == 60e6 + part(128, 24) + part(384, 48) + part(768, 64)
    assert scenario.memory_estimate(1000, 512, 64, 1)["model"] == 60e6 + part(512, 64)   # nothing finer
    assert scenario.memory_estimate(1000, 128, 24, 1, breakage=False)["model"] == 0
    assert scenario.memory_estimate(10, 128, 24, 10 ** 5)["processes"] == scenario.cores()
    sc = scenario.load("oedometer_small")
    monkeypatch.setattr(scenario, "machine_memory", lambda: 3 * 10 ** 8)    # a 300 MB machine
    assert sc.replace(model={"elements": 512}).model.elements == 512           # 284 MB
    with pytest.raises(ValueError, match=r"needs at least 0\.546 GB .*elements = 1024, grid = 16 on 1 "
                                         r"check process\(es\): 0\.545 GB\), more than this machine's 0\.3 GB"):
        sc.replace(model={"elements": 1024})                                     # 546 MB
    assert scenario.machine_memory() == 3 * 10 ** 8


def test_workers_beyond_the_cores_are_capped(monkeypatch):
    """[model] workers = 100000 starts one process per core at most: the model factory is given the
    core count, and the run says so in one line."""
    from granbreak.dem import Oedometer
    seen, said = {}, []
    sc = scenario.load("oedometer_small").replace(model={"workers": 100000})
    Oedometer(sc, model_factory=lambda m, c, **res: seen.update(res), progress=False, log=said.append)
    assert seen["workers"] == scenario.cores() >= 1
    assert said == [f"[model] workers = 100000 capped at the {scenario.cores()} cores of this machine"]
