"""``flatdesign sweep``: Monte Carlo robustness of a design (fast compiled kernel).

Examples
--------
``flatdesign sweep --runs 1000 --json`` (one machine);
``flatdesign sweep --runs 1000 --chunk 3/8 --output part3.json`` then
``flatdesign sweep --merge part*.json --json`` (a cluster; a scheduler may
start more chunks than runs: the extra chunks write valid, empty chunk files);
``flatdesign sweep --merge part*.json --verify 20`` (the same, after
replaying 20 runs); ``flatdesign sweep --replay 17`` (run 17 again,
accurate simulator; ``--json`` prints it as JSON, like every result).

Spreads: the design's ``[sweep]`` table sets the random spreads
(:class:`~flatdesign.simulation.sweeps.spec.SweepSpreads`), and their flags
(one per row of :data:`flatdesign.limits.SWEEP_SPREADS`: ``--position-offset``,
``--heading-offset``, ``--parameter-mismatch``, ``--noise-std``,
``--disturbance-std``, ``--duration``) override it; the output records the
spreads used (``spec``) next to the design fingerprint.

Scale: ``--scheduler tls://host:8786`` runs the sweep's batches on a Dask
cluster (an unreachable scheduler, or one that stops answering during the
sweep, is an error after ``--scheduler-timeout`` seconds); ``--tls-ca-file``,
``--tls-cert`` and ``--tls-key`` give its certificates (PEM files; default
Dask's configuration, ``distributed.comm.tls.*``); ``--verify K`` replays K
of its runs here (a worker's record is data from whoever runs the worker,
see :mod:`flatdesign.simulation.sweeps.engine`); ``--records FILE`` writes
the per-run records to FILE as the sweep goes (memory stays bounded: a
million runs fit in well under 1 GiB), so
Ctrl-C keeps the finished runs (exit status 130) and ``--resume FILE``
continues them (same design, spreads, seed, ``--runs`` and ``--chunk``;
``--runs`` defaults to the file's). Without ``--records`` the records go to
a temporary file. A progress bar with an ETA shows on a terminal.

Flag combinations: ``--merge`` takes design, seed and runs from the chunk
files, so it rejects ``--design`` (except with ``--verify``), ``--seed``,
``--runs``, ``--duration``, ``--workers``, ``--chunk``, ``--replay``, the
spreads and the scale flags; ``--verify`` needs ``--merge`` or
``--scheduler``; the ``--tls-*`` flags need a ``tls://`` scheduler; ``--replay``
rejects ``--chunk``, ``--workers`` and the scale flags and needs ``K <
--runs``; ``--records`` and ``--resume`` exclude each other;
``--scheduler-timeout`` needs ``--scheduler``, which rejects ``--workers``.
``--output`` is checked for writability before anything runs (and must not
be the records file), and written atomically; an existing ``--records``
file and the scheduler are checked before the design is loaded. An empty
value (``--chunk ""``, ``--output ""``) is an error, not "no value".

Limits (:mod:`flatdesign.limits`): ``--runs`` at most :data:`~flatdesign.limits.MAX_RUNS`
(10**7), ``--workers`` at most :data:`~flatdesign.limits.MAX_WORKERS`; a part file is a regular
file of at most :data:`~flatdesign.files.PART_FILE_MAX_BYTES` (256 MiB) of
strict JSON (:func:`flatdesign.jsonio.loads`: no NaN or Infinity, no key
twice, nesting at most 32 deep); its ``runs_total`` is at most ``MAX_RUNS``.

Trust model of ``--merge``: a part file is data from whoever wrote it. The
merge refuses parts that are malformed (strict types: booleans are booleans,
integers integers, metrics finite numbers or null where a metric can be
undefined) or inconsistent with each other (fingerprint, seed, run count,
every run exactly once). The fingerprint says which design and spec a part
*claims* to come from; it is not a signature. ``--verify K`` replays ``K``
runs in the accurate simulator and refuses, naming the part, the run and
the key, any record whose random draws differ from the seed's (a relabelled
seed or run index) or whose metrics differ from the replay's by more than
:data:`~flatdesign.simulation.sweeps.parts.VERIFY_RTOL` (1e-9 relative; a
genuine record agrees to ~1e-12). The ``K`` runs are drawn deterministically
from the sweep's seed (:func:`~flatdesign.simulation.sweeps.parts.verify_indices`),
so the check is reproducible, and an edit of runs that are not replayed is
not detected: ``--verify`` detects inconsistency, it does not authenticate.
The design to replay is ``--design``, or the built-in design the parts name.

Exit status: 0 on success, 2 on bad input (one line on stderr), 130 when
interrupted (one line naming the records file that keeps the finished runs).
"""

