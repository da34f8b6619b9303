"""Bad netlists and bad parameter files are refused with file, field, value and expectation.

Static bad netlists live in ``tests/data/hydraulics/``. The bad *parameter* files are written
per test into a temporary folder: ``bad_parameters.toml`` (a netlist) next to a ``broken.toml``
component file made from a good template with one defect.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from h2plant.hydraulics import load_circuit
from h2plant.modeldata import ModelDataError, model_dir

DATA = Path(__file__).parent / "data" / "hydraulics"

GOOD_COMPONENTS = """\
assumed = "because test data"

[tank]
kind = "fixed_volume"
volume = { value = 0.2, unit = "L" }

[pipe]
kind = "line"
bore = { value = 8.0, unit = "mm" }
length = { value = 1.0, unit = "m" }
Re_laminar = { value = 2000.0, unit = "1" }
Re_turbulent = { value = 4000.0, unit = "1" }

[valve]
kind = "tabulated"
table = "valve.csv"
"""


def refused(path) -> ModelDataError:
    with pytest.raises(ModelDataError) as err:
        load_circuit(path)
    return err.value


@pytest.mark.parametrize(
    "fixture, field, value, expected",
    [
        ("bad_junction_without_inertance.toml", "branches[2].elements", ["restrictor"],
         ["junction 'j1'", "virtual volume", "branch 'c'"]),
        ("bad_floating_junctions.toml", "junctions[0].name", ["ring1", "ring2"],
         ["'ring1', 'ring2'", "connected to at least one volume", "virtual volume"]),
        ("bad_unknown_node.toml", "branches[0].to", "v_2",
         ["a node defined in this netlist", "v1, v2"]),
        ("bad_duplicate_node.toml", "junctions[0].name", "v2",
         ["unique node name", "volumes[1].name"]),
        ("bad_missing_field.toml", "branches[0].to", None, ["present"]),
        ("bad_unknown_component.toml", "branches[0].elements[0].component", "pipe_medium",
         ["pipe_long", "pipe_short"]),
    ],
)
def test_bad_netlists_are_refused_naming_the_node(fixture, field, value, expected):
    err = refused(DATA / fixture)
    assert err.file.endswith(fixture)
    assert err.field == field
    if value is not None:
        assert err.value == value
    for words in expected:
        assert words in err.expected, (words, str(err))
    assert fixture in str(err) and field in str(err)  # the message itself names them


def write_case(tmp_path: Path, components: str, csv_from: Path | None = None) -> Path:
    oil = (model_dir() / "hydraulics" / "components" / "oil.toml").resolve()
    text = (DATA / "bad_parameters.toml").read_text().replace('"OIL"', f'"{oil}"')
    net = tmp_path / "bad_parameters.toml"
    net.write_text(text)
    (tmp_path / "broken.toml").write_text(components)
    src = csv_from or (model_dir() / "hydraulics" / "components" / "base_valve.csv")
    shutil.copy(src, tmp_path / "valve.csv")
    return net


def test_the_good_template_loads(tmp_path):
    c = load_circuit(write_case(tmp_path, GOOD_COMPONENTS))
    assert c.state_names == ["p_v1", "p_v2", "Q_a"]


@pytest.mark.parametrize(
    "old, new, field, expected",
    [
        ('bore = { value = 8.0, unit = "mm" }', 'bore = { value = 8.0, unit = "bar" }',
         "pipe.bore", "'bar' is a unit of pressure"),
        ('volume = { value = 0.2, unit = "L" }', 'volume = { value = -0.2, unit = "L" }',
         "tank.volume", "a value >= 1e-09 m3"),
        ('length = { value = 1.0, unit = "m" }', 'lenght = { value = 1.0, unit = "m" }',
         "pipe.lenght", "no such field"),
        ('Re_turbulent = { value = 4000.0, unit = "1" }',
         'Re_turbulent = { value = 1500.0, unit = "1" }', "pipe.Re_turbulent",
         "pipe.Re_turbulent > pipe.Re_laminar"),
        ('assumed = "because test data"\n', "", "tank.volume", "'source'"),
        ('kind = "line"', 'kind = "pipe"', "pipe.kind", "one of"),
    ],
)
def test_bad_parameter_files_are_refused(tmp_path, old, new, field, expected):
    assert old in GOOD_COMPONENTS
    err = refused(write_case(tmp_path, GOOD_COMPONENTS.replace(old, new)))
    assert err.file.endswith("broken.toml")
    assert err.field == field
    assert expected in err.expected, str(err)


def test_non_monotonic_valve_table_is_refused(tmp_path):
    err = refused(write_case(tmp_path, GOOD_COMPONENTS, DATA / "nonmonotonic_valve.csv"))
    assert err.file.endswith("valve.csv")
    assert err.field == "column pressure_drop, data row 4"
    assert err.value == pytest.approx(2.5e5)
    assert "strictly increasing" in err.expected and "monotonic" in err.expected


def test_increasing_ces_section_table_is_refused(tmp_path):
    comps = GOOD_COMPONENTS.replace(
        '[valve]\nkind = "tabulated"\ntable = "valve.csv"\n',
        '[valve]\nkind = "ces"\narea_table = "valve.csv"\n'
        'discharge_coefficient = { value = 0.7, unit = "1" }\n'
        'critical_reynolds = { value = 12.0, unit = "1" }\n'
        'area_scale = { value = 1.0, unit = "1" }\n'
        'blowoff_table = "valve.csv"\n'
        'blowoff_scale = { value = 1.0, unit = "1" }\n'
        'blowoff_slope = { value = 2e8, unit = "Pa s/m3" }\n'
        'blowoff_width = { value = 0.3, unit = "1" }\n')
    err = refused(write_case(tmp_path, comps, DATA / "increasing_ces_area.csv"))
    assert err.file.endswith("valve.csv")
    assert err.field == "column area, data row 2"
    assert "strictly decreasing" in err.expected


def test_valve_group_without_current_is_refused(tmp_path):
    src = model_dir() / "hydraulics" / "kinetic_h2.toml"
    text = src.read_text().replace('{ component = "valve_group", current = "I_valve_3" }',
                                   '{ component = "valve_group" }')
    text = text.replace('"components/', f'"{src.parent}/components/')
    bad = tmp_path / "h2_no_current.toml"
    bad.write_text(text)
    err = refused(bad)
    assert err.field == "branches[2].elements[0].current"
    assert "current input" in err.expected


def test_unknown_netlist_name_lists_the_known_ones():
    with pytest.raises(FileNotFoundError, match="kinetic_h2"):
        load_circuit("kinetic_h3")
