"""Fuzz benchmark of the CLI contract (issue 10): hostile inputs of each kind, every one must end with
exit status 0, 1 or 2, at most one line on stderr, no traceback, and within a time limit.

Kinds: paths (``--design``, ``--merge``, ``--output``, ``--plot``), numbers (every numeric option),
TOML design files, JSON part files (``sweep --merge``), ``--tf`` texts, and a stdout that is closed
before the first write or full (``/dev/full``). Valid inputs that only make a computation long
(a long design ``duration``, a large ``bound --intervals``, many runs) are mapped to short ones:
the benchmark measures the CLI contract, not the simulator or IPOPT. Inputs come from a
seeded generator (``random.Random(SEED)``), so a run is reproducible; ``--seed`` and ``--count``
change the sample. Arguments never hold a NUL character, which no process can receive in argv.

Speed: a CLI process spends about 2 s importing CasADi, SymPy and python-control. Each input
therefore runs in a child *forked* from one process that imported them once: a real process,
with its own file descriptors 1 and 2, exit status and interpreter-style final flush, so the
contract seen is the one a shell sees. A sample of every kind is also re-run in a fresh
``python -m flatdesign`` subprocess, and the two must agree.

Usage: ``.venv/bin/python benchmarks/bench_fuzz.py [--count N] [--seed S]``. Results:
``benchmarks/results/fuzz.json`` and the "fuzz" section of ``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _harness import report  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT_S = 120.0
SUBPROCESS_SAMPLE = 3  # inputs per kind re-run in a fresh interpreter

# --------------------------------------------------------------------------- generators

_DIGITS = ["0", "1", "7", "9", "\u0663", "\uff11", "\u0967", "\u00b2", "\u2167"]  # Arabic-Indic, fullwidth, ...
_NUMBER_ATOMS = ["0", "1", "-1", "2.5", "-2.5", ".5", "-.5", "5.", "1e-5", "-1e-05", "-2e-1", "1E+3", "1e308",
                 "1e309", "-1e400", "5e-324", "inf", "-inf", "nan", "NaN", "Infinity", "1_000", " 3", "3 ",
                 "0x10", "1,5", "", "-", "--", "+", "e5", "1e", "99999999999999999999", "1" * 5001,
                 "\u0663", "\uff11\uff12", "-\u0661", "1e-3\n", "\t1"]


def _number(rng: random.Random) -> str:
    pick = rng.random()
    if pick < 0.45:
        return rng.choice(_NUMBER_ATOMS)
    if pick < 0.75:  # random digit strings, sometimes with exotic digits
        n = rng.choice([1, 2, 5, 20, 40, 41, 300, 4301, 5001])
        text = "".join(rng.choice(_DIGITS if rng.random() < 0.2 else "0123456789") for _ in range(n))
        return rng.choice(["", "-", "+"]) + text
    mant = f"{rng.choice(['', '-'])}{rng.randint(0, 999)}{rng.choice(['', '.', '.' + str(rng.randint(0, 99))])}"
    return mant + rng.choice(["", f"e{rng.randint(-400, 400)}", f"E-{rng.randint(0, 30)}"])


def numbers_cases(rng, count, work):
    int_options = [("sweep", "--runs"), ("sweep", "--seed"), ("sweep", "--workers"), ("sweep", "--replay"),
                   ("bound", "--intervals")]
    cases = []
    for i in range(count):
        kind = i % 4
        if kind == 0:
            cmd, opt = rng.choice(int_options)
            text = _number(rng)
            if cmd == "bound" and text.isascii() and text.isdigit() and 40 < int(text) <= 2000:
                text = "40"  # a valid large grid measures IPOPT, not the CLI contract
            argv = [cmd, opt, text]
            if cmd == "sweep":  # keep the valid cases short: 1 run of 0.2 s
                argv += ["--duration", "0.2"] + (["--runs", "1"] if opt != "--runs" else [])
                if opt == "--runs":
                    argv += ["--chunk", "1/1000000"]  # an empty chunk: a valid count never simulates
            else:
                argv += ["--design", str(work / "short.toml")]
            cases.append(argv)
        elif kind == 1:
            cases.append(["sweep", "--runs", "1", "--duration", _number(rng), "--chunk", "1/1000000"])
        elif kind == 2:
            cases.append(["check", "--pd", _number(rng), _number(rng)])
        else:
            cases.append(["check", "--num", *[_number(rng) for _ in range(rng.randint(1, 4))], "--den",
                          *[_number(rng) for _ in range(rng.randint(1, 3))]])
    return cases


def _path(rng, work, writing=False) -> str:
    """A hostile path. Every path a command could write to lies inside ``work`` (or is a device that
    must be refused): the benchmark never writes outside its temporary directory."""
    special = [str(work / "fifo"), "/dev/zero", "/dev/null", "/dev/full", "/dev/urandom", str(work),
               str(work / "loop"), str(work / "to-zero"), str(work / "no" / "such" / "dir" / "f"), "",
               "-", "--", str(work / "file.toml" / "sub"), str(work / "dir.toml"),
               str(work / ("a" * 255)), str(work / ("a" * 256)), str(work / ("a" * 300) / "b"),
               str(work) + "/a" * 2100, str(work / "new\nline"), str(work / "tab\tname"),
               str(work / "\u00e9\u0663"), str(work / "bad.toml"), str(work / "bom.toml"), str(work / "short.toml")]
    if not writing:
        special += ["/", "/proc/self/mem", "/etc", "/" + "a/" * 2100]
    if rng.random() < 0.7:
        return rng.choice(special)
    parts = ["".join(rng.choice("ab.-_ \u00e9\n\x01/") for _ in range(rng.randint(0, 40)))
             for _ in range(rng.randint(1, 4))]
    return str(work / "/".join(parts))


def paths_cases(rng, count, work):
    cases = []
    for i in range(count):
        kind = i % 4
        p = _path(rng, work, writing=kind >= 2)
        if kind == 0:
            cases.append(["simulate", "--design", p])
        elif kind == 1:
            cases.append(["sweep", "--merge", p])
        elif kind == 2:
            cases.append(["sweep", "--runs", "1", "--duration", "0.2", "--chunk", "1/1000000", "--output", p])
        else:
            cases.append(["simulate", "--design", str(work / "short.toml"), "--plot", p])
    return cases


_HOSTILE_VALUES = ["1e300", "-1e300", "5e-324", "0", "-0.0", "nan", "inf", "-inf", "1" * 5001, "true", '"x"',
                   '""', "[]", "{}", "[1e300, 1e300, 1e300]", "[nan, 0, 0]", "[[1, 2], 3]", "-1",
                   '"' + "a" * 10000 + '"', "1979-05-27", "0x10", "1_000", "[" * 40 + "]" * 40,
                   "{a = {b = {c = 1}}}", '"\\u0000"']


def toml_cases(rng, count, work):
    base = (work / "short.toml").read_text()
    lines = base.splitlines()
    cases = []
    for i in range(count):
        text = list(lines)
        pick = rng.random()
        if pick < 0.55:  # replace values
            for _ in range(rng.randint(1, 3)):
                j = rng.choice([k for k, ln in enumerate(text) if "=" in ln] or [0])
                key = text[j].split("=", 1)[0]
                value = rng.choice(_HOSTILE_VALUES)
                if key.strip() == "duration" and value.lstrip("-").replace(".", "").isdigit():
                    value = "1e300"  # a long valid duration would measure the simulator, not the CLI
                text[j] = f"{key}= {value}"
            body = "\n".join(text)
        elif pick < 0.7:  # delete or duplicate lines
            j = rng.randrange(len(text))
            text = text[:j] + text[j + 1:] if rng.random() < 0.5 else text[:j] + [text[j]] + text[j:]
            body = "\n".join(text)
        elif pick < 0.8:  # structural bombs
            body = rng.choice(["x = " + "[" * 5000 + "]" * 5000, ".".join(["a"] * 100000) + " = 1",
                               "[" + ".".join(["t"] * 1000) + "]", "x = " + "{a = " * 500 + "1" + "}" * 500,
                               "\n".join(f"k{n} = {n}" for n in range(60000)), "a = 1\na = 2",
                               base + "\n" + "#" * (1 << 20)])
        elif pick < 0.9:  # encodings and truncation
            raw = base.encode()
            body = rng.choice([b"\xef\xbb\xbf" + raw, raw[: rng.randrange(len(raw))], raw.replace(b"=", b"\xff", 1),
                               b"\xfe\xff" + raw, raw.replace(b"\n", b"\r\n")])
        else:
            body = bytes(rng.randrange(256) for _ in range(rng.randint(0, 2000)))
        path = work / f"fuzz-{i}.toml"
        path.write_bytes(body if isinstance(body, bytes) else body.encode("utf-8", "surrogatepass"))
        cases.append(["simulate", "--design", str(path), "--json"])
    return cases


def _mutate_json(rng, part):
    doc = json.loads(json.dumps(part))
    recs = doc["records"]
    pick = rng.random()
    values = [None, True, False, "no", "", 0, -1, 1.5, 10**30, 2**63, 1e308, [], {}, "NaN", [1, 2]]
    if pick < 0.5 and recs:
        rec = rng.choice(recs)
        key = rng.choice(sorted(rec))
        if rng.random() < 0.8:
            rec[key] = rng.choice(values)
        else:
            del rec[key]
    elif pick < 0.8:
        key = rng.choice(sorted(doc))
        doc[key] = rng.choice(values + [10**9, 10**7 + 1])
    else:
        doc["records"] = recs * rng.choice([0, 2])
    return json.dumps(doc)


def json_cases(rng, count, work, part):
    good = json.dumps(part)
    cases = []
    for i in range(count):
        pick = rng.random()
        if pick < 0.55:
            body = _mutate_json(rng, part)
        elif pick < 0.75:  # non-standard literals and number edge cases
            lit = rng.choice(["NaN", "Infinity", "-Infinity", "1e999", "-1e999", "1" * 5001, "1.0", "true", '"1"'])
            key = rng.choice(['"iae_m_s": ', '"seed": ', '"index": ', '"runs_total": ', '"diverged": '])
            head, _, tail = good.partition(key)
            body = head + key + lit + tail[tail.index(","):] if tail else good
        elif pick < 0.9:
            body = rng.choice(["[" * 100000 + "]" * 100000, '{"a": ' * 5000 + "1" + "}" * 5000,
                               good.replace('"seed"', '"seed": 1, "seed"', 1), good[: rng.randrange(len(good))],
                               "\ufeff" + good, "", "null", "[]", '"str"', "1"])
        else:
            body = bytes(rng.randrange(256) for _ in range(rng.randint(0, 2000)))
        path = work / f"fuzz-{i}.json"
        path.write_bytes(body if isinstance(body, bytes) else body.encode("utf-8", "surrogatepass"))
        cases.append(["sweep", "--merge", str(path), "--json"])
    return cases


_TF_ATOMS = ["s", "1", "2", "2501/100", "0.5", "1e308", "1e-308", "5e-324", "(s+1)", "(s**2+3*s+2)", "1/s",
             "s**2", "s**20", "s**1000", "(s+1)**30", "9**9**9", "__import__('os')", "s.__class__",
             "lambda: 1", "[1]", "'x'", "exp(s)", "sin(s)", "s(1)", "1/(s-s)", "(1/0)", "\u0663", "x",
             "s@s", "s<<1", "not s", "s if s else 1", "2**-1", "-s", "+s", "1_0", "0x10", "1j"]


def tf_cases(rng, count, work):
    cases = []
    for _ in range(count):
        pick = rng.random()
        if pick < 0.7:
            terms = [rng.choice(_TF_ATOMS) for _ in range(rng.randint(1, 5))]
            ops = [rng.choice(["+", "-", "*", "/", "**", " ", ","]) for _ in terms[1:]]
            text = terms[0] + "".join(o + t for o, t in zip(ops, terms[1:]))
            text = rng.choice(["-(", "(", ""]) + text + (")" if text and rng.random() < 0.5 else "")
        elif pick < 0.85:
            depth = rng.choice([50, 200, 1000, 10000])
            text = "-" + "(" * depth + "s+1" + ")" * depth
        else:
            text = "".join(rng.choice("s+-*/() 0123456789.e\u00e9\n\x01_") for _ in range(rng.randint(0, 300)))
        cases.append(["check", f"--tf={text}"])
    return cases


# --------------------------------------------------------------------------- running


_STDOUT_COMMANDS = [["derive"], ["derive", "--json"], ["check", "--pd", "2", "2"], ["check", "--pd", "0.05", "1"],
                    ["check", "--json", "--tf=-(3 + 1/s + 3*s)"], ["sweep", "--runs", "2", "--duration", "0.2"],
                    ["bound", "--intervals", "10", "--json"], ["simulate", "--json"], ["derive", "--bogus"],
                    ["check", "--pd", "1", "x"]]


def stdout_cases(rng, count, work):
    """(argv, stdout target): the reader gone before the first write, or a full device."""
    cases = []
    for i in range(count):
        argv = _STDOUT_COMMANDS[i % len(_STDOUT_COMMANDS)]
        cases.append((argv, "closed" if (i // len(_STDOUT_COMMANDS)) % 2 == 0 else "/dev/full"))
    return cases


def _child(argv, out_path, err_path):
    """In the forked child: run the CLI like ``python -m flatdesign`` would, then exit."""
    if out_path == "closed":
        read, out = os.pipe()
        os.close(read)
    else:
        out = os.open(out_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    err = os.open(err_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.dup2(out, 1)
    os.dup2(err, 2)
    os.chdir(os.path.dirname(err_path))  # relative paths ("-", "--") land in the temporary directory
    code = 1
    try:
        from flatdesign.cli import main
        code = main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except BaseException:  # what the interpreter would print
        import traceback
        traceback.print_exc()
        code = 1
    for stream in (sys.stdout, sys.stderr):  # the interpreter's final flush
        try:
            stream.flush()
        except Exception as exc:  # noqa: BLE001 - reproduce "Exception ignored" output
            os.write(2, f"Exception ignored in: {stream!r}\n{type(exc).__name__}: {exc}\n".encode())
            code = 120
    os._exit(code if isinstance(code, int) else 1)


def run_forked(argv, scratch):
    stdout = None
    if isinstance(argv, tuple):
        argv, stdout = argv
    out_path, err_path = stdout or scratch / "out", scratch / "err"
    start = time.perf_counter()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - child
        try:
            _child(argv, str(out_path), str(err_path))
        finally:
            os._exit(1)
    deadline = start + TIMEOUT_S
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.perf_counter() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return {"code": "timeout", "err": "", "seconds": TIMEOUT_S}
        time.sleep(0.005)
    code = os.waitstatus_to_exitcode(status)
    err = err_path.read_bytes().decode("utf-8", "replace")
    return {"code": code, "err": err, "seconds": time.perf_counter() - start}


def run_subprocess(argv, cwd):
    stdout = None
    if isinstance(argv, tuple):
        argv, stdout = argv
    start = time.perf_counter()
    read = write = None
    try:
        if stdout == "closed":
            read, write = os.pipe()
            os.close(read)
            target = write
        elif stdout:
            target = open(stdout, "w")
        else:
            target = subprocess.DEVNULL
        proc = subprocess.run([sys.executable, "-m", "flatdesign", *argv], stdin=subprocess.DEVNULL,
                              stdout=target, stderr=subprocess.PIPE, timeout=TIMEOUT_S, cwd=cwd)
    except subprocess.TimeoutExpired:
        return {"code": "timeout", "err": "", "seconds": TIMEOUT_S}
    finally:
        if write is not None:
            os.close(write)
        elif stdout and stdout != "closed":
            target.close()
    return {"code": proc.returncode, "err": proc.stderr.decode("utf-8", "replace"),
            "seconds": time.perf_counter() - start}


def _ok(result) -> bool:
    lines = result["err"].splitlines()
    return result["code"] in (0, 1, 2) and len(lines) <= 1 and "Traceback" not in result["err"]


def _workdir(tmp: Path) -> Path:
    src = (ROOT / "flatdesign" / "designs" / "default.toml").read_text()
    (tmp / "short.toml").write_text(src.replace("duration = 300.0", "duration = 2.0"))
    (tmp / "bom.toml").write_bytes(b"\xef\xbb\xbf" + (tmp / "short.toml").read_bytes())
    (tmp / "bad.toml").write_text("robot = [")
    (tmp / "file.toml").write_text("")
    (tmp / "dir.toml").mkdir()
    os.mkfifo(tmp / "fifo")
    (tmp / "loop").symlink_to(tmp / "loop")
    (tmp / "to-zero").symlink_to("/dev/zero")
    return tmp


def _genuine_part(work: Path) -> dict:
    try:
        from flatdesign.jsonio import json_ready
    except ImportError:  # flatdesign before issue 10, to measure the "before" column
        from flatdesign.report.tables import json_ready
    from flatdesign.simulation import sweeps as mc
    from flatdesign.simulation.design import load_design
    res = mc.sweep(load_design(str(work / "short.toml")), runs=3, seed=0, chunk=(1, 1), progress=False)
    return json_ready(res.to_dict())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=120, help="inputs per kind (default 120)")
    parser.add_argument("--seed", type=int, default=20250)
    opts = parser.parse_args(argv)
    rng = random.Random(opts.seed)
    with tempfile.TemporaryDirectory(prefix="flatdesign-fuzz-") as tmp:
        work = _workdir(Path(tmp))
        os.environ.setdefault("FLATDESIGN_HEADLESS", "1")
        # Import everything once so that each forked child starts warm.
        import flatdesign.cli  # noqa: F401
        import flatdesign.simulation.simulator  # noqa: F401
        import flatdesign.simulation.sweeps.parts  # noqa: F401
        import flatdesign.simulation.sweeps.run  # noqa: F401
        part = _genuine_part(work)
        kinds = {"paths": paths_cases(rng, opts.count, work),
                 "numbers": numbers_cases(rng, opts.count, work),
                 "toml_files": toml_cases(rng, opts.count, work),
                 "json_part_files": json_cases(rng, opts.count, work, part),
                 "tf_texts": tf_cases(rng, opts.count, work),
                 "closed_or_full_stdout": stdout_cases(rng, max(20, opts.count // 5), work)}
        scratch = work / "scratch"
        scratch.mkdir()
        figures, failures = {}, {}
        cpu0 = os.times()
        for kind, cases in kinds.items():
            results = [run_forked(c, scratch) for c in cases]
            sample = rng.sample(range(len(cases)), min(SUBPROCESS_SAMPLE, len(cases)))
            agree = 0
            for k in sample:
                fresh = run_subprocess(cases[k], scratch)
                agree += fresh["code"] == results[k]["code"] and len(fresh["err"].splitlines()) == \
                    len(results[k]["err"].splitlines())
            codes = Counter(str(r["code"]) for r in results)
            bad = [(c, r) for c, r in zip(cases, results) if not _ok(r)]
            figures[kind] = {"tried": len(cases), "ok": len(cases) - len(bad),
                             "exit_codes": dict(sorted(codes.items())),
                             "max_stderr_lines": max(len(r["err"].splitlines()) for r in results),
                             "slowest_s": round(max(r["seconds"] for r in results), 2),
                             "subprocess_agree": f"{agree}/{len(sample)}"}
            failures[kind] = [{"argv": [a[:200] for a in (c[0] if isinstance(c, tuple) else c)],
                               "code": r["code"], "stderr": r["err"][-600:]} for c, r in bad[:5]]
        cpu1 = os.times()
        figures["total"] = {"tried": sum(v["tried"] for v in figures.values()),
                            "ok": sum(v["ok"] for v in figures.values()),
                            "cpu_s_children": round(cpu1.children_user + cpu1.children_system
                                                    - cpu0.children_user - cpu0.children_system, 1),
                            "seed": opts.seed}
    report("fuzz", figures)
    if any(failures.values()):
        print(json.dumps(failures, indent=1, ensure_ascii=True))
    return 0 if figures["total"]["ok"] == figures["total"]["tried"] else 1


if __name__ == "__main__":
    sys.exit(main())
