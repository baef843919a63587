"""The outer-loop types: a registry of frozen dataclasses, and the ``[controller]`` table of a design.

Each type of :data:`LOOP_TYPES` is one frozen dataclass whose fields are its
keys in a design file's ``[controller]`` table (a field without a default is
a required key) and whose :attr:`~LoopType.FLAGS` are its options of
``flatdesign check`` (the first selects the type). It builds its ``G`` with
``transfer_function(order)``; ``check_table`` and ``from_flags`` hold what
each front end refuses, in that front end's words. The design loader
(:class:`OuterLoopSpec`) and ``flatdesign check`` both dispatch through this
registry, so a new type is one class plus one registry entry (its keys
must be fields of :class:`OuterLoopSpec`, the ``[controller]`` table).

Examples
--------
>>> LOOP_TYPES["pid"].table_keys()
(('kp', 'ki', 'kd'), ())
>>> PD(kp=4, kd=2).transfer_function(2).num[0][0].tolist()
[-2.0, -4.0]
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property
from typing import ClassVar

from flatdesign.errors import FlatdesignError, ParameterError, ParameterTypeError, describe
from flatdesign.limits import MAX_ORDER, SAMPLE_TIME_RANGE
from flatdesign.validation import check_real, check_vector

__all__ = ["Flag", "LoopType", "PD", "PID", "TF", "Polynomial", "Chain", "Poles", "LOOP_TYPES", "CONTROLLER_TYPES",
           "OuterLoopSpec", "SAMPLE_TIME_RANGE"]

#: Sample time range: a digital controller between 100 kHz and 0.1 Hz.


@dataclass(frozen=True)
class Flag:
    """One option of ``flatdesign check`` for a loop type.

    ``nargs`` is argparse's (``None``: one value; ``0``: a switch, ``store_true``).
    """

    name: str
    nargs: object = None
    metavar: object = None
    help: str = ""

    @property
    def dest(self) -> str:
        return self.name.lstrip("-").replace("-", "_")

    def add_to(self, parser) -> None:
        """Register the option on ``parser`` (an argparse parser or group)."""
        if self.nargs == 0:
            parser.add_argument(self.name, action="store_true", help=self.help)
        else:
            parser.add_argument(self.name, nargs=self.nargs, metavar=self.metavar, help=self.help)


class LoopType:
    """Base of the loop types of :data:`LOOP_TYPES`: each subclass is a frozen dataclass of its keys.

    A subclass sets ``NAME`` (its ``[controller] type``) and ``FLAGS`` (its
    :class:`Flag` options of ``flatdesign check``, the selecting one first)
    and defines :meth:`transfer_function`, :meth:`from_flags` and, if a
    design file may say something it refuses, :meth:`check_table`.

    Examples
    --------
    >>> Poles(pole=2.0).transfer_function(3).num[0][0].tolist()
    [-6.0, -12.0, -8.0]
    """

    NAME: ClassVar[str] = ""
    FLAGS: ClassVar[tuple] = ()

    @classmethod
    def table_keys(cls) -> tuple:
        """``(required, optional)`` keys of this type in ``[controller]``: its fields, in order."""
        fields = dataclasses.fields(cls)
        required = tuple(f.name for f in fields if f.default is dataclasses.MISSING)
        return required, tuple(f.name for f in fields if f.default is not dataclasses.MISSING)

    def check_table(self, order: int) -> None:
        """Refuse, naming ``controller.<key>``, what a design file may not say for this type."""

    @classmethod
    def from_flags(cls, args, order: int, number) -> LoopType:
        """The loop given on ``flatdesign check``'s command line (``number(option, text)`` reads a number)."""
        raise NotImplementedError

    def transfer_function(self, order: int):
        """``G`` as a :class:`control.TransferFunction` for a channel of relative degree ``order``."""
        raise NotImplementedError


