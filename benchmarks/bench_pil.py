"""Processor in the loop: the exported step of every plant on an emulated Cortex-M4F (issue 12, item 6).

For each built-in design of every plant, each precision (float, double) and -O2 and -Os,
the export's ``pil/`` is built with arm-none-eabi-gcc and run in qemu-system-arm -M
mps2-an386 for 60 simulated seconds (:func:`flatdesign.export.pil.run_pil`), next to the
host build of the same program. Figures:

* code size of the controller (``arm-none-eabi-size``): the two objects as compiled,
  and what linking ``fd_init_state`` + ``fd_step_plant`` adds to a program, libm/libgcc
  included (the DDWMR's ``fd_step`` is the same call under its own name);
* worst-case stack of ``fd_step_plant`` (gcc's ``-fstack-usage`` frames along the call
  graph of the linked image, library frames from the disassembly), for any input and for
  angles wrapped into (-pi, pi], and the stack measured in QEMU (painted stack);
* the QEMU-vs-host difference against its bound, and the host float-vs-double
  difference that sets the float bound;
* how small an error the comparison catches (``default`` design): the wheel-radius
  constant of the ARM build only, perturbed by a relative 1e-3 ... 1e-7;
* how often newlib's and glibc's sinf/cosf/sin/cos differ (20000 arguments);
* CPU seconds of one 60 s QEMU run, against the host run of the same program.

Budget (DDWMR float build): flash <= 16 KiB, stack <= 512 B. The script prints the
figures, stores them in ``results/pil.json`` and updates its section of
``benchmarks/README.md`` (between the ``bench_pil`` markers).
"""

from __future__ import annotations

import argparse
import re
import resource
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from _harness import report  # noqa: E402

from flatdesign.export import pil  # noqa: E402
from flatdesign.export.c_export import export_c  # noqa: E402
from flatdesign.simulation.design import BUILTIN_DESIGNS, load_design  # noqa: E402

README = HERE / "README.md"
START, END = "<!-- bench_pil:start -->", "<!-- bench_pil:end -->"
BUILD = HERE / "_build" / "pil"
DESIGNS = BUILTIN_DESIGNS
#: The design whose wheel-radius constant the sensitivity runs perturb (a DDWMR).
MUTATED_DESIGN = "default"
OPTS = ("-O2", "-Os")
MUTATIONS = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7)
LIBM_C = r"""
#include <math.h>
#include <stdio.h>
int main(void)
{
    int i;
    for (i = 0; i < 20000; ++i) {
        float x = -3.5f + 7.0f * (float)i / 20000.0f;
        double xd = -3.5 + 7.0 * (double)i / 20000.0;
        printf("%.9g %.9g %.17g %.17g\n", (double)sinf(x), (double)cosf(x), sin(xd), cos(xd));
    }
    return 0;
}
"""


def cpu_children() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed(func):
    start = cpu_children()
    value = func()
    return value, cpu_children() - start


def perturbed_radius_detected(export_dir: Path, host: pil.ExampleOutput, tolerance: float,
                              relative: float, tools) -> tuple[bool, float]:
    """Rebuild the ARM program with the wheel-radius literal times (1 + relative)."""
    work = export_dir.parent / f"{export_dir.name}_mutated"
    shutil.rmtree(work, ignore_errors=True)
    shutil.copytree(export_dir, work, symlinks=True)
    radius = float(re.search(r"#define FD_WHEEL_RADIUS\s+([0-9.eE+-]+?)f?\s",
                             (work / "flatdesign_controller.h").read_text()).group(1))
    gen = work / "fd_controller_gen.c"
    text = gen.read_text()
    literal = re.compile(r"(?<![\w.])(\d+\.\d*(?:e[+-]?\d+)?)(f?)(?![\w.])")
    m = next(m for m in literal.finditer(text) if abs(float(m.group(1)) - radius) <= 1e-7 * radius)
    gen.write_text(text[:m.start()] + repr(radius * (1 + relative)) + m.group(2) + text[m.end():])
    subprocess.run([tools.make, "-s", "-C", str(work / "pil"), "arm/fd_example.elf"], check=True,
                   capture_output=True)
    cmp = pil.compare(pil.parse_output(pil.run_qemu(work, tools)), host, tolerance)
    shutil.rmtree(work, ignore_errors=True)
    return not cmp.within_tolerance, cmp.max_length_difference_m