from __future__ import annotations

import sys

from flatdesign.errors import ParameterError
from flatdesign.limits import MAX_BATCH_FLAG, MAX_RUNS, MAX_WORKERS, SEED_MAX, SWEEP_DEFAULT_RUNS, SWEEP_DEFAULT_SEED
from flatdesign.simulation.sweeps.spec import SPREADS, add_spread_arguments, flag_of, from_flag, to_flag
from flatdesign.validation import check_int

NAME = "sweep"
PLANT_FILE = True
HELP = ("Monte Carlo sweep: random initial state, plant parameter mismatch, noise and disturbance; "
        "median and 95th percentile of the tracking metrics.")

_DEFAULTS = {"design": "default", "runs": SWEEP_DEFAULT_RUNS, "seed": SWEEP_DEFAULT_SEED}
_SPREADS = tuple(SPREADS)
_TLS = ("tls_ca_file", "tls_cert", "tls_key")
_SCALE = ("scheduler", "scheduler_timeout", "records", "resume", "batch") + _TLS
#: Largest certificate or key file ``--tls-*`` reads (a PEM chain is a few kB).
TLS_FILE_MAX_BYTES = 1 << 20


def add_arguments(parser):
    # Defaults are None so that a flag given explicitly can be told from one left out.
    parser.add_argument("--design", default=None, help="design file or built-in name (default: default)")
    parser.add_argument("--runs", type=int, default=None,
                        help=f"runs in the full sweep (default {SWEEP_DEFAULT_RUNS}, at most {MAX_RUNS:,})")
    parser.add_argument("--seed", type=int, default=None, help=f"master seed (default {SWEEP_DEFAULT_SEED})")
    parser.add_argument("--chunk", default=None, metavar="i/n",
                        help="run only slice i of n (1-based); prints/writes per-run records for --merge")
    parser.add_argument("--merge", nargs="+", default=None, metavar="FILE",
                        help="merge chunk result files (design, seed and runs come from the files)")
    parser.add_argument("--verify", type=int, default=None, metavar="K",
                        help="with --merge or --scheduler: replay K runs (chosen from the seed) in the accurate "
                             "simulator and refuse records that do not match")
    parser.add_argument("--replay", type=int, default=None, metavar="K",
                        help="re-run run K (0 <= K < runs) with the accurate simulator and print its draws and "
                             "metrics (as JSON with --json)")
    parser.add_argument("--workers", type=int, default=None, help=f"threads (default: all CPUs, at most {MAX_WORKERS})")
    parser.add_argument("--output", default=None, metavar="FILE", help="also write the JSON result to FILE")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--allow-infeasible", action="store_true",
                        help="sweep a reference whose feedforward needs more than the actuator limits, or whose "
                        "motion spans fewer than 5 samples (a note)")
    add_spread_arguments(parser.add_argument_group("spreads (default: the design's [sweep] table, else the "
                                                   "built-in ones)"))
    scale = parser.add_argument_group("scale")
    scale.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="run on a Dask cluster: its scheduler's address (e.g. tls://10.0.0.5:8786); whoever "
                            "can attach a worker to it runs code in the sweep")
    scale.add_argument("--scheduler-timeout", type=float, default=None, metavar="S",
                       help="seconds the scheduler has to answer, when connecting and at every call (default 10)")
    for flag, what in (("--tls-ca-file", "the CA certificate that signed the scheduler's and workers' certificates"),
                       ("--tls-cert", "this client's certificate (PEM; may hold the key too)"),
                       ("--tls-key", "this client's private key (PEM)")):
        scale.add_argument(flag, default=None, metavar="FILE",
                           help=f"with a tls:// --scheduler: {what} (default: Dask's configuration)")
    scale.add_argument("--records", default=None, metavar="FILE",
                       help="write the per-run records to FILE as the sweep goes (kept on Ctrl-C)")
    scale.add_argument("--resume", default=None, metavar="FILE",
                       help="continue the interrupted sweep whose records are in FILE")
    scale.add_argument("--batch", type=int, default=None, metavar="N",
                       help=f"runs per batch (a task on a cluster; default about 0.5 s of work, at most "
                            f"{MAX_BATCH_FLAG})")


def _check_output(path):
    """Fail before a long sweep, not after it, if ``--output`` cannot be written."""
    from flatdesign import files
    files.check_writable(path, "output")


