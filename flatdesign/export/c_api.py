"""The C sources of an export, for any plant: the generic API, the plant's own API, the example and the PIL.

:func:`export_sources` turns a design (and its :class:`~flatdesign.export.record.ExportRecord`)
into the text of every exported file. The generic API is the same for every plant, its
sizes are macros and its vectors follow :mod:`flatdesign.control.inner_loop`'s conventions
(documented in the header, with the plant's names and units):

* ``fd_init_state(s, zeta0)``, ``fd_step_plant(s, x, ref, act)``,
  ``fd_step_plant_disturbed(s, x, ref, disturbance, act)``, ``fd_reference(t, ref)``,
  ``fd_state_get(s, v)`` / ``fd_state_set(s, v)``;
* ``FD_PLANT_STATE_SIZE``, ``FD_FLAT_OUTPUTS``, ``FD_ORDER``, ``FD_REF_SIZE``
  (``ref[j * FD_FLAT_OUTPUTS + i]`` is ``y_i^(j)``), ``FD_ACTUATORS``,
  ``FD_PROLONGATION_STATES``, ``FD_OUTER_ORDER``, ``FD_STATE_SIZE``, ``FD_SAMPLE_TIME``,
  ``FD_DIRECTION``, ``FD_GUARD_FLOOR``, one ``FD_PARAM_<KEY>`` per plant parameter,
  ``FD_ACTUATOR_LOW`` and ``FD_ACTUATOR_HIGH`` (initializer lists of each actuator's range) and,
  where every limit is symmetric, ``FD_ACTUATOR_LIMITS`` (``|act[i]| <= FD_ACTUATOR_LIMITS[i]``).

``fd_state`` has one member per prolongation state, named after it (e.g. ``u``),
then ``xi[FD_FLAT_OUTPUTS][FD_OUTER_ORDER]`` (only when the outer loop has states),
``y_last`` and ``age``.

A plant may add C of its own through the ``c_api`` field of its
:class:`~flatdesign.symbolic.extras.PlantExtras`: a callable taking a :class:`CApiContext`
and returning ``{"declarations": header text, "definitions": source text}``: a
plant keeps an API of its own that way, on top of the generic one (see
:mod:`flatdesign.plants` for those that have one). No plant name appears in this module.

Every name or text from the design or the plant that reaches C goes through
:mod:`flatdesign.export.c_text`: into comments escaped, into code only as a checked
identifier (or replaced by a neutral one, e.g. ``zeta_0``).
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from importlib import resources
from string import Template

import casadi as ca
import numpy as np

from flatdesign import __version__
from flatdesign.control.certification import threshold_text
from flatdesign.control.controller import AGE_NEVER, OVERFLOW_LIMIT, controller_step_function, limit_check_function
from flatdesign.errors import ExportError, ParameterError
from flatdesign.export import c_text
from flatdesign.export.codegen import generate_c_text
from flatdesign.simulation.references import REFERENCE_TYPES
from flatdesign.simulation.simulator import plant_integrator, plant_step_function

__all__ = ["GENERATED_BASENAME", "GENERATED_FUNCTION", "REFERENCE_FUNCTION", "EXAMPLE_PLANT_FUNCTION",
           "EXAMPLE_SUBSTEPS", "MAX_REFERENCE_OPERATIONS", "ApiDimensions", "CApiContext", "export_sources",
           "check_reference_size", "template_text"]

GENERATED_BASENAME = "fd_controller_gen"
GENERATED_FUNCTION = "fdgen_step"
REFERENCE_FUNCTION = "fdgen_reference"
LIMIT_FUNCTION = "fdgen_limits"
EXAMPLE_PLANT_BASENAME = "fd_example_plant"
EXAMPLE_PLANT_FUNCTION = "fdsim_plant_step"
EXAMPLE_REFERENCE_FUNCTION = "fdsim_reference"
#: How the example steps its plant: None, the default of
#: :func:`flatdesign.simulation.simulator.simulate` (the plant's exact held-input flow when it
#: declares one, else 4 RK4 substeps), so both integrate alike.
EXAMPLE_SUBSTEPS = None
#: Most operations of the reference jet's generated C (each of its two copies). The C is one function
#: whose size grows with the reference's pieces (about 40 operations, 25 bytes of C each, per spline
#: point, waypoint or composite segment); measured with gcc -O2 on the project's 2-core machine:
#: 4214 operations (100 waypoints, 104 kB) compile in 7 s, 8314 (200 waypoints, 202 kB) in 18 s, and
#: 2000 waypoints (2.2 MB) had not compiled after 5 minutes.
MAX_REFERENCE_OPERATIONS = 8000
#: Members of fd_state the generic layout uses itself.
_RESERVED_MEMBERS = frozenset({"xi", "y_last", "age"})
_COLUMN_TEXT = re.compile(r"[A-Za-z0-9_\[\]/^*.\- ]*")


def template_text(name: str) -> Template:
    """The export template ``flatdesign/export/templates/<name>``."""
    return Template(resources.files("flatdesign").joinpath("export", "templates", *name.split("/")).read_text())


def _unit_text(unit: str) -> str:
    """A unit for the example's column header: ``N m`` -> ``N*m``; only ``[A-Za-z0-9_/^*.-]`` kept."""
    unit = "*".join(str(unit).split())
    return re.sub(r"[^A-Za-z0-9_/^*.\-]", "", unit)


