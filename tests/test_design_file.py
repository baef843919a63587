"""The design file as one room: the one writer round-trips every design, escapes every string, and the
loader keeps the bytes it parsed; the loop types' registry drives both `[controller]` and `check`."""

import argparse
import dataclasses
import hashlib
import math
import tomllib
from math import comb

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from flatdesign import files
from flatdesign.cli import main as cli_main
from flatdesign.commands import check as check_command
from flatdesign.errors import DesignFileError, ParameterError
from flatdesign.export.c_export import resolve_design
from flatdesign.simulation import controller_types
from flatdesign.simulation.controller_types import LOOP_TYPES, Flag, LoopType, OuterLoopSpec
from flatdesign.simulation.design import BUILTIN_DESIGNS, SweepSpreads, design_from_dict, load_design, read_design
from flatdesign.simulation.design_file import dump_design, dump_table, toml_string, toml_value
from flatdesign.simulation.noise import Disturbance, MeasurementNoise
from flatdesign.simulation.planning import reference_toml

HOSTILE = ['"', '\\', 'a"b', 'end"\n[plant]\nmodel = "evil', "tab\there", "line\nbreak", "cr\rlf", "nul\x00",
           "del\x7f", "bell\x07", "é ü 中文 🚀", "\\u0041", "'single'", '"""triple"""', "\u2028\u2029", "\ufeffbom",
           "key = 1", "# not a comment"]


def _load_text(text):
    return design_from_dict(tomllib.loads(text))


# --------------------------------------------------------------------------- round trip

@pytest.mark.parametrize("name", BUILTIN_DESIGNS)
def test_every_builtin_design_round_trips(name, tmp_path):
    design = load_design(name)
    text = dump_design(design)
    assert _load_text(text) == design
    path = tmp_path / "d.toml"
    path.write_text(text, encoding="utf-8")
    again = load_design(str(path))
    assert again == design and dump_design(again) == text


def _loop(kind, order, lam):
    """Keys of a loop of ``kind`` with every error pole at ``-lam`` (stable, so the loader accepts it)."""
    chain = [comb(order, j) * lam ** (order - j) for j in range(order)]  # (s + lam)^order
    with_i = [comb(order + 1, j) * lam ** (order + 1 - j) for j in range(order + 1)]  # (s + lam)^(order+1)
    if kind == "pd":
        return {"kp": chain[0], "kd": chain[1]}
    if kind == "pid":
        return {"ki": with_i[0], "kp": with_i[1], "kd": with_i[2]}
    if kind == "chain":
        return {"gains": tuple(chain)}
    if kind == "poles":
        return {"pole": lam}
    num = tuple(-k for k in reversed(chain))
    if kind == "polynomial":
        return {"num": num, "den": (1.0,)}
    return {"expr": "-(" + " + ".join(f"{k!r}*s**{j}" for j, k in enumerate(chain)) + ")"}


_floats = st.floats(min_value=0.01, max_value=10.0, allow_nan=False)
_printable = st.text(st.characters(blacklist_categories=("Cs",)), max_size=40).filter(str.isprintable)


