"""What an export records about its design, and whether the design may be exported.

:func:`export_record` gathers, for one :class:`~flatdesign.simulation.design.Design`:

* its identity: name, description, and the SHA-256 of its design file (of
  the built-in file for a built-in name, or of :func:`canonical_design_toml`
  for a design built in Python, which has no file);
* the plant and the values of its parameters;
* ``G`` as numerator and denominator, its sample time, discretization and
  the sampled realization the step runs;
* the verdicts: Criterion 1 (the error dynamics ``s^r - G`` are stable),
  Criterion 2 (``|(iw)^r - G(iw)| > 1`` for all ``w >= 0``) with its minimum
  and the frequency of it, the sampled error dynamics' spectral radius, and
  the design's own scenario (simulated: does it settle?);
* the flatdesign and CasADi versions.

:meth:`ExportRecord.refusals` lists what stops the export: either criterion
failing, unstable sampled error dynamics, or a scenario that does not settle.
``export-c --allow-uncertified`` exports anyway, and the header then says so
in its first lines.

Examples
--------
>>> from flatdesign.simulation.design import load_design
>>> rec = export_record(load_design("default"), design_identity("default"))
>>> rec.certified, rec.identity.sha256_of
(True, 'built-in design file flatdesign/designs/default.toml')
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import stat
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from flatdesign import __version__
from flatdesign.control.polynomials import polynomial_text
from flatdesign.errors import DesignFileError, ExportError, describe
from flatdesign.jsonio import json_ready

__all__ = ["DesignIdentity", "ExportRecord", "canonical_design_toml", "design_identity", "export_record"]


# --------------------------------------------------------------------------- canonical TOML

def _toml_string(text: str) -> str:
    out = ['"']
    for ch in text:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_value(value, where: str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        value = float(value)
        if not math.isfinite(value):
            raise ExportError(f"{where}: expected a finite number, got {value!r}")
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, (tuple, list, np.ndarray)):
        return "[" + ", ".join(_toml_value(v, f"{where}[{i}]") for i, v in enumerate(value)) + "]"
    if dataclasses.is_dataclass(value):
        items = _fields(value, where)
        return "{" + ", ".join(f"{k} = {v}" for k, v in items) + "}"
    raise ExportError(f"{where}: cannot be written as TOML, got {describe(value)}")


def _fields(obj, where: str) -> list:
    """``(key, TOML value)`` of a dataclass's fields, in declaration order (``None`` left out)."""
    out = []
    for f in dataclasses.fields(obj):
        if f.name.startswith("_") or not f.init:
            continue
        value = getattr(obj, f.name)
        if value is None:
            continue
        out.append((f.name, _toml_value(value, f"{where}.{f.name}")))
    return out


def canonical_design_toml(design) -> str:
    """Every field of ``design`` as TOML, in a fixed order: the identity of a design built in Python.

    Two designs give the same text exactly when their fields are equal
    (floats are written with ``repr``, which round-trips). The tables mirror
    the design's dataclasses (``[plant]``, ``[reference]``, ``[controller]``,
    ``[initial]``, ``[disturbance]``, ``[measurement_noise]``), with the plant
    and reference types named as design files name them.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> print(canonical_design_toml(load_design("default")).splitlines()[0])
    name = "default"
    """
    from flatdesign.simulation.references import REFERENCE_TYPES
    lines = [f"name = {_toml_value(design.name, 'name')}",
             f"description = {_toml_value(design.description, 'description')}",
             f"duration = {_toml_value(design.duration, 'duration')}", "", "[plant]",
             f"model = {_toml_value(design.model.name, 'plant.model')}"]
    lines += [f"{k} = {_toml_value(v, 'plant.' + k)}" for k, v in sorted(design.plant.values.items())]
    kind = next((k for k, cls in REFERENCE_TYPES.items() if type(design.reference) is cls), None)
    if kind is None:
        raise ExportError(f"reference: a {type(design.reference).__name__} has no design-file form "
                          f"(types: {', '.join(REFERENCE_TYPES)})")
    lines += ["", "[reference]", f"type = {_toml_value(kind, 'reference.type')}"]
    lines += [f"{k} = {v}" for k, v in _fields(design.reference, "reference")]
    lines += ["", "[controller]"] + [f"{k} = {v}" for k, v in _fields(design.controller, "controller")]
    lines += ["", "[initial]"]
    lines += [f"{k} = {_toml_value(v, 'initial.' + k)}" for k, v in sorted(design.initial.values.items())]
    for table, obj in (("disturbance", design.disturbance), ("measurement_noise", design.noise)):
        lines += ["", f"[{table}]"] + [f"{k} = {v}" for k, v in _fields(obj, table)]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- identity