_WHY = {"merge": "design, seed, runs, spreads and duration come from the chunk files; --design only with --verify",
        "replay": "a replay is one run of the accurate simulator"}


def _flag(name):
    return flag_of(name) if name in SPREADS else "--" + name.replace("_", "-")


def _reject(args, flags, context):
    given = [name for name in flags if getattr(args, name) is not None]
    if given:
        shown = (lambda v: " ".join(map(str, v)) if isinstance(v, list) else str(v))
        raise ParameterError(f"{context}: expected no {'/'.join(_flag(g) for g in given)} with --{context} "
                             f"({_WHY[context]}), got "
                             + " ".join(f"{_flag(g)} {shown(getattr(args, g))}" for g in given))


def _spec(sw, design, args):
    """The sweep's spreads: the flags over the design's ``[sweep]`` table over the defaults."""
    flags = {key: sw.check_spread(key, from_flag(key, getattr(args, key)), _name(args, key, _flag(key)))
             for key in _SPREADS if getattr(args, key) is not None}
    return sw.SweepSpec.from_design(design, **flags)


def _spread_targets(design) -> dict:
    """What each spread acts on, in the plant's own names: the flat outputs it offsets, its angles, its parameters."""
    from flatdesign.control.inner_loop import inner_loop
    from flatdesign.report.units import derivative_unit, flat_output_units
    model = design.model
    physical = [p.key for p in model.parameters if p.kind != "limit"]
    angles = [s.name for s in model.plant.angles]
    loop = inner_loop(model)
    commands = ", ".join(f"{c} ({derivative_unit(u, loop.order)})" if u else c
                         for c, u in zip(map(str, loop.derivation.command), flat_output_units(model)))
    return {"duration": f"the design's {design.duration:g}",
            "position_offset_m": ", ".join(s.name for s in model.plant.flat_output[:2]),
            "heading_offset_rad": ", ".join(angles) or "no angle state",
            "parameter_mismatch": ", ".join(physical) or "no physical parameter",
            "disturbance_std": f"the commands {commands}"}


def _spreads_text(spec, targets=None):
    if not isinstance(spec, dict):
        return None
    fmt = (lambda v: "default" if v is None else " ".join(f"{x:g}" for x in v) if isinstance(v, (list, tuple))
           else f"{v:g}")
    targets = dict(targets or {})
    unset = {"duration": targets.pop("duration", "default")}  # a spread left to the design: say what it is
    return "  spreads: " + ", ".join(row.summary.format(unset.get(key, "default") if spec.get(key) is None
                                                        else fmt(spec.get(key)))
                                     + (f" on {targets[key]}" if key in targets else "")
                                     for key, row in SPREADS.items())


def _violations_text(summary) -> str:
    """The runs outside a limit; with monitored limits, how many left each (they are checked, not saturated)."""
    monitored = summary.get("monitored_limit_violations") or {}
    if not monitored:
        return f"actuator-limit violations: {summary['actuator_limit_violations']}"
    each = ", ".join(f"{name} {count}" for name, count in monitored.items())
    return f"limit violations: {summary['limit_violations']} (runs that left a monitored limit: {each})"


def _text(summary, targets=None, energy_unit=None):
    lines = [f"sweep of {summary.get('design')}: {summary['runs']} runs, seed {summary.get('seed')}, "
             f"wall time {summary.get('wall_time_s') or 0.0:.2f} s",
             f"  failed to settle: {summary['failed_to_settle']}   diverged: {summary['diverged']}   "
             + _violations_text(summary),
             f"  {'metric':<28}{'median':>14}{'p95':>14}"]
    for name, st in summary["metrics"].items():
        fmt = (lambda v: "-" if v is None else f"{v:.6g}")
        unit = energy_unit if name == "actuator_energy" else None
        lines.append(f"  {name:<28}{fmt(st['median']):>14}{fmt(st['p95']):>14}" + (f"  {unit}" if unit else ""))
    spreads = _spreads_text(summary.get("spec"), targets)
    if spreads:
        lines.append(spreads + f" (fingerprint {summary.get('fingerprint')})")
    if summary.get("verified_runs"):
        runs = summary["verified_runs"]
        shown = ", ".join(map(str, runs[:10])) + (", ..." if len(runs) > 10 else "")
        lines.append(f"  verified: {len(runs)} runs replayed in the accurate simulator match their records "
                     f"(runs {shown}; tolerance {summary['verify_rtol']:g} relative)")
    return "\n".join(lines)


