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