@dataclass(frozen=True)
class PD(LoopType):
    """``G = -(kp + kd s)``."""

    kp: object
    kd: object
    NAME: ClassVar[str] = "pd"
    FLAGS: ClassVar[tuple] = (Flag("--pd", 2, ("KP", "KD"), "PD loop G = -(KP + KD s)"),)

    @classmethod
    def from_flags(cls, args, order, number):
        return cls(*(number("--pd", v) for v in args.pd))

    def transfer_function(self, order):
        from flatdesign.control.outer_loop import make_outer_loop  # light for --help: python-control
        return make_outer_loop([-self.kd, -self.kp], [1], order=order)


@dataclass(frozen=True)
class PID(LoopType):
    """``G = -(kp + ki/s + kd s)``."""

    kp: object
    ki: object
    kd: object
    NAME: ClassVar[str] = "pid"
    FLAGS: ClassVar[tuple] = (Flag("--pid", 3, ("KP", "KI", "KD"), "PID loop G = -(KP + KI/s + KD s)"),)

    @classmethod
    def from_flags(cls, args, order, number):
        return cls(*(number("--pid", v) for v in args.pid))

    def transfer_function(self, order):
        from flatdesign.control.outer_loop import make_outer_loop  # light for --help: python-control
        return make_outer_loop([-self.kd, -self.kp, -self.ki], [1, 0], order=order)


@dataclass(frozen=True)
class TF(LoopType):
    """``G`` typed as an expression in ``s`` (:func:`flatdesign.control.tf_expression.parse_transfer_function`)."""

    expr: str
    NAME: ClassVar[str] = "tf"
    FLAGS: ClassVar[tuple] = (Flag("--tf", None, "EXPR",
                                   'expression in s, e.g. --tf="-(2 + 2*s)" (use = when EXPR starts with -)'),)

    def check_table(self, order):
        if not self.expr:
            raise ParameterError("controller.expr: expected a transfer function in s, got ''")

    @classmethod
    def from_flags(cls, args, order, number):
        return cls(args.tf)

    def transfer_function(self, order):
        from flatdesign.control.tf_expression import parse_transfer_function  # light for --help: SymPy
        return parse_transfer_function(self.expr, order=order)


@dataclass(frozen=True)
class Polynomial(LoopType):
    """``G = num/den``, coefficients highest power first."""

    num: tuple
    den: tuple
    NAME: ClassVar[str] = "polynomial"
    FLAGS: ClassVar[tuple] = (Flag("--num", "+", "C", "numerator coefficients, highest power first (with --den)"),
                              Flag("--den", "+", "C", "denominator coefficients, highest power first (with --num)"))

    def check_table(self, order):
        if not self.num or not self.den:
            raise ParameterError("controller.num/den: expected two non-empty coefficient lists")

    @classmethod
    def from_flags(cls, args, order, number):
        if args.den is None:
            raise ParameterError("--num needs --den (denominator coefficients)")
        return cls(tuple(number("--num", v) for v in args.num), tuple(number("--den", v) for v in args.den))

    def transfer_function(self, order):
        from flatdesign.control.outer_loop import make_outer_loop  # light for --help: python-control
        return make_outer_loop(list(self.num), list(self.den), order=order)


@dataclass(frozen=True)
class Chain(LoopType):
    """``G = -(k_0 + k_1 s + ... + k_{r-1} s^{r-1}) - ki/s``: one gain per error derivative."""

    gains: tuple
    ki: object = 0.0
    NAME: ClassVar[str] = "chain"
    FLAGS: ClassVar[tuple] = (Flag("--chain", "+", "K", "chain loop G = -(K0 + K1 s + ... + K{R-1} s^(R-1)) [- KI/s]: "
                                                        "R gains for --order R"),
                              Flag("--ki", None, "KI", "integral gain of --chain"))

    def check_table(self, order):
        if len(self.gains) != order:
            raise ParameterError(f"controller.gains: expected {order} gains k_0..k_{order - 1} (the plant's "
                                 f"relative degree is {order}), got {len(self.gains)}")

    @classmethod
    def from_flags(cls, args, order, number):
        if len(args.chain) != order:
            raise ParameterError(f"--chain expects R = {order} gains (K0 ... K{order - 1}) for --order {order}, "
                                 f"got {len(args.chain)}")
        gains = tuple(number("--chain", v) for v in args.chain)
        return cls(gains, number("--ki", args.ki) if args.ki is not None else 0)

    def transfer_function(self, order):
        from flatdesign.control.outer_loop import chain_loop  # light for --help: python-control
        return chain_loop(list(self.gains), ki=self.ki)