def _column_name(name: str, fallback: str) -> str:
    return name if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,30}", name) else fallback


@dataclass(frozen=True, eq=False)
class CApiContext:
    """What a plant's ``PlantExtras.c_api`` may use to write its own C (see the module docstring).

    Attributes
    ----------
    design : Design
    config : ControllerConfig
    use_float : bool
    """

    design: object
    config: object
    use_float: bool

    def literal(self, value) -> str:
        """A C literal of type ``fd_real`` that round-trips (``0.033f`` in float)."""
        return c_text.real_literal(value, self.use_float)

    @property
    def parameters(self) -> dict:
        """The plant's parameter values by TOML key."""
        return dict(zip(self.config.model.parameter_keys, self.config.params))

    @property
    def guard_floor(self):
        return self.config.guard_floor

    def carried_bound(self, state: str):
        """The bound of the plant input prolongation state ``state`` carries (None: it carries none)."""
        for s, bound in self.config.carried_bounds.items():
            if s.name == state:
                return bound
        return None

    def comment(self, text) -> str:
        """``text`` made safe inside a C comment."""
        return c_text.comment(text)


class _Plant:
    """Names, units and layout of one design's plant, as the C sources use them."""

    def __init__(self, design, config):
        self.design, self.config = design, config
        self.model = design.model
        self.loop = loop = config.inner
        c_text.identifier(self.model.name, "plant name")
        units = {}
        for item in self.model.initial:
            parts = [u.strip() for u in str(item.unit).split(",")]
            for i, s in enumerate(item.symbols):
                units[s] = parts[i] if len(parts) == len(item.symbols) else str(item.unit)
        self.state_units = [units.get(s, "") for s in loop.plant_states]
        self.zeta_units = [units.get(s, "") for s in loop.prolongation_states]
        self.actuator_units = list(self.model.actuator_units(loop.actuators))
        self.flat_index = [loop.plant_states.index(c) for c in loop.flat_output]
        flat_units = {self.state_units[i] for i in self.flat_index}
        self.error_unit = flat_units.pop() if len(flat_units) == 1 else ""
        self.members = self._member_names()

    def _member_names(self) -> list:
        names, seen = [], set()
        for i, s in enumerate(self.loop.prolongation_states):
            name = s.name
            try:
                c_text.identifier(name, "prolongation state")
                ok = name not in _RESERVED_MEMBERS and name not in seen
            except ExportError:
                ok = False
            name = name if ok else f"zeta_{i}"
            seen.add(name)
            names.append(name)
        return names