def _value_text(value):
    """A metric as text: numbers with 6 significant digits, lists comma-separated, None as n/a."""
    if isinstance(value, (list, tuple)):
        return ", ".join(_value_text(v) for v in value)
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _replay_text(payload, runs, feasibility):
    """The text of ``--replay K`` (without ``--json``): the run's draws, its metrics, feasibility, notes."""
    from flatdesign.jsonio import json_ready
    p = json_ready(payload)
    lines = [(f"replay of run {p['index']} of {runs} of the sweep of {p['design']} (seed {p['seed']}) in the "
              "accurate simulator"),
             f"  initial state: {_value_text(p['initial_state'])}",
             "  plant: " + (", ".join(f"{k} {_value_text(v)}" for k, v in p["plant"].items()) or "as designed"),
             f"  noise seed {p['noise_seed']}, disturbance seed {p['disturbance_seed']}"]
    width = max(map(len, p["metrics"]), default=0)
    lines += [f"  {name:<{width}}  {_value_text(value)}" for name, value in p["metrics"].items()]
    return "\n".join(lines + ["  " + feasibility.text()] + [f"  note: {n}" for n in p["notes"]])


def _emit(args, payload, text):
    from flatdesign import files, jsonio
    payload = jsonio.json_ready(payload)
    if args.output is not None:
        files.write_text_atomic(args.output, jsonio.dumps(payload, indent=1) + "\n", "output")
    print(jsonio.dumps(payload, indent=2) if args.json or text is None else text)


def _merge(args, sw) -> int:
    from flatdesign.simulation.design import BUILTIN_DESIGNS, load_design
    flags = ("seed", "runs", "workers", "chunk", "replay") + _SPREADS + _SCALE
    _reject(args, flags if args.verify is not None else ("design",) + flags, "merge")
    verify = 0 if args.verify is None else check_int("verify", args.verify, 1, MAX_RUNS)
    if args.output is not None:
        _check_output(args.output)
        from flatdesign import files  # the merged result must not replace a part or the design
        files.check_not_an_input("--output", args.output,
                                 [("--design", args.design), *(("--merge", part) for part in args.merge)])
    chunks = [sw.load_part(p) for p in args.merge]
    design = None
    if verify:
        name = args.design
        if name is None and isinstance(chunks[0], dict):  # else merge_chunks reports the malformed part
            recorded = chunks[0].get("design")
            if recorded not in BUILTIN_DESIGNS:
                raise ParameterError(f"verify: expected --design, the design the parts were made from (they name "
                                     f"{str(recorded)[:60]!r}, not a built-in design)")
            name = recorded
        design = load_design(name) if name is not None else None
    summary = sw.merge_chunks(chunks, names=args.merge, verify=verify, design=design)
    _emit(args, summary, _text(summary))
    return 0


def _resume_defaults(args):
    """``--resume FILE`` without ``--runs``/``--seed``/``--design``: the values the file was made with."""
    from flatdesign.simulation.design import BUILTIN_DESIGNS
    from flatdesign.simulation.sweeps.records import read_header
    head = read_header(args.resume)
    # What the file supplies is checked under the file's name, not under a flag the user never gave.
    args.from_header = {}
    for key in ("runs", "seed"):
        if getattr(args, key) is None:
            field = "runs_total" if key == "runs" else key
            setattr(args, key, head.get(field))
            args.from_header[key] = f"resume: {args.resume}: header {field}"
    if args.design is None:
        if head.get("design") not in BUILTIN_DESIGNS:
            raise ParameterError(f"resume: expected --design, the design of the records in {args.resume} (they "
                                 f"name {str(head.get('design'))[:60]!r}, not a built-in design)")
        args.design = head["design"]
    if args.chunk is None and isinstance(head.get("chunk"), list):
        args.chunk = "/".join(map(str, head["chunk"]))
    spec = head.get("spec") if isinstance(head.get("spec"), dict) else {}
    for key in _SPREADS:  # the spreads the file was made with, unless given again
        value = spec.get(key)
        if getattr(args, key) is None and value is not None:
            setattr(args, key, to_flag(key, value))
            args.from_header[key] = f"resume: {args.resume}: header spec.{key}"


def _name(args, key, flag_name):
    """How a value is named in a message: its flag, or the records header it was read from."""
    return getattr(args, "from_header", {}).get(key, flag_name)


