"""A plant's typed extensions (PlantExtras): named fields, checked at construction, read by the stages."""

import dataclasses
import json

import pytest
from plants.point_mass import MODEL as POINT_MASS

from flatdesign import registry
from flatdesign.errors import PlantDescriptionError, PlantTypeError
from flatdesign.symbolic.extras import REPORTED_KEYS
from flatdesign.symbolic.plant import PlantExtras, PlantModel

REPORTED = {"source": "article", "max_error_m": "0.28", "settling_time_s": "~120", "steady_state_mean_error_m": "< 0.01"}


@pytest.mark.parametrize("field, value, error, match", [
    ("article_checks", (), PlantTypeError,
     r"^PlantExtras\.article_checks: expected a callable \(Derivation\) -> .*, got \(\) \(tuple\)$"),
    ("c_api", {"declarations": ""}, PlantTypeError,
     r"^PlantExtras\.c_api: expected a callable \(CApiContext\) -> .*, got \{'declarations': ''\} \(dict\)$"),
    ("flat_speed_bound", 0.22, PlantTypeError,
     r"^PlantExtras\.flat_speed_bound: expected a callable \(values: dict of str to float\) -> float, "
     r"got 0\.22 \(float\)$"),
    ("analytic_min_time", "analytic", PlantTypeError,
     r"^PlantExtras\.analytic_min_time: expected a callable \(Design\) -> dict or None, got 'analytic' \(str\)$"),
    ("reported", ["article", "0.28"], PlantTypeError,
     r"^PlantExtras\.reported: expected a mapping with the keys \('source', .*got \['article', '0\.28'\] \(list\)$"),
    ("reported", {k: v for k, v in REPORTED.items() if k != "source"}, PlantDescriptionError,
     r"^PlantExtras\.reported: expected exactly the keys .*, got 1 missing \('source',\) and 0 unknown \(\)$"),
    ("reported", {**REPORTED, "max_eror_m": "0.3"}, PlantDescriptionError,
     r"^PlantExtras\.reported: expected exactly the keys .*, got 0 missing \(\) and 1 unknown \('max_eror_m',\)$"),
    ("reported", {**REPORTED, "max_error_m": 0.28}, PlantTypeError,
     r"^PlantExtras\.reported\['max_error_m'\]: expected a text \(str\), got 0\.28 \(float\)$"),
    ("legacy_tables", ("robot",), PlantTypeError,
     r"^PlantExtras\.legacy_tables: expected a mapping \{table: \(parameter keys\.\.\.\)\}, got \('robot',\) \(tuple\)$"),
    ("legacy_tables", {"robot": "wheel_radius"}, PlantTypeError,
     r"^PlantExtras\.legacy_tables\['robot'\]: expected a tuple of parameter keys, got 'wheel_radius' \(str\)$"),
    ("legacy_tables", {"old robot": ("r",)}, PlantTypeError,
     r"^PlantExtras\.legacy_tables: expected identifiers as table names, got 'old robot' \(str\)$"),
    ("legacy_tables", {"robot": ()}, PlantDescriptionError,
     r"^PlantExtras\.legacy_tables\['robot'\]: expected at least one parameter key, got none$"),
    ("legacy_tables", {"robot": ("r", 2)}, PlantTypeError,
     r"^PlantExtras\.legacy_tables\['robot'\]: expected identifiers as parameter keys, got 2 \(int\)$"),
    ("legacy_tables", {"robot": ("r", "r")}, PlantDescriptionError,
     r"^PlantExtras\.legacy_tables\['robot'\]: expected distinct parameter keys, got \('r', 'r'\)$"),
])
def test_a_malformed_field_is_refused_naming_it(field, value, error, match):
    with pytest.raises(error, match=match):
        PlantExtras(**{field: value})


FIELDS = "article_checks, reported, c_api, flat_speed_bound, analytic_min_time, legacy_tables"