def _lines(items) -> str:
    return "".join(f" *         {c_text.comment(text)}\n" for text in items)


def _num(values) -> str:
    return ", ".join(repr(float(v)) for v in values)


def _reference_text(reference) -> str:
    kind = next((k for k, cls in REFERENCE_TYPES.items() if type(reference) is cls), type(reference).__name__)
    return f"type {kind}, {reference!r}"


def _reference_function(design, name: str) -> ca.Function:
    """``name(t) -> ref``: the design's reference jet, from ``Reference.casadi_jet``."""
    t = ca.SX.sym("t")
    try:
        jet = design.reference.casadi_jet(t, design.order)
    except ParameterError as exc:
        raise ExportError(f"design.reference: {exc}") from None
    reference = ca.Function(name, [t], [ca.cse(ca.vec(jet))], ["t"], ["ref"])
    size = reference.n_instructions()
    if size > MAX_REFERENCE_OPERATIONS:
        raise ExportError(f"design.reference: expected a reference whose C jet takes at most "
                          f"{MAX_REFERENCE_OPERATIONS} operations (about 200 spline points, waypoints or composite "
                          f"segments; a larger C function takes gcc minutes), got {size}: use fewer points")
    if reference.size1_out(0) != design.inner.reference_size:
        raise ExportError(f"design.reference: its jet has {reference.size1_out(0)} entries, the controller "
                          f"reads {design.inner.reference_size}")
    return reference


def check_reference_size(design) -> None:
    """Refuse, before anything else is computed, a reference whose C jet exceeds :data:`MAX_REFERENCE_OPERATIONS`.

    Parameters
    ----------
    design : Design
        The design whose reference would be exported.

    Raises
    ------
    ExportError
        One line with the reference's operation count and the cap.
    """
    _reference_function(design, REFERENCE_FUNCTION)


#: The wrapper's check of the monitored limits (only for a plant that has some): the measured state,
#: the controller state before the step and the applied actuators; it sets a bit, never an output.
_LIMIT_CHECK = """    {
        const fd_real *limit_arg[fdgen_limits_SZ_ARG + 1];
        fd_real *limit_res[fdgen_limits_SZ_RES + 1];
        casadi_int limit_iw[fdgen_limits_SZ_IW + 1];
        fd_real limit_w[fdgen_limits_SZ_W + 1], exceeded[1];
        for (i = 0; i < fdgen_limits_SZ_ARG + 1; ++i) {
            limit_arg[i] = NULL;
        }
        for (i = 0; i < fdgen_limits_SZ_RES + 1; ++i) {
            limit_res[i] = NULL;
        }
        limit_arg[0] = v;
        limit_arg[1] = x;
        limit_arg[2] = act_out;
        limit_res[0] = exceeded;
        if (fdgen_limits(limit_arg, limit_res, limit_iw, limit_w, 0) != 0 || !(exceeded[0] < FD_REAL_C(0.5))) {
            code |= FD_LIMIT_EXCEEDED;
        }
    }
"""


def _limit_check_function(config):
    """``fdgen_limits``: which monitored limits are crossed (:func:`~flatdesign.control.controller.limit_check_function`)."""
    check = limit_check_function(config)
    sx_in = check.sx_in()
    # one output: 1 if any is crossed (the step's FD_LIMIT_EXCEEDED bit)
    exceeded = ca.mmax(check(*sx_in))
    return ca.Function(LIMIT_FUNCTION, sx_in, [exceeded], check.name_in(), ["exceeded"])