def run(args) -> int:
    from flatdesign.simulation import sweeps as sw
    if args.merge is not None:
        return _merge(args, sw)
    if args.verify is not None and args.scheduler is None:
        raise ParameterError(f"verify: expected --merge FILE... or --scheduler ADDRESS with --verify (it checks "
                             f"records made elsewhere), got --verify {args.verify} alone")
    if args.replay is not None:
        _reject(args, ("chunk", "workers") + _SCALE, "replay")
    if args.records is not None and args.resume is not None:
        raise ParameterError(f"records: expected either --records FILE (a new sweep) or --resume FILE (an "
                             f"interrupted one), got --records {args.records} --resume {args.resume}")
    for key in ("records", "resume", "scheduler"):
        if getattr(args, key) == "":
            raise ParameterError(f"{key}: expected {'an address' if key == 'scheduler' else 'a file path'}, got an "
                                 "empty string")
    if args.resume is not None:
        _resume_defaults(args)
    design_name, runs, seed = (_DEFAULTS[k] if getattr(args, k) is None else getattr(args, k)
                               for k in ("design", "runs", "seed"))
    runs = check_int(_name(args, "runs", "runs"), runs, 1, MAX_RUNS)
    seed = check_int(_name(args, "seed", "seed"), seed, 0, SEED_MAX)
    workers = None if args.workers is None else check_int("workers", args.workers, 1, MAX_WORKERS)
    batch = None if args.batch is None else check_int("batch", args.batch, 1, MAX_BATCH_FLAG)
    chunk = sw.parse_chunk(args.chunk) if args.chunk is not None else None
    if args.replay is not None and not 0 <= args.replay < runs:
        raise ParameterError(f"replay: expected a run index in 0..{runs - 1} (the sweep has --runs {runs}), "
                             f"got {args.replay}")
    if args.scheduler is None and args.scheduler_timeout is not None:
        raise ParameterError(f"scheduler-timeout: expected --scheduler ADDRESS with --scheduler-timeout (it bounds "
                             f"the wait for that scheduler), got --scheduler-timeout {args.scheduler_timeout:g} alone")
    if args.scheduler is not None and workers is not None:
        raise ParameterError(f"workers: expected no --workers with --scheduler (the cluster's workers run the "
                             f"batches), got --workers {workers} --scheduler {args.scheduler}")
    timeout = None
    if args.scheduler_timeout is not None:
        from flatdesign.validation import check_real
        timeout = check_real("scheduler-timeout", args.scheduler_timeout, "s", within=(0.1, 3600.0),
                             reason="between 0.1 s and an hour")
    verify = None if args.verify is None else check_int("verify", args.verify, 1, runs)
    security = _security(args)
    _check_paths(args)
    client = None
    from flatdesign.simulation.sweeps import engine
    timeout = engine.SCHEDULER_TIMEOUT_S if timeout is None else timeout
    if args.scheduler is not None:  # before the design and the kernel: an unreachable scheduler fails first
        client, _ = engine.connect(args.scheduler, timeout, security)
    try:
        return _sweep(args, sw, design_name, runs, seed, workers, batch, chunk, client, timeout, verify)
    finally:
        if client is not None:
            engine.close(client, timeout)


def _security(args):
    """``distributed.security.Security`` of the ``--tls-*`` flags (None without them: Dask's configuration)."""
    given = {key: getattr(args, key) for key in _TLS if getattr(args, key) is not None}
    if not given:
        return None
    if args.scheduler is None or not args.scheduler.startswith("tls://"):
        flags = " ".join(f"{_flag(k)} {v}" for k, v in given.items())
        raise ParameterError(f"{_flag(next(iter(given)))[2:]}: expected a tls:// --scheduler with {flags}, got "
                             f"{'no --scheduler' if args.scheduler is None else '--scheduler ' + args.scheduler[:100]}")
    if "tls_ca_file" not in given or "tls_cert" not in given:  # Dask's TLS is mutual: the client shows one too
        raise ParameterError(f"tls-cert: expected --tls-ca-file and --tls-cert (and --tls-key unless the certificate "
                             f"holds it), got only {' '.join(_flag(k) for k in given)}")
    from flatdesign import files
    for key, path in given.items():
        text = files.read_text(path, _flag(key)[2:], TLS_FILE_MAX_BYTES)
        if "-----BEGIN " not in text:
            raise ParameterError(f"{_flag(key)[2:]}: {path}: expected a PEM file (-----BEGIN ...), got none of its "
                                 "markers")
    from distributed.security import Security
    return Security(tls_ca_file=given.get("tls_ca_file"), tls_client_cert=given.get("tls_cert"),
                    tls_client_key=given.get("tls_key"), require_encryption=True)