def test_a_wrong_name_fails_at_construction_naming_it():
    with pytest.raises(PlantTypeError, match=rf"^PlantExtras: expected fields among \({FIELDS}\), "
                                             r"got 'flat_sped_bound' \(did you mean 'flat_speed_bound'\?\)$"):
        PlantExtras(flat_sped_bound=lambda values: 1.0)
    with pytest.raises(PlantTypeError, match=r"^PlantExtras: expected fields among .*, got 'speed_bound' "
                                             r"\(did you mean 'flat_speed_bound'\?\)$"):
        dataclasses.replace(registry.get("car").extras, speed_bound=lambda values: 1.0)
    with pytest.raises(PlantTypeError, match=r"^PlantExtras: expected fields by name \(field=value\), "
                                             r"by position none, got 1 by position$"):
        PlantExtras(lambda values: 1.0)
    with pytest.raises(PlantTypeError, match=r"^PlantModel: expected fields among \(name, description, flat_plant, "
                                             r"parameters, initial, command_names, extras\), got 'extra' "
                                             r"\(did you mean 'extras'\?\)$"):
        dataclasses.replace(POINT_MASS, extra=PlantExtras())
    with pytest.raises(PlantTypeError, match=r"^PlantModel: expected fields among .*, got 'speed_bound'$"):
        dataclasses.replace(POINT_MASS, speed_bound=lambda values: 1.0)  # an extras field is no model field


def test_the_guarded_constructors_keep_their_signatures_and_their_other_errors():
    import inspect
    assert list(inspect.signature(PlantExtras).parameters) == FIELDS.split(", ")
    assert all(p.kind is p.KEYWORD_ONLY for p in inspect.signature(PlantExtras).parameters.values())
    assert list(inspect.signature(PlantModel).parameters)[:2] == ["name", "description"]
    fields = {f.name: getattr(POINT_MASS, f.name) for f in dataclasses.fields(PlantModel)}
    with pytest.raises(PlantTypeError, match=r"^PlantModel: expected the fields \(name, description, flat_plant, "
                                             r"parameters, initial\), got none for parameters, initial$"):
        PlantModel(POINT_MASS.name, POINT_MASS.description, flat_plant=POINT_MASS.flat_plant)
    with pytest.raises(PlantTypeError, match=r"^PlantModel: expected each field once, got 'name' by position and by name$"):
        PlantModel(POINT_MASS.name, **fields)
    with pytest.raises(PlantTypeError, match=r"^PlantModel: expected fields by name \(field=value\), by position at "
                                             r"most 7 \(name, .*, extras\), got 8 by position$"):
        PlantModel(*fields.values(), None)
    assert PlantModel(*fields.values()).extras is POINT_MASS.extras


def test_a_model_takes_only_plant_extras_and_claims_only_its_parameters():
    assert dataclasses.replace(POINT_MASS).extras.flat_speed_bound is None  # the default: no extras
    with pytest.raises(PlantTypeError, match=r"^PlantModel point_mass\.extras: expected a PlantExtras, "
                                             r"got \{'flat_speed_bound': .* \(dict\)$"):
        dataclasses.replace(POINT_MASS, extras={"flat_speed_bound": lambda values: 1.0})
    with pytest.raises(PlantDescriptionError, match=r"^PlantModel point_mass\.extras\.legacy_tables\['puck'\]: "
                                                    r"expected keys of its parameters \(drag, force_max, mass\), "
                                                    r"got mas$"):
        dataclasses.replace(POINT_MASS, extras=PlantExtras(legacy_tables={"puck": ("mas", "drag")}))


def test_extras_are_frozen_and_their_tables_read_only():
    extras = PlantExtras(reported=REPORTED, legacy_tables={"robot": ["wheel_radius", "track_width"]})
    with pytest.raises(dataclasses.FrozenInstanceError):
        extras.c_api = print
    with pytest.raises(TypeError):
        extras.reported["source"] = "blog"
    with pytest.raises(TypeError):
        extras.legacy_tables["other"] = ("wheel_radius",)
    assert extras.legacy_tables["robot"] == ("wheel_radius", "track_width")
    assert tuple(extras.reported) == REPORTED_KEYS and dict(extras.reported) == REPORTED


def test_builtin_plants_declare_what_they_extend():
    declared = {name: {f.name for f in dataclasses.fields(PlantExtras)
                       if getattr(registry.get(name).extras, f.name) is not None} for name in registry.BUILTIN_PLANTS}
    assert declared == {"ddwmr": {"article_checks", "reported", "c_api", "flat_speed_bound", "analytic_min_time",
                                  "legacy_tables"},
                        "ddwmr_dynamic": set(), "car": {"flat_speed_bound"}, "car_trailer": set(), "planar_vtol": set()}