def _generated_functions(design, config):
    """``(fdgen_step, fdgen_reference)``: the controller step and the reference jet, CasADi functions."""
    # The wrapper applies the bad-input rule itself (valid < 0.5: FD_BAD_INPUT, nothing
    # written), so the generated step skips the selections it would never read.
    step = controller_step_function(config, select_invalid=False)
    # ca.cse merges the repeated sin/cos of the angles (outer loop and rho each build their
    # own): the same operations on the same operands, so the results are unchanged.
    sx_in = step.sx_in()
    named = ca.Function(GENERATED_FUNCTION, sx_in, ca.cse(step(*sx_in)), step.name_in(), step.name_out())
    return named, _reference_function(design, REFERENCE_FUNCTION)


def _example_plant_function(design):
    """``fdsim_plant_step(x, act) -> x_next``: the simulator's plant step with the design's plant parameters."""
    plant_step = plant_step_function(design.model, design.controller.sample_time, EXAMPLE_SUBSTEPS)
    loop = design.inner
    x = ca.SX.sym("x", len(loop.plant_states))
    act = ca.SX.sym("act", len(loop.actuators))
    return ca.Function(EXAMPLE_PLANT_FUNCTION, [x, act], [plant_step(x, act, ca.DM(design.plant.vector))],
                       ["x", "act"], ["x_next"])


def _probe_cases(design, config, plant: _Plant) -> str:
    """The stack probe's cases (see ``pil/stack_probe.c``) as C initializers."""
    loop = plant.loop
    n_x, n_z = len(loop.plant_states), len(loop.prolongation_states)
    ref0 = design.reference_vector([0.0])[0]
    ff = loop.feedforward(ref0[None, :], np.array(config.params), loop.chart_for_direction(config.direction))
    x_on, z_on = ff["x"][0], ff["zeta"][0]
    if not (np.all(np.isfinite(x_on)) and np.all(np.isfinite(z_on))):
        x_on, z_on = design.initial.plant_state(), design.initial.prolongation()
    angles = [i for i, s in enumerate(loop.plant_states) if s in set(loop.plant.angles)]
    far = x_on.copy()
    far[plant.flat_index] += 5.0
    large = x_on.copy()
    large[angles] += 1e7
    cases = [("tracking", z_on, x_on, ref0), ("saturating", np.zeros(n_z), far, ref0),
             ("standstill", np.zeros(n_z), np.zeros(n_x), np.zeros_like(ref0)),
             ("reverse", -np.abs(z_on), x_on, ref0), ("large_heading", z_on, large, ref0),
             ("bad_input", z_on, x_on, ref0)]
    rows = []
    for name, z, x, r in cases:
        z = list(z) + [0.0]  # one more: the array has FD_PROLONGATION_STATES + 1 entries
        rows.append(f'        {{"{name}", {{{_num(z)}}}, {{{_num(x)}}}, {{{_num(r)}}}}},')
    return "\n".join(rows)


def _disturbance_code(design, m: int, lit) -> tuple[str, str]:
    """``(body, comment)`` of the example's disturbance function."""
    dist = design.disturbance
    zeros = "".join(f"    d[{i}] = {lit(0.0)};\n" for i in range(m))
    if dist.type == "constant":
        body = "    (void)t;\n" + "".join(f"    d[{i}] = {lit(v)};\n" for i, v in enumerate(dist.value))
        return body, ": constant"
    if dist.type == "step":
        values = "".join(f"        d[{i}] = {lit(v)};\n" for i, v in enumerate(dist.value))
        body = (f"    if (t >= {c_text.real_literal(dist.time)}) {{\n{values}    }} else {{\n"
                + zeros.replace("    d", "        d") + "    }\n")
        return body, f": a step at {dist.time!r} s"
    note = "" if dist.type == "none" else f" (the design's {dist.type} disturbance is left out: it is random)"
    return "    (void)t;\n" + zeros, ": none" + note


