"""Processor in the loop: fd_step on an emulated Cortex-M4F (issue 12, item 6).

For each design and precision (float, double) and for -O2 and -Os, the export's
``pil/`` is built with arm-none-eabi-gcc and run in qemu-system-arm -M mps2-an386 for
60 simulated seconds (:func:`flatdesign.export.pil.run_pil`), next to the host build of
the same program. Figures:

* code size of the controller (``arm-none-eabi-size``): the two objects as compiled,
  and what linking ``fd_init`` + ``fd_step`` adds to a program, libm/libgcc included;
* worst-case stack of ``fd_step`` (gcc's ``-fstack-usage`` frames along the call graph
  of the linked image, library frames from the disassembly), for any input and for a
  heading wrapped into (-pi, pi], and the stack measured in QEMU (painted stack);
* the QEMU-vs-host difference against its bound, and the host float-vs-double
  difference that shows what float resolves in this loop;
* how small an error the comparison catches: the wheel-radius constant of the ARM
  build only, perturbed by a relative 1e-3 ... 1e-7;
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

README = HERE / "README.md"
START, END = "<!-- bench_pil:start -->", "<!-- bench_pil:end -->"
BUILD = HERE / "_build" / "pil"
DESIGNS = ("default",)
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
    radius = float(re.search(r"#define FD_WHEEL_RADIUS\s+([0-9.eE+-]+)",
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


def qemu_cpu_variants(export_dir: Path, tools) -> dict:
    """CPU s of the QEMU run printing only the summary, and also with 1 RK4 substep, not 10."""
    work = export_dir.parent / f"{export_dir.name}_speed"
    shutil.rmtree(work, ignore_errors=True)
    shutil.copytree(export_dir, work, symlinks=True)
    out = {}
    pil.build(work, tools, print_every=0)
    out["summary_only"] = round(timed(lambda: pil.run_qemu(work, tools))[1], 3)
    main = work / "example" / "main.c"
    main.write_text(main.read_text().replace("#define SUBSTEPS 10 ", "#define SUBSTEPS 1 "))
    pil.build(work, tools, print_every=0)
    out["summary_only_one_substep"] = round(timed(lambda: pil.run_qemu(work, tools))[1], 3)
    shutil.rmtree(work, ignore_errors=True)
    return out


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
        per_design, hosts = {}, {}
        for precision in ("float", "double"):
            out = BUILD / f"{design}_{precision}"
            shutil.rmtree(out, ignore_errors=True)
            export_c(design, out, use_float=precision == "float")
            for opt in OPTS:
                pil.build(out, tools, opt=opt)
                qemu_text, qemu_cpu = timed(lambda: pil.run_qemu(out, tools))
                host_text, host_cpu = timed(lambda: pil.run_host(out))
                result = pil.analyse(out, qemu_text, host_text, tools)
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
                    hosts[precision] = result.host
                    row["qemu_cpu_variants_s"] = qemu_cpu_variants(out, tools)
                    if mutations:
                        row["mutations"] = {}
                        for rel in MUTATIONS:
                            caught, diff = perturbed_radius_detected(out, result.host, cmp.tolerance_m, rel, tools)
                            row["mutations"][f"{rel:g}"] = {"caught": caught, "max_difference_m": diff}
            pil.build(out, tools)  # leave the -O2 build in place
        f, d = hosts["float"], hosts["double"]
        cols = f.length_columns
        per_design["host_float_vs_double_m"] = float(np.max(np.abs(f.data[:, cols] - d.data[:, cols])))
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
        f"run in {figures['tools']['qemu']} `-M mps2-an386` for 60 simulated s (6000 samples, every one printed), "
        "compared with the host build (gcc, same flags minus the ARM ones) of the same program.",
        "Budget of the DDWMR float build: flash <= 16 KiB, stack <= 512 B.", ""]
    for design, rows in figures["designs"].items():
        lines += [f"Design `{design}`. Sizes in bytes: *objects* = `.text` / `.rodata` of "
                  "`flatdesign_controller.o` + `fd_controller_gen.o` as compiled (CasADi's metadata "
                  "functions included); *linked* = what `fd_init` + `fd_step` add to a program "
                  "(`pil/footprint.c` with and without the call, `--gc-sections`: libm and libgcc code "
                  "included, unused functions dropped). Stack: worst case of `fd_step` from the call graph of "
                  "the linked image (gcc's `-fstack-usage` frames for the controller, frames read from the "
                  "disassembly for libm/libgcc), for any input and with the heading in (-pi, pi]; "
                  "*measured*: the most a probe case used in QEMU (painted stack).", "",
                  "| build | objects text / rodata | linked text / rodata / data | linked flash | stack, any input | "
                  "stack, wrapped heading | measured (wrapped / 1e7 rad) | QEMU vs host (m) | bound (m) |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for key, row in rows.items():
            if not isinstance(row, dict):
                continue
            m = row["stack_measured_b"]
            wrapped = max(v for k, v in m.items() if k != "large_heading")
            lines.append(
                f"| {key} | {row['objects_text_b']} / {row['objects_rodata_b']} | {row['linked_text_b']} / "
                f"{row['linked_rodata_b']} / {row['linked_data_b']} | {_kib(row['linked_flash_b'])} | "
                f"{row['stack_any_input_b']} | {row['stack_wrapped_heading_b']} | {wrapped} / {m['large_heading']} | "
                f"{row['max_difference_m']:.3g} | {row['tolerance_m']:.3g} |")
        fl, db = rows["float -O2"], rows["double -O2"]
        lines += ["", f"Deepest chain, float -O2, any input: {' -> '.join(fl['stack_chain'])} (bytes per frame); "
                  f"wrapped heading: {' -> '.join(fl['stack_wrapped_chain'])}.",
                  f"Double -O2, any input: {' -> '.join(db['stack_chain'])}.", ""]
        os_row = rows["float -Os"]
        big = dict(line.rsplit(" ", 1) for line in fl["stack_chain"])
        reduction = next((n for n in pil.LARGE_ARGUMENT_REDUCTION if n in big), None)
        ok_flash = fl["linked_flash_b"] <= figures["flash_budget_float_b"]
        ok_any = fl["stack_any_input_b"] <= figures["stack_budget_float_b"]
        ok_wrapped = fl["stack_wrapped_heading_b"] <= figures["stack_budget_float_b"]
        lines += [
            f"**Budget, float -O2:** flash {fl['linked_flash_b']} B {'meets' if ok_flash else 'MISSES'} 16 KiB; "
            f"stack {'meets' if ok_wrapped else 'MISSES'} 512 B with the heading wrapped into (-pi, pi] "
            f"({fl['stack_wrapped_heading_b']} B static, measured {max(v for k, v in fl['stack_measured_b'].items() if k != 'large_heading')} B), "
            f"and {'meets' if ok_any else 'MISSES'} it for any finite heading ({fl['stack_any_input_b']} B static, "
            f"measured {fl['stack_measured_b']['large_heading']} B at 1e7 rad). The excess is newlib's "
            f"`{reduction}` (Payne-Hanek argument reduction, a {big.get(reduction, '?')} B frame for its work "
            "arrays), which `sinf`/`cosf` call only for |theta| > 2^7 pi/2 = 201 rad; the float header already "
            "asks callers to wrap theta into (-pi, pi] (for accuracy). -Os gives "
            f"{os_row['stack_any_input_b']} / {os_row['stack_wrapped_heading_b']} B and {os_row['linked_flash_b']} B "
            "of flash: no help, the big frame is newlib's (prebuilt). Meeting the budget for every input needs the heading reduced before `sinf`/`cosf` in "
            "the controller itself, or `fd_step` refusing |theta| > 201 rad in float: a change to the generated "
            "step, not to the PIL. The double build is not meant for this FPU (single precision only: every "
            "double operation is a libgcc call).", ""]
        cmp_lines = []
        for key in ("float -O2", "double -O2"):
            row = rows[key]
            cmp_lines.append(f"{key.split()[0]}: max |QEMU - host| over x, y, err = {row['max_difference_m']:.3g} m "
                             f"<= {row['tolerance_m']:.3g} m ({'within' if row['within_tolerance'] else 'OUTSIDE'}); "
                             f"saturated samples QEMU/host {row['saturated_pil_host'][0]:.0f}/"
                             f"{row['saturated_pil_host'][1]:.0f}, singular {row['singular_pil_host'][0]:.0f}/"
                             f"{row['singular_pil_host'][1]:.0f}")
        lines += ["Agreement, every sample of the 60 s run: " + "; ".join(cmp_lines) + ". "
                  f"Host float against host double: {rows['host_float_vs_double_m']:.3g} m. "
                  f"Float bound: half the float spacing at the run's largest coordinate ({fl['tolerance_m']:.3g} m "
                  "here), the resolution of the pose the float controller reads; the float-vs-double "
                  "figure, which holds every rounding of the float build, is of that size too, so the loop "
                  "does not amplify roundings beyond it. QEMU and host perform the same float operations in the "
                  "same order (no contraction, no excess precision); they differ only where libm does:"]
        libm = figures["libm"]
        lines += [", ".join(f"`{k}` on {100 * v['differ_fraction']:.1f} % of 20000 arguments in "
                                   f"[-3.5, 3.5] (at most {v['max_ulps']:g} ulp)" for k, v in libm.items()) + "."]
        if "mutations" in fl:
            parts = []
            for key in ("float -O2", "double -O2"):
                mut = rows[key]["mutations"]
                parts.append(f"{key.split()[0]}: " + ", ".join(
                    f"{rel} {'caught' if v['caught'] else 'missed'} ({v['max_difference_m']:.2g} m)"
                    for rel, v in mut.items()))
            lines += ["", "Sensitivity: wheel-radius constant of the ARM build alone perturbed by a relative "
                      "error (max difference): " + "; ".join(parts) + "."]
        fv, dv = fl["qemu_cpu_variants_s"], db["qemu_cpu_variants_s"]
        lines += ["", f"Speed: one 60 s run costs {fl['qemu_cpu_s']:.2f} CPU s in QEMU (float; double "
                  f"{db['qemu_cpu_s']:.2f} s) against {fl['host_cpu_s']:.3f} s (double {db['host_cpu_s']:.3f} s) "
                  "for the host build of the same program. Printing only the summary: "
                  f"{fv['summary_only']:.2f} s (double {dv['summary_only']:.2f} s); that and 1 RK4 substep "
                  f"per sample instead of the example's 10: {fv['summary_only_one_substep']:.2f} s (double "
                  f"{dv['summary_only_one_substep']:.2f} s). So the example's double-precision plant, in "
                  "software floating point on this single-precision FPU, and the %.17g printing cost most "
                  "of the time, not the controller."]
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