@dataclass(frozen=True)
class Poles(LoopType):
    """Every error pole at ``-pole``; ``integral`` adds an integrator and one more pole."""

    pole: object
    integral: bool = False
    NAME: ClassVar[str] = "poles"
    FLAGS: ClassVar[tuple] = (Flag("--poles", None, "LAMBDA", "chain loop with every error pole at -LAMBDA: error "
                                                              "polynomial (s + LAMBDA)^R, or (s + LAMBDA)^(R+1) "
                                                              "with --integral"),
                              Flag("--integral", 0, None, "add the integral term to --poles"))

    @classmethod
    def from_flags(cls, args, order, number):
        lam = number("--poles", args.poles)
        if not lam > 0:
            raise ParameterError(f"--poles expects LAMBDA > 0 (poles at -LAMBDA), got {args.poles!r}")
        return cls(lam, args.integral)

    def transfer_function(self, order):
        from flatdesign.control.outer_loop import pole_placement_loop  # light for --help: python-control
        return pole_placement_loop(order, self.pole, integral=self.integral)


#: The loop types by their ``[controller] type`` name (the order of messages and of ``check --help``).
#: A type's fields must be fields of :class:`OuterLoopSpec` (the table's keys).
LOOP_TYPES = {cls.NAME: cls for cls in (PD, PID, TF, Polynomial, Chain, Poles)}
#: The names of :data:`LOOP_TYPES` (as messages list them).
CONTROLLER_TYPES = tuple(LOOP_TYPES)


# --------------------------------------------------------------------------- the [controller] table