@st.composite
def designs(draw):
    base = load_design(draw(st.sampled_from(BUILTIN_DESIGNS)))
    order, m, n_x = base.order, len(base.model.plant.flat_output), len(base.model.plant.state)
    kinds = [k for k in LOOP_TYPES if order == 2 or k not in ("pd", "pid")]
    kind = draw(st.sampled_from(kinds))
    lam = draw(st.floats(min_value=0.2, max_value=4.0))
    Ts = draw(st.sampled_from([0.001, 0.002, 0.005, 0.01, 0.02]))
    optional = {k: draw(st.none() | _floats) for k in ("guard_floor", "max_measurement_jump", "speed_bound",
                                                       "integral_limit")}
    keys = _loop(kind, order, lam)
    if kind == "poles":
        keys["integral"] = draw(st.booleans())
    if kind == "chain" and draw(st.booleans()):  # an integral gain small enough to keep the poles stable
        keys["ki"] = draw(st.floats(min_value=0.0, max_value=0.01 * lam ** (order + 1)))
    controller = OuterLoopSpec(type=kind, order=order, sample_time=Ts, discretization=draw(st.sampled_from(
        ["zoh", "tustin"])), direction=draw(st.sampled_from([None, 1, -1])), **optional, **keys)
    assume(controller.sampled_stability[1])
    dist_kind = draw(st.sampled_from(["none", "constant", "step", "gaussian"]))
    vec = st.lists(st.floats(min_value=-1.0, max_value=1.0), min_size=m, max_size=m).map(tuple)
    dist = {"none": {}, "constant": {"value": draw(vec)}, "step": {"value": draw(vec), "time": draw(_floats)},
            "gaussian": {"std": tuple(abs(v) for v in draw(vec)), "seed": draw(st.integers(0, 2**31)),
                         "bandwidth_hz": draw(st.none() | _floats)}}[dist_kind]
    noise = MeasurementNoise(std=tuple(draw(st.lists(st.floats(0.0, 0.1), min_size=n_x, max_size=n_x))),
                             seed=draw(st.integers(0, 2**31)), states=n_x)
    spreads = SweepSpreads(position_offset_m=draw(st.none() | st.floats(0.0, 1.0)),
                           heading_offset_rad=draw(st.none() | st.floats(0.0, 3.0)),
                           parameter_mismatch=draw(st.none() | st.floats(0.0, 0.5)),
                           noise_std=draw(st.none() | st.lists(st.floats(0.0, 1.0), min_size=n_x,
                                                               max_size=n_x).map(tuple)),
                           disturbance_std=draw(st.none() | st.floats(0.0, 1.0)),
                           duration=draw(st.none() | st.floats(1.0, 100.0)))
    name = draw(st.from_regex(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,20}", fullmatch=True))
    return dataclasses.replace(base, controller=controller, disturbance=Disturbance(type=dist_kind, channels=m, **dist),
                               noise=noise, sweep=spreads, name=name, description=draw(_printable),
                               duration=draw(st.floats(min_value=1.0, max_value=60.0)))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(designs())
def test_generated_designs_round_trip(design):
    text = dump_design(design)
    assert _load_text(text) == design
    assert dump_design(_load_text(text)) == text


def test_equal_text_means_equal_designs():
    """The text identifies the design: one changed value changes it."""
    d = load_design("default")
    other = dataclasses.replace(d, controller=dataclasses.replace(d.controller, kd=d.controller.kd * (1 + 2**-50)))
    assert other != d and dump_design(other) != dump_design(d)


# --------------------------------------------------------------------------- escaping

@pytest.mark.parametrize("text", HOSTILE)
def test_hostile_strings_come_back_as_written(text):
    parsed = tomllib.loads(dump_table("t", {"s": text, "after": 1}))
    assert parsed == {"t": {"s": text, "after": 1}}


@given(st.text(st.characters(blacklist_categories=("Cs",))))
def test_any_string_comes_back_as_written(text):
    assert tomllib.loads(f"k = {toml_string(text)}") == {"k": text}


def test_a_lone_surrogate_and_a_non_finite_number_are_refused_by_name():
    with pytest.raises(ParameterError, match=r"^reference.type: expected text of Unicode scalar values"):
        dump_table("reference", {"type": "a\ud800"})
    with pytest.raises(ParameterError, match=r"^t.x\[1\]: expected a finite number, got inf"):
        dump_table("t", {"x": [1.0, math.inf]})


@pytest.mark.parametrize("text", [t for t in HOSTILE if t.isprintable()])
def test_a_hostile_description_round_trips(text):
    design = dataclasses.replace(load_design("default"), description=text)
    assert _load_text(dump_design(design)).description == text


def test_plans_table_cannot_inject_keys():
    table = {"type": 'spline"\nmodel = "evil', "points": [[0.0, 0.0], [1.0, 2.0]], "times": [0.0, 1.0],
             "periodic": False, "degree": 5}
    parsed = tomllib.loads(reference_toml(table))
    assert set(parsed) == {"reference"} and parsed["reference"]["type"] == table["type"]
    assert parsed["reference"]["points"] == table["points"]


def test_keys_that_are_not_bare_are_quoted():
    assert tomllib.loads(dump_table("t", {"a b": 1, 'q"': 2})) == {"t": {"a b": 1, 'q"': 2}}
    assert toml_value({"x y": True}) == '{"x y" = true}'


# --------------------------------------------------------------------------- the bytes parsed

def test_read_design_keeps_the_bytes_it_parsed(tmp_path):
    text = dump_design(load_design("default")).replace("\n", "\r\n")
    data = b"\xef\xbb\xbf" + text.encode("utf-8")
    path = tmp_path / "bom.toml"
    path.write_bytes(data)
    loaded = read_design(str(path))
    assert loaded.source.data == data and loaded.source.path == str(path)
    assert loaded.design == load_design("default")


def test_the_export_hashes_the_bytes_it_loaded_and_reads_the_file_once(tmp_path, monkeypatch):
    path = tmp_path / "mine.toml"
    path.write_text(dump_design(load_design("paper")), encoding="utf-8")
    calls = []
    read = files.read_bytes

    def counting(*args, **kwargs):
        calls.append(args[0])
        return read(*args, **kwargs)
    monkeypatch.setattr(files, "read_bytes", counting)
    design, identity = resolve_design(str(path))
    assert len(calls) == 1
    assert identity.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert identity.sha256_of == f"design file {path}" and design.name == "paper"


def test_a_missing_design_still_names_the_closest_builtin():
    with pytest.raises(DesignFileError, match="did you mean 'default'"):
        resolve_design("defualt")


# --------------------------------------------------------------------------- the loop types' registry

def _check_parser():
    parser = argparse.ArgumentParser()
    check_command.add_arguments(parser)
    return parser


def test_check_has_exactly_the_registrys_flags():
    options = {a.option_strings[0] for a in _check_parser()._actions if a.option_strings}
    registry = {f.name for loop in LOOP_TYPES.values() for f in loop.FLAGS}
    assert registry <= options
    assert options - registry == {"-h", "--design", "--region", "--order", "--json"}


@pytest.mark.parametrize("kind", list(LOOP_TYPES))
def test_controller_keys_are_the_loop_types_fields(kind):
    required, optional = LOOP_TYPES[kind].table_keys()
    assert required + optional == tuple(f.name for f in dataclasses.fields(LOOP_TYPES[kind]))
    assert set(required + optional) <= {f.name for f in dataclasses.fields(OuterLoopSpec)}
    text = dump_design(load_design("default")).replace('type = "pid"', f'type = "{kind}"\nbogus = 1')
    with pytest.raises(DesignFileError, match=r"^controller\.bogus: unknown key \(allowed: ") as err:
        _load_text(text)
    allowed = set(str(err.value).split("(allowed: ")[1].split(")")[0].split(", "))
    common = {"type", "sample_time", "discretization", "guard_floor", "u_min", "direction", "max_measurement_jump",
              "speed_bound", "integral_limit"}
    assert allowed == set(required + optional) | common


@dataclasses.dataclass(frozen=True)
class _PI(LoopType):
    """A loop type registered only by the test below: ``G = -(kp + ki/s)``."""

    kp: object
    ki: object
    NAME = "pi"
    FLAGS = (Flag("--pi", 2, ("KP", "KI"), "PI loop"),)

    @classmethod
    def from_flags(cls, args, order, number):
        return cls(*(number("--pi", v) for v in args.pi))

    def transfer_function(self, order):
        from flatdesign.control.outer_loop import make_outer_loop
        return make_outer_loop([-self.kp, -self.ki], [1, 0], order=order)


def test_a_registered_loop_type_reaches_check_and_the_design_file(monkeypatch, capsys):
    monkeypatch.setitem(controller_types.LOOP_TYPES, "pi", _PI)
    assert "--pi" in {a.option_strings[0] for a in _check_parser()._actions if a.option_strings}
    assert cli_main(["check", "--order", "1", "--pi", "2", "1"]) == 0  # s - G = (s^2 + 2 s + 1)/s
    assert "Verdict: both criteria hold" in capsys.readouterr().out
    text = dump_design(load_design("default")).replace('type = "pid"', 'type = "pi"').replace("kd = 9.0\n", "")
    # the type and its keys are accepted; s^2 + kp + ki/s has unstable error dynamics in continuous time,
    # which is named first: no sample time would fix it
    with pytest.raises(DesignFileError, match=r"^controller: the continuous error dynamics s\^2 - G are unstable "
                                              r"\(Criterion 1: .*\); change the gains \(flatdesign check\)$"):
        _load_text(text)


def test_a_sample_time_too_long_for_a_stable_loop_names_the_sample_time():
    text = dump_design(load_design("default")).replace("sample_time = 0.01", "sample_time = 0.5")
    with pytest.raises(DesignFileError, match=r"^controller.sample_time: the sampled error dynamics are unstable "
                                              r"at 0.5 s .*; reduce the sample time or the gains$"):
        _load_text(text)