PUCK = {"name": "puck", "duration": 5.0,
        "reference": {"type": "circle", "radius": 1.0, "speed": 0.3},
        "controller": {"type": "poles", "pole": 2.0, "integral": True, "sample_time": 0.01},
        "initial": {"position": [1.3, -0.2]}}
PUCK_PLANT = {"mass": 0.5, "drag": 0.1, "force_max": 0.5}


@pytest.fixture
def extended_point_mass():
    """The tests' point mass with a speed bound and an older table of its own, registered."""
    model = dataclasses.replace(POINT_MASS, extras=PlantExtras(
        flat_speed_bound=lambda values: 2 * values["force_max"] / values["drag"],
        legacy_tables={"puck": ("mass", "drag", "force_max")}))
    registry.register(model)
    yield model
    registry.unregister(model.name)


def test_any_plant_extends_the_design_file_and_the_speed_bound(extended_point_mass):
    """The stages read the extras of any registered plant, not only of the built-in ones."""
    from flatdesign.errors import DesignFileError
    from flatdesign.simulation.design import design_from_dict
    design = design_from_dict(json.loads(json.dumps({**PUCK, "puck": PUCK_PLANT})))
    assert design.model is extended_point_mass and design.plant.values == PUCK_PLANT
    assert design.flat_speed_bound == 2 * 0.5 / 0.1
    with pytest.raises(DesignFileError, match=r"^puck\.drag: missing key$"):
        design_from_dict({**PUCK, "puck": {"mass": 0.5, "force_max": 0.5}})
    plain = design_from_dict({**PUCK, "plant": {"model": "point_mass", **PUCK_PLANT}})
    assert plain.flat_speed_bound == design.flat_speed_bound


def test_without_extras_the_speed_bound_is_the_references(replace_extras):
    from flatdesign.simulation.design import SPEED_BOUND_FACTOR, load_design
    model = registry.get("car")
    replace_extras(model, flat_speed_bound=None)
    design = load_design("car")
    assert design.controller.speed_bound is None
    jet = design.reference.jet(design.sample_times()[:: max(1, design.n_samples // 2000)], 1)
    peak = max(float((row[1] ** 2).sum()) ** 0.5 for row in jet)
    assert design.flat_speed_bound == pytest.approx(SPEED_BOUND_FACTOR * peak, rel=1e-12)
    assert design.flat_speed_bound != design.plant.values["speed_max"]


def test_replace_extras_validates_and_restores(replace_extras):
    model = registry.get("car")
    before = model.extras
    with pytest.raises(PlantTypeError, match=r"^PlantExtras\.c_api: expected a callable"):
        replace_extras(model, c_api="fd_step")
    assert model.extras is before
    assert isinstance(model, PlantModel)


def test_the_overview_shows_what_a_plant_reports_and_nothing_without_it(replace_extras):
    from flatdesign.report.index_page import _overview
    row = ("<tr><td><i>article (reported)</i></td><td>ddwmr</td><td></td><td></td><td></td><td>0.28</td>"
           "<td>~120</td><td>&lt; 0.01</td><td></td></tr>")
    assert _overview({}).count("(reported)") == 1 and row in _overview({})
    replace_extras(registry.get("ddwmr"), reported={**REPORTED, "source": "blog", "max_error_m": "0.5"})
    assert "<i>blog (reported)</i></td><td>ddwmr</td><td></td><td></td><td></td><td>0.5</td>" in _overview({})
    replace_extras(registry.get("ddwmr"), reported=None)
    assert "(reported)" not in _overview({})


def test_the_bound_starts_from_the_plants_analytic_minimum_and_checks_against_it(replace_extras):
    """``minimum_time`` and ``bound_summary`` each ask the plant's ``analytic_min_time``, with the design."""
    from flatdesign.simulation import min_time
    from flatdesign.simulation.design import load_design
    model, design = registry.get("ddwmr"), load_design("default")
    asked = []
    known = model.extras.analytic_min_time
    replace_extras(model, analytic_min_time=lambda d: asked.append(d) or known(d))
    res = min_time.minimum_time(design, intervals=10)
    assert asked == [design] and [name for name, _, _ in res.starts][0] == "analytic path"
    summary = min_time.bound_summary(design, result=res, metrics={"settling_time_s": 10.0, "max_error_m": 1.0})
    assert asked == [design, design] and summary["analytic"]["matches"] is True
    assert summary["analytic"]["min_time_s"] == pytest.approx(res.min_time_s, abs=1e-4)
