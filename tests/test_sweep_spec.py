"""The spreads of a sweep come from one table: a new spread is one row, and the kernel's job struct has one source.

``flatdesign.limits.SWEEP_SPREADS`` is the only declaration of the spreads; the design file's ``[sweep]``
table, ``SweepSpec``, the flags of ``flatdesign sweep`` and both sides of the C job struct ``fd_job`` (its
declaration and its ctypes structure) are generated from it (``flatdesign/simulation/sweeps/spec.py``).
"""

import ctypes
import json
import subprocess
import sys
from pathlib import Path

from flatdesign.simulation import fast_kernel
from flatdesign.simulation.sweeps import spec

ROOT = Path(__file__).resolve().parents[1]


def _c_layout(declaration: str, names) -> tuple:
    """``(sizeof(fd_job), [(offsetof, sizeof) per field])`` as the C compiler lays out ``declaration``."""
    entries = ", ".join(f"offsetof(fd_job, {n}), sizeof(((fd_job *)0)->{n})" for n in names)
    source = (f"#include <stddef.h>\n#include <stdint.h>\n{declaration}\n"
              f"long fd_job_layout(long *out) {{\n  const long t[] = {{{entries}}};\n"
              "  for (size_t i = 0; i < sizeof t / sizeof t[0]; ++i) out[i] = t[i];\n  return (long)sizeof(fd_job);\n}\n")
    lib = ctypes.CDLL(str(fast_kernel.compile_library(source)))
    out = (ctypes.c_long * (2 * len(names)))()
    size = lib.fd_job_layout(out)
    return size, [(out[2 * i], out[2 * i + 1]) for i in range(len(names))]


def _ctypes_layout(structure, names) -> tuple:
    return ctypes.sizeof(structure), [(getattr(structure, n).offset, getattr(structure, n).size) for n in names]


def test_both_sides_of_the_job_struct_agree_field_by_field():
    names = [f[0] for f in spec.job_fields()]
    assert _c_layout(spec.job_declaration(), names) == _ctypes_layout(spec.job_structure(), names)
    assert [n for n, _ in spec.job_structure()._fields_] == names
    # the spreads the kernel reads are the table's rows that name a job field, in the table's order
    assert [n for n in names if n in spec.job_spreads(spec.SweepSpec())] == [
        row.job_field for row in spec.SPREADS.values() if row.job_field]
    # and no hand-written copy is left on either side
    batch_c = (ROOT / "flatdesign/simulation/kernel_c/batch_loop.c").read_text()
    assert "} fd_job;" not in batch_c
    assert "_fields_" not in (ROOT / "flatdesign/simulation/fast_kernel.py").read_text()
    # the kernel compiles the generated declaration
    from flatdesign.simulation.design import load_design
    source = fast_kernel.kernel_source(load_design("default").controller_config())
    assert source.count("} fd_job;") == 1 and spec.job_declaration() in source


# One more spread, added as one row of the table before anything else is imported: it must reach the
# [sweep] table (validated, written and read back), SweepSpec, the CLI's flags, both sides of the job
# struct (agreeing field by field) and the kernel, which must still compute the same records.
_SIXTH_SPREAD = r"""
import ctypes, dataclasses, json, sys
import flatdesign.limits as L
row = L.Spread("speed_offset_mps", "m/s", (0.0, 5.0), "a test's spread", 0.0, "one", "--speed-offset", "V",
               "initial speed offsets (m/s)", "speed {} m/s", job_field="speed_offset")
L.SWEEP_SPREADS = L.SWEEP_SPREADS + (row,)
HELPERS
from flatdesign.cli import build_parser, main
from flatdesign.simulation.design import SweepSpreads, design_from_dict, load_design
from flatdesign.simulation.design_file import dump_design
from flatdesign.simulation.sweeps import SweepSpec, spec, sweep
from flatdesign.jsonio import json_ready
import tomllib
seen = {}
def refusal(call):
    try:
        call()
    except Exception as exc:
        return str(exc)
    return "accepted"
design = dataclasses.replace(load_design("default"), sweep=SweepSpreads(speed_offset_mps=0.25))
text = dump_design(design)
back = design_from_dict(tomllib.loads(text), "sixth")
seen["toml"] = "speed_offset_mps = 0.25" in text
seen["read back"] = back.sweep.speed_offset_mps
seen["refused in [sweep]"] = refusal(lambda: design_from_dict(
    tomllib.loads(text.replace("speed_offset_mps = 0.25", "speed_offset_mps = 9.0")), "sixth"))
seen["spec"] = (SweepSpec().speed_offset_mps, SweepSpec.from_design(back).speed_offset_mps)
(sub,) = [a for a in build_parser()._actions if a.__class__.__name__ == "_SubParsersAction"]
flags = {a.dest: a.option_strings for a in sub.choices["sweep"]._actions}
seen["flag"] = flags.get("speed_offset_mps")
seen["job field"] = [f[0] for f in spec.job_fields()][3:8]
seen["declared"] = "  double speed_offset;" in spec.job_declaration()
seen["job spreads"] = spec.job_spreads(SweepSpec.from_design(back))
names = [f[0] for f in spec.job_fields()]
seen["layouts"] = [LAYOUT(spec.job_declaration(), names), CTYPES(spec.job_structure(), names)]
seen["kernel revision"] = fast_kernel.kernel_revision()  # in every sweep's fingerprint
result = sweep(back, runs=3, seed=5, spec=SweepSpec.from_design(back, duration=1.0), progress=False)
seen["records"] = json_ready(result.records)  # NaN as null
seen["cli exit"] = main(["sweep", "--runs", "2", "--duration", "1", "--speed-offset", "9"])
print(json.dumps(seen))
"""


