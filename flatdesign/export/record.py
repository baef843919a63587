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
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from flatdesign import __version__
from flatdesign.control.controller import derivative_gains
from flatdesign.control.polynomials import polynomial_text
from flatdesign.jsonio import json_ready
from flatdesign.simulation.design_file import DesignSource, dump_design, read_design_source
from flatdesign.simulation.metrics import SETTLING_TOLERANCE_M, simulation_metrics
from flatdesign.simulation.simulator import simulate
from flatdesign.symbolic.derivation import derive_model
from flatdesign.symbolic.proofs import unproved_text, verified

__all__ = ["DesignIdentity", "ExportRecord", "canonical_design_toml", "design_identity", "export_record"]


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


def canonical_design_toml(design) -> str:
    """The canonical text of ``design``: :func:`flatdesign.simulation.design_file.dump_design`.

    Two designs give the same text exactly when they are equal, and the text
    loads back to an equal design.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> print(canonical_design_toml(load_design("default")).splitlines()[0])
    name = "default"
    """
    return dump_design(design)


def design_identity(source, design=None) -> DesignIdentity:
    """The identity of a design given by name, path, :class:`~flatdesign.simulation.design_file.DesignSource`,
    or as a :class:`Design` (``design``: the loaded one).

    A file is identified by the bytes read (:func:`~flatdesign.simulation.design_file.read_design_source`;
    pass the source the design was parsed from, so the hash is of exactly those
    bytes); a design object without a file by its canonical TOML.
    """
    if isinstance(source, (str, Path)):
        source = read_design_source(source)
    if isinstance(source, DesignSource):
        return DesignIdentity(_digest(source.data), source.described_as, source.path)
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
    proofs: dict = dataclasses.field(default_factory=dict)  # name -> Proof of the plant's derivation

    @property
    def model(self):
        return self.design.model

    def refusals(self) -> list:
        """Everything that stops the export (empty: certified): :meth:`loop_refusals` and :meth:`proof_refusals`."""
        return self.loop_refusals() + self.proof_refusals()

    def proof_refusals(self) -> list:
        """The plant's proofs that do not hold, each with its identity (exported only with ``--allow-unproved``)."""
        return [f"the plant's proof {line}" for line in unproved_text(self.proofs)]

    def loop_refusals(self) -> list:
        """Why the design may not be exported without ``--allow-uncertified``."""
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
            "proofs": {name: {"status": p.status, "statement": p.statement,
                              "failing_identity": p.counterexample or p.unproved} for name, p in self.proofs.items()},
            "feasibility": None if self.feasibility is None else self.feasibility.summary(),
            "flatdesign": __version__, "casadi": ca.__version__,
        }


def _tol() -> float:
    return SETTLING_TOLERANCE_M


def export_record(design, identity: DesignIdentity, feasibility=None) -> ExportRecord:
    """Certify ``design`` and run its own scenario: the :class:`ExportRecord` of an export.

    ``feasibility`` is the design's :class:`~flatdesign.simulation.feasibility.FeasibilityReport`
    (recorded as it is; :func:`flatdesign.export.c_export.export_c` computes it).
    """
    ctl = design.controller
    cert = ctl.certificate
    rho, stable = ctl.sampled_stability
    result = simulate(design)
    metrics = simulation_metrics(result)
    identity = dataclasses.replace(identity, canonical_sha256=_digest(canonical_design_toml(design).encode("utf-8")))
    return ExportRecord(design, identity, cert, float(rho), bool(stable), metrics,
                        float(result.error_norm[-1]), int(design.direction), feasibility,
                        verified(derive_model(design.model)))