def _check_paths(args):
    """Fail before a long sweep if ``--output`` or ``--records`` cannot be written, or would overwrite records."""

    from flatdesign import files
    from flatdesign.simulation.sweeps.records import check_new_records
    if args.output is not None:
        _check_output(args.output)
    if args.records is not None:
        files.check_writable(args.records, "records")
        check_new_records(args.records)
    kept = args.records if args.records is not None else args.resume
    if args.output is not None and kept is not None:
        if files.same_file(args.output, kept):
            flag = "--records" if args.records is not None else "--resume"
            raise ParameterError(f"output: expected a file other than the records file, got --output {args.output} "
                                 f"and {flag} {kept} (the JSON result would replace the records)")
    if args.output is not None:  # nor the design file or a part being merged
        files.check_not_an_input("--output", args.output,
                                 [("--design", args.design), *(("--merge", part) for part in args.merge or ())])
    if args.replay is None:  # the kernel's library: an unusable FLATDESIGN_CACHE_DIR is one line, before the design
        from flatdesign.compile_cache import cache_dir
        cache_dir()


def _sweep(args, sw, design_name, runs, seed, workers, batch, chunk, client, timeout, verify) -> int:
    from flatdesign.errors import OutputPathError, SweepInterrupted
    from flatdesign.simulation.design import load_design
    design = load_design(design_name)
    spec = _spec(sw, design, args)
    from flatdesign.simulation.feasibility import require_feasible
    feasibility = require_feasible(design, allow=args.allow_infeasible, duration=spec.duration)
    checks = {"feasibility": feasibility.summary(), "notes": design.notes() + feasibility.notes()}
    if args.replay is not None:
        from flatdesign.simulation.metrics import simulation_metrics
        sample, result = sw.replay(design, seed, args.replay, spec)
        payload = {"design": design.name, "index": sample.index, "seed": seed,
                   "initial_state": list(sample.initial_state), "plant": dict(sample.plant),
                   "noise_seed": sample.noise_seed, "disturbance_seed": sample.disturbance_seed,
                   "metrics": simulation_metrics(result), **checks}
        _emit(args, payload, _replay_text(payload, runs, feasibility))
        return 0
    records, temporary = args.records, None
    if records is None and args.resume is None:
        # Bounded memory whatever --runs: the records go to a private temporary file, removed at the end.
        import tempfile
        temporary = tempfile.TemporaryDirectory(prefix="flatdesign-sweep-")
        records = f"{temporary.name}/records"
    try:
        try:
            result = sw.sweep(design, runs=runs, seed=seed, spec=spec, chunk=chunk, workers=workers,
                              scheduler=client, records=records, resume=args.resume, batch=batch,
                              scheduler_timeout=timeout)
        except OutputPathError as exc:  # the records could not be written (a full disk)
            if temporary is None:
                raise
            # The temporary records go with the process: no --resume to offer, but where to make room.
            raise OutputPathError(str(exc).split(";")[0] + " (the temporary records file: make room in its "
                                  "directory, set TMPDIR, or give --records FILE)") from None
        except ParameterError as exc:  # a cluster's failure names the records file: not a temporary one
            if temporary is None or "runs finished before are in" not in str(exc):
                raise
            raise ParameterError(str(exc).rsplit("; the ", 1)[0] + " (give --records FILE to keep the finished "
                                 "runs)") from None
        verified = {}
        if verify:  # the records came from the cluster's workers: replay some here
            verified = {"verified_runs": result.verify(design, verify), "verify_rtol": sw.VERIFY_RTOL}
        if chunk:
            _emit(args, {**result.to_dict(include_records=True), **verified}, None)
        else:
            summary = {**result.summary(), **checks, **verified}
            if args.records is not None or args.resume is not None:
                summary["records"] = args.records or args.resume
            from flatdesign.report.units import energy_unit
            energy = energy_unit(design.model.actuator_units())
            _emit(args, summary, "\n".join([_text(summary, _spread_targets(design), energy), "  " + feasibility.text()]
                                           + [f"  note: {n}" for n in checks["notes"]]))
        result.store.close()
    except SweepInterrupted as exc:
        text = str(exc) if temporary is None else str(exc).split(";")[0] + \
            " (give --records FILE to keep the finished runs)"
        print(f"flatdesign sweep: {text}", file=sys.stderr)
        return 130
    finally:
        if temporary is not None:
            temporary.cleanup()
    return 0