def export_sources(design, record, use_float: bool, design_name: str) -> dict:
    """The text of every file of the export, by relative path (the manifest excepted).

    Parameters
    ----------
    design : Design
    record : ExportRecord
        The design's certificate and scenario (:func:`flatdesign.export.record.export_record`).
    use_float : bool
        ``fd_real = float``.
    design_name : str
        Name for the header comment (escaped).

    Raises
    ------
    ExportError
        If the reference has no CasADi form, or a name of the plant cannot become C.
    """
    config = design.controller_config()
    plant = _Plant(design, config)
    loop = plant.loop
    lit = lambda v: c_text.real_literal(v, use_float)  # noqa: E731 - local shorthand
    com = c_text.comment
    m, r, n_x, n_z = loop.flat_dimension, loop.order, len(loop.plant_states), len(loop.prolongation_states)
    n_act, n_o = len(loop.actuators), config.outer_order
    layout = config.state_layout
    if layout["zeta"].start != 0 or layout["age"].stop != config.state_size:
        raise ExportError("controller state layout: expected [zeta, xi, y_last, age]")  # the wrapper's layout

    step, reference = _generated_functions(design, config)
    monitored = loop.plant.monitored_limits
    functions = [step, reference] + ([_limit_check_function(config)] if monitored else [])
    gen_c, gen_h = generate_c_text(functions, GENERATED_BASENAME, use_float, prefix="fdgen_")
    # The example's plant is the simulated world: always double, whatever fd_real is.
    sim_c, sim_h = generate_c_text([_example_plant_function(design),
                                    _reference_function(design, EXAMPLE_REFERENCE_FUNCTION)],
                                   EXAMPLE_PLANT_BASENAME, False, prefix="fdsim_")

    cert = record.certificate
    refusals = record.refusals()
    banner = ""
    if refusals:
        banner = (" *\n * UNCERTIFIED: exported (--allow-uncertified, --allow-unproved) although\n"
                  + "".join(f" *   - {com(text)};\n" for text in refusals)
                  + " * Do not use it as a certified controller.\n")
    for text in record.warnings():
        banner += f" *\n * WARNING: {com(text)}.\n"
    feasibility = record.feasibility
    feasibility_text = "not checked" if feasibility is None else feasibility.text().split(": ", 1)[1]
    params = {p.key: p for p in plant.model.parameters}
    parameter_lines = "".join(
        f" *   {com(key)} = {value!r} {com(params[key].unit)} ({com(params[key].kind)})\n"
        for key, value in zip(plant.model.parameter_keys, config.params))
    parameter_macros = ""
    seen = set()
    for key, value in zip(plant.model.parameter_keys, config.params):
        macro = "FD_PARAM_" + c_text.identifier(key, f"plant parameter {key!r}").upper()
        if macro in seen:
            raise ExportError(f"plant parameters: two parameters give the macro {macro}")
        seen.add(macro)
        parameter_macros += f"#define {macro} {lit(value)} /* {com(params[key].unit)} */\n"
    ranges = config.ranges
    limit_macros = ("#define FD_ACTUATOR_LIMITS {" + ", ".join(lit(v) for v in ranges.high) + "} /* |act[i]| <= "
                    "FD_ACTUATOR_LIMITS[i], an initializer list */\n" if ranges.is_symmetric() else "")
    limit_macros += ("#define FD_ACTUATOR_LOW {" + ", ".join(lit(v) for v in ranges.low) + "} /* FD_ACTUATOR_LOW[i] "
                     "<= act[i], an initializer list */\n"
                     "#define FD_ACTUATOR_HIGH {" + ", ".join(lit(v) for v in ranges.high) + "} /* act[i] <= "
                     "FD_ACTUATOR_HIGH[i], an initializer list */\n")
    limit_macros += (f"#define FD_MONITORED_LIMITS {len(monitored)} /* monitored limits (see above): reported by "
                     f"FD_LIMIT_EXCEEDED, never acted on */\n")
    if monitored:
        low, high = loop.monitored_ranges(config.params).low, loop.monitored_ranges(config.params).high
        limit_macros += ("#define FD_MONITORED_LOW {" + ", ".join(lit(v) for v in low) + "} /* an initializer "
                         "list */\n#define FD_MONITORED_HIGH {" + ", ".join(lit(v) for v in high) + "} /* an "
                         "initializer list */\n")
    monitored_units = plant.model.monitored_units()
    monitored_ranges = loop.monitored_ranges(config.params)
    monitored_lines = _lines([f"{j}: {com(m.name)} within [{monitored_ranges.low[j]!r}, {monitored_ranges.high[j]!r}]"
                              + (f" {com(u)}" if u else "") for j, (m, u) in enumerate(zip(monitored, monitored_units))]
                             or ["none"])
    limit_check = _LIMIT_CHECK if monitored else ""
    guard = loop.plant.guard
    guard_macros = ""
    if guard is not None and config.guard_floor is not None:
        guard_macros = (f"#define FD_GUARD_FLOOR      {lit(config.guard_floor)} /* {com(guard.unit)}, singularity "
                        f"guard: the feedback uses |{com(guard.quantity.name)}| >= this */\n")
    state_lines = _lines(f"x[{i}] {s.name} ({u})" for i, (s, u) in enumerate(zip(loop.plant_states,
                                                                                 plant.state_units)))
    ref_lines = _lines(f"ref[{j * m + i}] = {c.name}" + ("'" * j if j <= 3 else f"^({j})")
                       for j in range(r + 1) for i, c in enumerate(loop.flat_output))
    actuator_lines = _lines(
        f"act[{i}] {a.name} ({u}), " + (f"limit {ranges.high[i]!r}" if ranges.is_symmetric(i)
                                        else f"range [{ranges.low[i]!r}, {ranges.high[i]!r}]")
        for i, (a, u) in enumerate(zip(loop.actuators, plant.actuator_units)))
    zeta_lines = _lines([f"zeta[{i}] {s.name} ({u}), member s->{name}" for i, (s, u, name) in
                         enumerate(zip(loop.prolongation_states, plant.zeta_units, plant.members))] or ["none"])
    angle_names = ", ".join(s.name for s in loop.plant.angles) or "none in this plant"

    state_members = "".join(f"    fd_real {name}; /* prolongation state {com(s.name)} ({com(u)}) */\n"
                            for name, s, u in zip(plant.members, loop.prolongation_states, plant.zeta_units))
    if n_o:
        state_members += ("    fd_real xi[FD_FLAT_OUTPUTS][FD_OUTER_ORDER]; /* outer-loop state per channel: "
                          + ", ".join(f"xi[{i}] {com(c.name)}" for i, c in enumerate(loop.flat_output)) + " */\n")
    carried = config.carried_ranges

    def within(s):  # the comment stating a carried state's range
        low, high = carried[s]
        return f"|{com(s.name)}| <= {high!r}" if low == -high else f"{low!r} <= {com(s.name)} <= {high!r}"

    zeta_param = ("const fd_real zeta0[FD_PROLONGATION_STATES]" if n_z else "const fd_real *zeta0")
    zeta_start = "".join(
        f"    v[{i}] = fd_start_value(zeta0, {i}, {lit(carried.get(s, (0.0, 0.0))[0])}, "
        f"{lit(carried.get(s, (0.0, 0.0))[1])}); /* {com(s.name)}" + (f", {within(s)}" if s in carried else "")
        + " */\n" for i, s in enumerate(loop.prolongation_states)) or "    (void)zeta0;\n"
    zeta_clamp = "".join(  # fd_state_set: the values are finite here, so only the range acts
        f"    w[{i}] = fd_start_value(v, {i}, {lit(carried[s][0])}, {lit(carried[s][1])}); /* {within(s)} */\n"
        for i, s in enumerate(loop.prolongation_states) if s in carried)
    zeta_helpers = ("/* A start value of a prolongation state: 0 if not finite, within [low, high] (if low < high). */\n"
                    "static fd_real fd_start_value(const fd_real *zeta0, int i, fd_real low, fd_real high)\n{\n"
                    "    fd_real z = (zeta0 != NULL && isfinite(zeta0[i])) ? zeta0[i] : FD_REAL_C(0.0);\n"
                    "    if (low < high) {\n        if (z > high) {\n            z = high;\n"
                    "        } else if (z < low) {\n            z = low;\n        }\n    }\n    return z;\n}\n\n"
                    if n_z else "")
    state_to_vector = "".join(f"    v[{i}] = s->{name};\n" for i, name in enumerate(plant.members))
    vector_to_state = "".join(f"    s->{name} = v[{i}];\n" for i, name in enumerate(plant.members))

    c_api = plant.model.extras.c_api
    extra = {"declarations": "", "definitions": ""}
    if c_api is not None:
        out = c_api(CApiContext(design, config, use_float))
        if not isinstance(out, dict) or set(out) - set(extra):
            raise ExportError(f"plant {plant.model.name}: its PlantExtras.c_api must return a dict with "
                              "'declarations' and 'definitions'")
        extra.update(out)

    scenario = record.metrics
    scenario_text = (f"{'settles' if scenario['settled'] else 'does NOT settle'}, max |e| "
                     f"{scenario['max_error_m']:.4g}, final |e| {record.final_error:.3g}, saturated "
                     f"{100 * scenario['saturated_fraction']:.1f} % of the samples")
    identity = record.identity
    subs = {
        "version": __version__, "casadi_version": ca.__version__, "banner": banner,
        "plant_name": plant.model.name, "plant_description": com(plant.model.description),
        "design_name": com(design_name), "design_description": com(design.description or "(no description)"),
        "design_sha256": identity.sha256, "design_sha256_of": com(identity.sha256_of),
        "canonical_sha256": identity.canonical_sha256 or "n/a",
        "real_name": "float" if use_float else "double", "is_float": str(int(use_float)),
        "real_literal": "(x##f)" if use_float else "(x)",
        "parameter_lines": parameter_lines, "flat_outputs": str(m), "order": str(r),
        "g_text": com(record.outer_loop()["text"]), "g_num": com(_num(cert.num)), "g_den": com(_num(cert.den)),
        "sample_time_s": repr(float(config.sample_time)), "discretization": com(design.controller.discretization),
        "c1_verdict": "holds" if cert.criterion1 else "FAILS", "c1_reason": com(cert.criterion1_reason),
        "c2_verdict": "holds" if cert.criterion2 else "FAILS",
        "c2_min": threshold_text(cert.criterion2_min, cert.criterion2_margin),
        "c2_omega": f"{cert.criterion2_omega:.6g}", "sampled_rho": f"{record.sampled_spectral_radius:.6g}",
        "sampled_verdict": "stable" if record.sampled_stable else "UNSTABLE",
        "duration_s": repr(float(design.duration)), "scenario": com(scenario_text),
        "feasibility": com(feasibility_text),
        "proof_lines": "".join(f" *   {com(name)}: {com(p.status)}"
                               + (f" ({com(where['check'])})" if (where := p.counterexample or p.unproved) else "")
                               + "\n" for name, p in record.proofs.items()) or " *   none run\n",
        "state_lines": state_lines, "ref_lines": ref_lines, "actuator_lines": actuator_lines,
        "zeta_lines": zeta_lines, "angle_names": com(angle_names),
        "n_x": str(n_x), "m": str(m), "ref_size": str(loop.reference_size), "n_act": str(n_act),
        "n_zeta": str(n_z), "outer_order": str(n_o), "state_size": str(config.state_size),
        "sample_time": lit(config.sample_time), "direction": str(int(config.direction)),
        "guard_macros": guard_macros, "parameter_macros": parameter_macros, "limit_macros": limit_macros,
        "state_members": state_members, "zeta_param": zeta_param, "reference_text": com(_reference_text(design.reference)),
        "plant_declarations": extra["declarations"], "plant_definitions": extra["definitions"],
        "zeta_helpers": zeta_helpers, "state_to_vector": state_to_vector, "vector_to_state": vector_to_state,
        "zeta_start": zeta_start, "age_never": lit(AGE_NEVER), "zeta_clamp": zeta_clamp,
        "overflow_limit": lit(OVERFLOW_LIMIT),
        "zero_disturbance": ", ".join(lit(0.0) for _ in range(m)),
        "monitored_lines": monitored_lines, "limit_check": limit_check,
    }

    # The example: the design's own scenario.
    dist_body, dist_comment = _disturbance_code(design, m, lit)
    notes = []
    if any(design.noise.std):
        notes.append("The design's measurement noise is left out (it is random).")
    if design.disturbance.type == "gaussian":
        notes.append("The design's gaussian disturbance is left out (it is random).")
    columns = " ".join([f"{_column_name(s.name, f'x{i}')}[{_unit_text(u)}]" for i, (s, u) in
                        enumerate(zip(loop.plant_states, plant.state_units))]
                       + [f"{_column_name(a.name, f'act{i}')}[{_unit_text(u)}]" for i, (a, u) in
                          enumerate(zip(loop.actuators, plant.actuator_units))])
    columns = columns.replace("[]", "")
    if not _COLUMN_TEXT.fullmatch(columns):  # unreachable: names and units are filtered above
        raise ExportError(f"example columns: cannot write {columns!r} into C")
    zeta0 = design.initial.prolongation()
    example = {
        "plant_name": plant.model.name, "integrator": plant_integrator(plant.model, EXAMPLE_SUBSTEPS),
        "scenario_notes": "".join(f" * {com(n)}\n" for n in notes),
        "duration": repr(float(design.duration)), "x0": _num(design.initial.plant_state()),
        "zeta_comment": (" and prolongation states (" + com(", ".join(s.name for s in loop.prolongation_states)) + ")"
                         if n_z else ""),
        "zeta0_definition": (f"static const fd_real fd_example_zeta0[FD_PROLONGATION_STATES] = "
                             f"{{{', '.join(lit(v) for v in zeta0)}}};\n" if n_z else ""),
        "zeta0_argument": "fd_example_zeta0" if n_z else "NULL",
        "flat_index": ", ".join(str(i) for i in plant.flat_index),
        "disturbance_code": dist_body, "disturbance_comment": com(dist_comment),
        "columns": columns, "error_unit": _unit_text(plant.error_unit),
    }
    pil = {"version": __version__, "cases": _probe_cases(design, config, plant)}

    sources = {
        "flatdesign_controller.h": template_text("flatdesign_controller.h").substitute(subs),
        "flatdesign_controller.c": template_text("flatdesign_controller.c").substitute(subs),
        f"{GENERATED_BASENAME}.c": gen_c, f"{GENERATED_BASENAME}.h": gen_h,
        "Makefile": template_text("Makefile").substitute(version=__version__),
        "example/main.c": template_text("example_main.c").substitute(example),
        f"example/{EXAMPLE_PLANT_BASENAME}.c": sim_c, f"example/{EXAMPLE_PLANT_BASENAME}.h": sim_h,
        "example/Makefile": template_text("example_Makefile").substitute(),
    }
    for name in ("Makefile", "startup.S", "mps2_an386.ld", "footprint.c", "stack_probe.c"):
        sources[f"pil/{name}"] = template_text(f"pil/{name}").substitute(pil)
    return sources


@dataclass(frozen=True)
class ApiDimensions:
    """The sizes the header defines (also recorded in the manifest)."""

    plant_state_size: int
    flat_outputs: int
    order: int
    reference_size: int
    actuators: int
    prolongation_states: int
    outer_order: int
    state_size: int

    @classmethod
    def of(cls, config) -> ApiDimensions:
        loop = config.inner
        return cls(len(loop.plant_states), loop.flat_dimension, loop.order, loop.reference_size,
                   len(loop.actuators), len(loop.prolongation_states), config.outer_order, config.state_size)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)