def test_a_sixth_spread_is_one_row():
    import inspect
    helpers = "\n".join(inspect.getsource(f) for f in (_c_layout, _ctypes_layout))
    helpers = "from flatdesign.simulation import fast_kernel\n" + helpers  # after the table's new row
    code = _SIXTH_SPREAD.replace("HELPERS", helpers).replace("LAYOUT(", "_c_layout(").replace("CTYPES(", "_ctypes_layout(")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert out.returncode == 0, out.stderr
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    assert seen["toml"] and seen["read back"] == 0.25
    assert "sweep.speed_offset_mps: expected a number in [0, 5] m/s (a test's spread), got 9" in seen["refused in [sweep]"]
    assert seen["spec"] == [0.0, 0.25]
    assert seen["flag"] == ["--speed-offset"]
    assert seen["job field"] == ["seed", "position_offset", "heading_offset", "mismatch", "speed_offset"]
    assert seen["declared"] and seen["job spreads"]["speed_offset"] == 0.25
    c_side, ctypes_side = seen["layouts"]
    assert c_side == ctypes_side
    assert c_side[0] == ctypes.sizeof(spec.job_structure()) + 8  # one double more than without the row
    # another struct is another kernel: its records are never resumed or merged with these
    assert seen["kernel revision"] != fast_kernel.kernel_revision()
    # the kernel reads every other field where it was: the same records as without the sixth spread
    from flatdesign.jsonio import json_ready
    from flatdesign.simulation.design import load_design
    from flatdesign.simulation.sweeps import SweepSpec, sweep
    ours = sweep(load_design("default"), runs=3, seed=5, spec=SweepSpec(duration=1.0), progress=False).records
    assert seen["records"] == json.loads(json.dumps(json_ready(ours)))
    # the CLI refuses a value outside the row's range in one line naming the flag, exit 2
    assert seen["cli exit"] == 2
    err = out.stderr.strip().splitlines()
    assert len(err) == 1 and "--speed-offset: expected a number in [0, 5] m/s (a test's spread), got 9" in err[0], err


#: The sweep's modules, lowest first: each imports only those before it (the package's docstring, in this order).
_ORDER = ("spec", "sampling", "records", "engine", "parts", "run")


def test_the_sweeps_modules_import_only_downward_and_spec_alone_stays_light():
    import ast
    folder = ROOT / "flatdesign/simulation/sweeps"
    assert sorted(p.stem for p in folder.glob("*.py") if p.stem != "__init__") == sorted(_ORDER)
    prefix = "flatdesign.simulation.sweeps"
    for rank, name in enumerate(_ORDER):
        tree = ast.parse((folder / f"{name}.py").read_text())
        for node in ast.walk(tree):  # a function's own imports count too
            if isinstance(node, ast.ImportFrom) and node.module:  # a module's own name, or the module it is in
                targets = [f"{node.module}.{a.name}" if a.name in _ORDER else node.module for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            for target in targets:
                if target.startswith(prefix + "."):
                    assert _ORDER.index(target.split(".")[3]) < rank, f"sweeps/{name}.py:{node.lineno} imports {target}"
                assert target != prefix, f"sweeps/{name}.py:{node.lineno} imports the package's facade"
                if name == "spec":  # below the design's loader and the kernel, which import it
                    assert not target.startswith("flatdesign.simulation"), f"sweeps/spec.py imports {target}"
    # the facade loads a module when one of its names is first used: the spreads alone load no orchestrator
    code = ("import sys; import flatdesign.simulation.sweeps.spec, flatdesign.simulation.design; "
            "print(sorted(m.rsplit('.', 1)[1] for m in sys.modules if m.startswith('flatdesign.simulation.sweeps.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.split() == ["['spec']"], out.stdout
    from flatdesign.simulation import sweeps
    assert {name: getattr(sweeps, name).__module__.rsplit(".", 1)[1] for name in ("sweep", "SweepSpec", "merge_chunks")} \
        == {"sweep": "run", "SweepSpec": "spec", "merge_chunks": "parts"}
