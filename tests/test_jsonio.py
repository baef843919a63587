"""flatdesign.jsonio: strict JSON in (no NaN, no duplicate keys, bounded nesting) and out."""

import math
import subprocess
import sys

import numpy as np
import pytest

from flatdesign import jsonio
from flatdesign.errors import DesignFileError, ParameterError


@pytest.mark.parametrize("text, needle", [
    ('{"a": NaN}', "literal NaN"),
    ('{"a": Infinity}', "literal Infinity"),
    ('[-Infinity]', "literal -Infinity"),
    ('{"a": 1e400}', "1e400 (beyond the range of a float)"),
    ('{"a": -1e400}', "beyond the range"),
    ('{"a": 1, "a": 2}', "'a' twice"),
    ('{"r": [{"k": 1, "k": 1}]}', "'k' twice"),
    ("[" * 33 + "]" * 33, "nested at most 32 deep"),
    ("[" * 100_000 + "]" * 100_000, "nested at most 32 deep"),  # RecursionError otherwise
    ("1" * 5001, "Exceeds the limit (4300 digits)"),
    ("{", "invalid JSON"),
    ("", "invalid JSON"),
])
def test_loads_refuses_nonstandard_or_hostile_json(text, needle):
    with pytest.raises(ParameterError) as info:
        jsonio.loads(text, "merge: p.json")
    message = str(info.value)
    assert message.startswith("merge: p.json: ") and needle in message and "\n" not in message


def test_loads_accepts_standard_json_and_takes_the_error_type():
    assert jsonio.loads('{"a": [1, 2.5, null, true], "b": {"c": "x"}}', "p") == \
        {"a": [1, 2.5, None, True], "b": {"c": "x"}}
    assert jsonio.loads("[" * 32 + "]" * 32, "p") is not None  # 32 levels are allowed
    with pytest.raises(DesignFileError):
        jsonio.loads("{", "p", DesignFileError)


def test_dumps_is_standard_json_only():
    assert jsonio.dumps(jsonio.json_ready({"x": np.float64(math.inf), "n": np.int64(3), "b": np.bool_(False)})) \
        == '{"x": null, "n": 3, "b": false}'
    with pytest.raises(ValueError):
        jsonio.dumps({"x": math.nan})  # a NaN that reaches dumps is a bug, not silently written


def test_compute_modules_do_not_import_reports():
    code = ("import sys, flatdesign.simulation.sweeps.run, flatdesign.simulation.sweeps.parts, flatdesign.commands.sweep; "
            "print(sorted(m for m in sys.modules if m.startswith('flatdesign.report')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