@dataclass(frozen=True)
class OuterLoopSpec:
    """Outer loop ``G`` (per channel, ``v = y_d^(r) + G[y - y_d]``) and its sampling.

    ``type`` selects the loop type of :data:`LOOP_TYPES` and so the keys used:
    ``pd`` -> ``G = -(kp + kd s)``; ``pid`` -> ``G = -(kp + ki/s + kd s)``;
    ``tf`` -> ``expr`` parsed by
    :func:`flatdesign.control.tf_expression.parse_transfer_function`;
    ``polynomial`` -> ``num``/``den`` (highest power first); ``chain`` ->
    ``gains = [k_0, ..., k_{r-1}]`` and optional ``ki``: ``G = -(k_0 + k_1 s +
    ... + k_{r-1} s^{r-1}) - ki/s``; ``poles`` -> every error pole at
    ``-pole`` (``integral = true`` adds an integrator and one more pole).
    ``order`` is the plant's relative degree ``r`` (set by the design).
    ``guard_floor`` (also read as ``u_min``) overrides the plant's singularity
    guard floor; ``direction`` (+1/-1) is the guard's sign at zero (``None``:
    the sign of the initial guarded quantity). ``max_measurement_jump`` is the
    margin of the plausibility check (m), ``speed_bound`` its flat-output
    speed bound for plants that declare none, ``integral_limit`` the bound on
    the outer-loop state's share of the command (default: derived, see
    :meth:`flatdesign.simulation.design.Design.integral_limit`).
    """

    type: str = "pd"
    kp: float = 0.0
    kd: float = 0.0
    ki: float = 0.0
    expr: str = ""
    num: tuple = ()
    den: tuple = ()
    gains: tuple = ()
    pole: float = 1.0
    integral: bool = False
    sample_time: float = 0.01
    discretization: str = "zoh"
    guard_floor: float | None = None
    direction: int | None = None
    max_measurement_jump: float | None = None
    speed_bound: float | None = None
    integral_limit: float | None = None
    order: int = 2

    def __post_init__(self):
        if self.type not in LOOP_TYPES:
            raise ParameterError(f"controller.type: expected one of {tuple(LOOP_TYPES)}, got {self.type!r}")
        for key in ("kp", "kd", "ki"):
            object.__setattr__(self, key, check_real(f"controller.{key}", getattr(self, key)))
        for key in ("num", "den", "gains"):
            object.__setattr__(self, key, check_vector(f"controller.{key}", getattr(self, key), None))
        object.__setattr__(self, "pole", check_real("controller.pole", self.pole, "1/s", positive=True,
                                                    within=(1e-6, 1e6), reason="an error pole between 1e-6 and "
                                                                               "1e6 rad/s"))
        if not isinstance(self.integral, bool):
            raise ParameterTypeError(f"controller.integral: expected true or false, got {describe(self.integral)}")
        if not isinstance(self.expr, str):
            raise ParameterTypeError(f"controller.expr: expected a string, got {describe(self.expr)}")
        object.__setattr__(self, "sample_time", check_real("controller.sample_time", self.sample_time, "s",
                                                           within=SAMPLE_TIME_RANGE[0], reason=SAMPLE_TIME_RANGE[1]))
        for key, unit in (("guard_floor", ""), ("max_measurement_jump", "m"), ("speed_bound", "m/s"),
                          ("integral_limit", "")):
            if getattr(self, key) is not None:
                object.__setattr__(self, key, check_real(f"controller.{key}", getattr(self, key), unit,
                                                         positive=True))
        if self.discretization not in ("zoh", "tustin"):
            raise ParameterError(f"controller.discretization: expected 'zoh' or 'tustin', got {self.discretization!r}")
        if self.direction not in (None, 1, -1) or isinstance(self.direction, bool):
            raise ParameterError(f"controller.direction: expected 1 or -1, got {self.direction!r}")
        if isinstance(self.order, bool) or self.order not in range(1, MAX_ORDER + 1):
            raise ParameterError(f"controller.order: expected the plant's relative degree 1..{MAX_ORDER}, got {self.order!r}")
        try:
            _ = self.transfer_function  # build once: a bad G fails here, naming the key
        except FlatdesignError as exc:
            raise ParameterError(f"controller: invalid outer loop: {exc}") from None

    @property
    def loop(self) -> LoopType:
        """The loop type's dataclass holding this table's keys of that type (e.g. :class:`PD`)."""
        cls = LOOP_TYPES[self.type]
        return cls(**{f.name: getattr(self, f.name) for f in dataclasses.fields(cls)})

    @cached_property
    def transfer_function(self):
        """``G`` as a :class:`control.TransferFunction`."""
        from flatdesign.control import outer_loop  # light for --help: python-control
        loop = self.loop
        loop.check_table(self.order)
        G = loop.transfer_function(self.order)
        outer_loop.outer_loop_polynomials(G, order=self.order)  # improper by at most order - 1
        return G

    @cached_property
    def discrete(self):
        """The :class:`~flatdesign.control.outer_loop.DiscreteOuterLoop` the controller runs."""
        from flatdesign.control import outer_loop  # light for --help: python-control
        return outer_loop.discretize(self.transfer_function, self.sample_time, self.discretization, order=self.order)

    @cached_property
    def sampled_stability(self):
        """``(spectral_radius, stable)`` of the sampled error dynamics at ``sample_time``."""
        from flatdesign.control import outer_loop  # light for --help: python-control
        return outer_loop.sampled_error_stability(self.transfer_function, self.sample_time, self.discretization,
                                                  order=self.order)

    @cached_property
    def certificate(self):
        """Criteria 1 and 2 for ``G`` at the plant's order (:func:`flatdesign.control.certification.certify`)."""
        from flatdesign.control import certification  # light for --help: python-control
        return certification.certify(self.transfer_function, order=self.order)