@dataclass(frozen=True)
class DesignIdentity:
    """Where a design came from and the SHA-256 that identifies it.

    Attributes
    ----------
    sha256 : str
        Hex SHA-256 of the design file's bytes, or of the canonical TOML.
    sha256_of : str
        What was hashed: ``"design file PATH"``, ``"built-in design file
        flatdesign/designs/NAME.toml"`` or ``"canonical TOML (built in Python)"``.
    canonical_sha256 : str or None
        SHA-256 of :func:`canonical_design_toml` (set by :func:`export_record`):
        the same for two files that differ only in comments or layout.
    """

    sha256: str
    sha256_of: str
    path: str | None = None
    canonical_sha256: str | None = None


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _file_bytes(path: Path) -> bytes:
    """The bytes of the design file ``path``: a regular file of at most
    :data:`flatdesign.files.DESIGN_FILE_MAX_BYTES` (a FIFO is never opened, a device never read)."""
    from flatdesign.files import DESIGN_FILE_MAX_BYTES, file_kind
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            raise DesignFileError(f"design: {path}: expected a regular file, got {file_kind(st.st_mode)}")
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        raise DesignFileError(f"design: {path}: no such file") from None
    except OSError as exc:
        raise DesignFileError(f"design: {path}: cannot read it ({exc.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise DesignFileError(f"design: {path}: expected a regular file, got {file_kind(st.st_mode)}")
        data = os.read(fd, DESIGN_FILE_MAX_BYTES + 1)
    except OSError as exc:
        raise DesignFileError(f"design: {path}: cannot read it ({exc.strerror})") from None
    finally:
        os.close(fd)
    if len(data) > DESIGN_FILE_MAX_BYTES:
        raise DesignFileError(f"design: {path}: expected a file of at most {DESIGN_FILE_MAX_BYTES} bytes")
    return data


def design_identity(source, design=None) -> DesignIdentity:
    """The identity of a design given by name, path, or as a :class:`Design` (``design``: the loaded one).

    For a file path the file is hashed as read; a design object without a
    file is identified by its canonical TOML.
    """
    from flatdesign.simulation.design import BUILTIN_DESIGNS, builtin_design_text
    if isinstance(source, (str, Path)):
        path = Path(source)
        if str(source) in BUILTIN_DESIGNS and not path.is_file():
            text = builtin_design_text(str(source))
            return DesignIdentity(_digest(text.encode("utf-8")),
                                  f"built-in design file flatdesign/designs/{source}.toml")
        return DesignIdentity(_digest(_file_bytes(path)), f"design file {path}", str(path))
    if design is None:
        design = source
    return DesignIdentity(_digest(canonical_design_toml(design).encode("utf-8")), "canonical TOML (built in Python)")


# --------------------------------------------------------------------------- the record

@dataclass(frozen=True, eq=False)
class ExportRecord:
    """Everything the header and the manifest state about the exported design (see the module docstring)."""

    design: object
    identity: DesignIdentity
    certificate: object
    sampled_spectral_radius: float
    sampled_stable: bool
    metrics: dict
    final_error: float
    direction: int
    feasibility: object = None

    @property
    def model(self):
        return self.design.model

    def refusals(self) -> list:
        """Why the design may not be exported without ``--allow-uncertified`` (empty: certified)."""
        cert, out = self.certificate, []
        if not cert.criterion1:
            out.append(f"Criterion 1 fails ({cert.criterion1_reason})")
        if not cert.criterion2:
            out.append(f"Criterion 2 fails ({cert.criterion2_reason})")
        if not self.sampled_stable:
            out.append(f"the sampled error dynamics are unstable at Ts = {self.design.controller.sample_time} s "
                       f"(spectral radius {self.sampled_spectral_radius:.6g} >= 1)")
        if not self.metrics["settled"]:
            out.append(f"its own scenario does not settle: |e| = {self.final_error:.3g} at the end of its "
                       f"{self.design.duration:g} s, above the {_tol():g} tolerance")
        return out

    def warnings(self) -> list:
        """What the header states first besides the refusals: an infeasible reference exported anyway."""
        f = self.feasibility
        if f is not None and not f.feasible:
            return [f"the reference is infeasible for the actuators (exported with --allow-infeasible): "
                    f"{f.notes()[0].split(': ', 1)[1]}"]
        return []

    @property
    def certified(self) -> bool:
        return not self.refusals()

    def outer_loop(self) -> dict:
        """``G`` and the sampled realization of its proper part, as numbers."""
        from flatdesign.control.controller import derivative_gains
        ctl = self.design.controller
        outer = ctl.discrete
        return {"num": list(self.certificate.num), "den": list(self.certificate.den),
                "text": f"G(s) = ({polynomial_text(self.certificate.num, None)}) / "
                        f"({polynomial_text(self.certificate.den, None)})",
                "order": int(self.design.order), "sample_time_s": float(ctl.sample_time),
                "discretization": ctl.discretization,
                "sampled": {"Ad": np.asarray(outer.Ad).tolist(), "Bd": np.asarray(outer.Bd).tolist(),
                            "Cd": np.asarray(outer.Cd).tolist(), "Dd": np.asarray(outer.Dd).tolist(),
                            "derivative_gains": list(derivative_gains(outer))}}

    def to_dict(self) -> dict:
        """The record as the manifest holds it (JSON-ready)."""
        d, cert, model = self.design, self.certificate, self.design.model
        finite = json_ready  # a non-finite number is written as null
        units = {p.key: p.unit for p in model.parameters}
        return {
            "design": {"name": d.name, "description": d.description, "sha256": self.identity.sha256,
                       "sha256_of": self.identity.sha256_of, "canonical_sha256": self.identity.canonical_sha256},
            "plant": {"model": model.name, "description": model.description,
                      "parameters": {k: {"value": v, "unit": units.get(k, "")} for k, v in d.plant.values.items()}},
            "outer_loop": self.outer_loop(),
            "certificate": {
                "certified": self.certified, "refusals": self.refusals(),
                "criterion1": {"holds": cert.criterion1, "reason": cert.criterion1_reason,
                               "error_poles": [[p.real, p.imag] for p in cert.closed_loop_poles]},
                "criterion2": {"holds": cert.criterion2, "reason": cert.criterion2_reason,
                               "minimum": finite(cert.criterion2_min), "omega_rad_s": finite(cert.criterion2_omega)},
                "sampled": {"spectral_radius": finite(self.sampled_spectral_radius), "stable": self.sampled_stable},
                "scenario": {"duration_s": d.duration, "settled": bool(self.metrics["settled"]),
                             "final_error": finite(self.final_error),
                             "max_error": finite(self.metrics["max_error_m"]),
                             "settling_time_s": finite(self.metrics["settling_time_s"]),
                             "saturated_fraction": finite(self.metrics["saturated_fraction"])},
                "note": "both criteria are linear: they say nothing about the actuator limits"},
            "feasibility": None if self.feasibility is None else self.feasibility.summary(),
            "flatdesign": __version__, "casadi": ca.__version__,
        }


def _tol() -> float:
    from flatdesign.simulation.metrics import SETTLING_TOLERANCE_M
    return SETTLING_TOLERANCE_M


def export_record(design, identity: DesignIdentity, feasibility=None) -> ExportRecord:
    """Certify ``design`` and run its own scenario: the :class:`ExportRecord` of an export.

    ``feasibility`` is the design's :class:`~flatdesign.simulation.feasibility.FeasibilityReport`
    (recorded as it is; :func:`flatdesign.export.c_export.export_c` computes it).
    """
    from flatdesign.simulation.metrics import simulation_metrics
    from flatdesign.simulation.simulator import simulate
    ctl = design.controller
    cert = ctl.certificate
    rho, stable = ctl.sampled_stability
    result = simulate(design)
    metrics = simulation_metrics(result)
    identity = dataclasses.replace(identity, canonical_sha256=_digest(canonical_design_toml(design).encode("utf-8")))
    return ExportRecord(design, identity, cert, float(rho), bool(stable), metrics,
                        float(result.error_norm[-1]), int(design.direction), feasibility)