def qemu_cpu_summary_only(export_dir: Path, tools) -> float:
    """CPU s of the QEMU run printing only the summary (no data lines through semihosting)."""
    work = export_dir.parent / f"{export_dir.name}_speed"
    shutil.rmtree(work, ignore_errors=True)
    shutil.copytree(export_dir, work, symlinks=True)
    pil.build(work, tools, print_every=0)
    cpu = round(timed(lambda: pil.run_qemu(work, tools))[1], 3)
    shutil.rmtree(work, ignore_errors=True)
    return cpu


def libm_agreement(pil_dir: Path, tools) -> dict:
    """Fraction of arguments where newlib (QEMU) and the host libm differ, and by how many ulps."""
    work = BUILD / "libm"
    work.mkdir(parents=True, exist_ok=True)
    (work / "libm.c").write_text(LIBM_C)
    arch = ["-mcpu=cortex-m4", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-mthumb"]
    subprocess.run([tools.arm_cc, *arch, "-O2", "-ffp-contract=off", "--specs=rdimon.specs", "-nostartfiles",
                    "-T", str(pil_dir / "mps2_an386.ld"), str(pil_dir / "arm" / "startup.o"),
                    str(work / "libm.c"), "-lm", "-o", str(work / "libm.elf")], check=True)
    subprocess.run([tools.host_cc, "-O2", "-ffp-contract=off", str(work / "libm.c"), "-lm", "-o",
                    str(work / "libm_host")], check=True)
    qemu = shlex_qemu(pil_dir, tools) + ["-kernel", str(work / "libm.elf")]
    arm = np.loadtxt(subprocess.run(qemu, capture_output=True, text=True, check=True,
                                    stdin=subprocess.DEVNULL).stdout.splitlines())
    host = np.loadtxt(subprocess.run([str(work / "libm_host")], capture_output=True, text=True,
                                     check=True).stdout.splitlines())
    out = {}
    for j, (name, dtype) in enumerate((("sinf", np.float32), ("cosf", np.float32),
                                       ("sin", np.float64), ("cos", np.float64))):
        a, h = arm[:, j].astype(dtype), host[:, j].astype(dtype)
        ulps = np.abs(a.astype(float) - h.astype(float)) / np.spacing(np.abs(h)).astype(float)
        out[name] = {"differ_fraction": round(float(np.mean(ulps > 0)), 4), "max_ulps": round(float(ulps.max()), 2)}
    return out


def shlex_qemu(pil_dir: Path, tools) -> list:
    """The pil/Makefile's QEMU command line."""
    text = subprocess.run([tools.make, "-s", "-C", str(pil_dir), "qemu-command"], capture_output=True,
                          text=True, check=True).stdout
    command = shlex.split(text)
    command[0] = tools.qemu
    return command


def measure(mutations: bool = True) -> dict:
    tools = pil.find_tools()
    BUILD.mkdir(parents=True, exist_ok=True)
    figures = {"tools": {"arm_cc": subprocess.run([tools.arm_cc, "--version"], capture_output=True, text=True)
                         .stdout.splitlines()[0],
                         "qemu": subprocess.run([tools.qemu, "--version"], capture_output=True, text=True)
                         .stdout.splitlines()[0]},
               "flash_budget_float_b": pil.FLASH_BUDGET_FLOAT_B, "stack_budget_float_b": pil.STACK_BUDGET_FLOAT_B,
               "designs": {}}
    for design in DESIGNS:
        per_design, hosts = {"plant": load_design(design).model.name}, {}
        for precision in ("double", "float"):   # double first: its host run sets the float bound
            out = BUILD / f"{design}_{precision}"
            shutil.rmtree(out, ignore_errors=True)
            export_c(design, out, use_float=precision == "float", allow_uncertified=True)
            for opt in OPTS:
                pil.build(out, tools, opt=opt)
                qemu_text, qemu_cpu = timed(lambda out=out: pil.run_qemu(out, tools))
                host_text, host_cpu = timed(lambda out=out: pil.run_host(out))
                double_host = hosts.get(("double", opt))
                result = pil.analyse(out, qemu_text, host_text, tools, double_host_output=double_host)
                hosts[(precision, opt)] = host_text
                cmp = result.comparison
                row = {
                    "objects_text_b": result.size.objects_text, "objects_rodata_b": result.size.objects_rodata,
                    "linked_text_b": result.size.linked_text, "linked_rodata_b": result.size.linked_rodata,
                    "linked_data_b": result.size.linked_data, "linked_flash_b": result.size.linked_flash,
                    "stack_any_input_b": result.stack.bytes,
                    "stack_chain": [f"{n} {f}" for n, f, _ in result.stack.chain],
                    "stack_wrapped_heading_b": result.stack_wrapped_heading.bytes,
                    "stack_wrapped_chain": [f"{n} {f}" for n, f, _ in result.stack_wrapped_heading.chain],
                    "stack_measured_b": result.stack_measured,
                    "max_difference_m": cmp.max_length_difference_m, "tolerance_m": cmp.tolerance_m,
                    "within_tolerance": cmp.within_tolerance, "samples": cmp.samples,
                    "max_abs_difference": cmp.max_abs_difference,
                    "qemu_cpu_s": round(qemu_cpu, 3), "host_cpu_s": round(host_cpu, 4),
                    "saturated_pil_host": [result.pil.summary["saturated"], result.host.summary["saturated"]],
                    "singular_pil_host": [result.pil.summary["singular"], result.host.summary["singular"]],
                }
                per_design[f"{precision} {opt}"] = row
                if opt == "-O2":
                    row["qemu_cpu_summary_only_s"] = qemu_cpu_summary_only(out, tools)
                    if mutations and design == MUTATED_DESIGN:
                        row["mutations"] = {}
                        for rel in MUTATIONS:
                            caught, diff = perturbed_radius_detected(out, result.host, cmp.tolerance_m, rel, tools)
                            row["mutations"][f"{rel:g}"] = {"caught": caught, "max_difference_m": diff}
            pil.build(out, tools)  # leave the -O2 build in place
        f, d = (pil.parse_output(hosts[(p, "-O2")]) for p in ("float", "double"))
        per_design["host_float_vs_double_m"] = pil.compare(f, d, np.inf).max_length_difference_m
        figures["designs"][design] = per_design
    figures["libm"] = libm_agreement(BUILD / f"{DESIGNS[0]}_float" / "pil", tools)
    return figures


def _kib(n: int) -> str:
    return f"{n} ({n / 1024:.1f} KiB)"


def update_readme(figures: dict) -> None:
    lines = [START, "## pil — processor in the loop on an emulated Cortex-M4F (issue 12, `bench_pil.py`)", ""]
    lines += [
        f"`make -C OUT pil`: {figures['tools']['arm_cc']} (`-mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard "
        "-mthumb`, newlib + librdimon semihosting, `-std=c99 -Wall -Wextra -Werror -pedantic -ffp-contract=off`), "
        f"run in {figures['tools']['qemu']} `-M mps2-an386` for 60 simulated s (every sample printed), "
        "compared with the host build (gcc, same flags minus the ARM ones) of the same program, for every "
        "built-in design of every plant. Budget of the DDWMR float build: flash <= 16 KiB, stack <= 512 B.", "",
        "Sizes in bytes: *objects* = `.text` / `.rodata` of `flatdesign_controller.o` + `fd_controller_gen.o` "
        "as compiled (CasADi's metadata functions included); *linked* = what `fd_init_state` + `fd_step_plant` "
        "add to a program (`pil/footprint.c` with and without the call, `--gc-sections`: libm and libgcc code "
        "included, unused functions dropped; the DDWMR's `fd_step` is the same call). Stack: worst case of "
        "`fd_step_plant` from the call graph of the linked image (gcc's `-fstack-usage` frames for the "
        "controller, frames read from the disassembly for libm/libgcc), for any input and with the angles in "
        "(-pi, pi] (the step reduces them itself); *measured*: the most a probe case used in QEMU (painted "
        "stack; angles within (-pi, pi] / at 1e7 rad). *Bound*: 1e-9 m in double; in float the float build's "
        "own distance from the double build (host runs), at least half a float spacing.", "",
        "| design (plant) | build | objects text / rodata | linked text / rodata / data | linked flash | "
        "stack, any input | stack, wrapped angles | measured (wrapped / 1e7 rad) | QEMU vs host (m) | bound (m) |",
        "|---|---|---|---|---|---|---|---|---|---|"]
    for design, rows in figures["designs"].items():
        for key, row in rows.items():
            if not isinstance(row, dict):
                continue
            m = row["stack_measured_b"]
            wrapped = max(v for k, v in m.items() if k != "large_heading")
            lines.append(
                f"| {design} ({rows['plant']}) | {key} | {row['objects_text_b']} / {row['objects_rodata_b']} | "
                f"{row['linked_text_b']} / {row['linked_rodata_b']} / {row['linked_data_b']} | "
                f"{_kib(row['linked_flash_b'])} | {row['stack_any_input_b']} | {row['stack_wrapped_heading_b']} | "
                f"{wrapped} / {m['large_heading']} | {row['max_difference_m']:.3g} | {row['tolerance_m']:.3g} |")
    lines.append("")
    for design, rows in figures["designs"].items():
        fl, db = rows["float -O2"], rows["double -O2"]
        ok = all(r["within_tolerance"] for k, r in rows.items() if isinstance(r, dict))
        lines.append(
            f"* `{design}` ({rows['plant']}): QEMU and host {'agree within the bound in every build' if ok else 'DISAGREE'}"
            f"; host float against host double {rows['host_float_vs_double_m']:.3g} m; saturated samples "
            f"QEMU/host {fl['saturated_pil_host'][0]:.0f}/{fl['saturated_pil_host'][1]:.0f} (float), "
            f"{db['saturated_pil_host'][0]:.0f}/{db['saturated_pil_host'][1]:.0f} (double). Deepest chain, float "
            f"-O2, wrapped angles: {' -> '.join(fl['stack_wrapped_chain'])} (bytes per frame). One 60 s run: "
            f"{fl['qemu_cpu_s']:.2f} CPU s in QEMU (float; double {db['qemu_cpu_s']:.2f} s; printing only the "
            f"summary {fl['qemu_cpu_summary_only_s']:.2f} / {db['qemu_cpu_summary_only_s']:.2f} s) against "
            f"{fl['host_cpu_s']:.3f} s on the host.")
    rows = figures["designs"].get(MUTATED_DESIGN)
    if rows:
        fl = rows["float -O2"]
        big = dict(line.rsplit(" ", 1) for line in fl["stack_chain"])
        reduction = next((n for n in pil.LARGE_ARGUMENT_REDUCTION if n in big), None)
        ok_flash = fl["linked_flash_b"] <= figures["flash_budget_float_b"]
        ok_wrapped = fl["stack_wrapped_heading_b"] <= figures["stack_budget_float_b"]
        measured = max(fl["stack_measured_b"].values())
        lines += ["",
                  f"**Budget, DDWMR float -O2 (`{MUTATED_DESIGN}`):** flash {fl['linked_flash_b']} B "
                  f"{'meets' if ok_flash else 'MISSES'} 16 KiB; stack {fl['stack_wrapped_heading_b']} B static "
                  f"{'meets' if ok_wrapped else 'MISSES'} 512 B, measured at most {measured} B for every probe case, "
                  f"a heading of 1e7 rad included (the step reduces angles to [-pi, pi) before `sinf`/`cosf`, so "
                  f"newlib's `{reduction}`, a {big.get(reduction, '?')} B frame that the static bound for any input "
                  f"({fl['stack_any_input_b']} B) still counts because it cannot know the argument's range, never "
                  "runs). The double builds are not meant for this FPU (single precision only: every double "
                  "operation is a libgcc call)."]
        if "mutations" in fl:
            parts = []
            for key in ("float -O2", "double -O2"):
                mut = rows[key]["mutations"]
                parts.append(f"{key.split()[0]}: " + ", ".join(
                    f"{rel} {'caught' if v['caught'] else 'missed'} ({v['max_difference_m']:.2g} m)"
                    for rel, v in mut.items()))
            lines += ["", f"Sensitivity (`{MUTATED_DESIGN}`): wheel-radius constant of the ARM build alone perturbed "
                      "by a relative error (max difference): " + "; ".join(parts) + "."]
    libm = figures["libm"]
    lines += ["", "QEMU and host perform the same float operations in the same order (no contraction, no excess "
              "precision); they differ only where libm does: " + ", ".join(
                  f"`{k}` on {100 * v['differ_fraction']:.1f} % of 20000 arguments in [-3.5, 3.5] (at most "
                  f"{v['max_ulps']:g} ulp)" for k, v in libm.items()) + ". Most of a QEMU run's time is the "
              "example's double-precision plant (software floating point on this single-precision FPU) and the "
              "%.17g printing, not the controller."]
    lines.append(END)
    section = "\n".join(lines) + "\n"
    text = README.read_text() if README.exists() else "# Benchmarks\n"
    if START in text and END in text:
        text = re.sub(re.escape(START) + r".*?" + re.escape(END) + r"\n?", lambda _m: section, text, flags=re.S)
    else:
        text = text.rstrip("\n") + "\n\n" + section
    README.write_text(text)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-mutations", action="store_true", help="skip the sensitivity runs")
    parser.add_argument("--no-readme", action="store_true", help="do not update benchmarks/README.md")
    args = parser.parse_args(argv)
    reason = pil.missing_tools()
    if reason:
        print(f"bench_pil: skipped: {reason}")
        return 0
    figures = measure(mutations=not args.no_mutations)
    report("pil", figures)
    if not args.no_readme:
        update_readme(figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
