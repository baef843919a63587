"""The interactive design notebook's widget callback, driven headless; its static view; in a kernel.

The same callback in a real JupyterLab, moved by the mouse: ``tests/test_jupyterlab.py``.
"""

import base64
import hashlib
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from flatdesign.report.outer_loop_explorer import OuterLoopExplorer

NOTEBOOK = Path(__file__).resolve().parent.parent / "notebooks" / "02_outer_loop_design.ipynb"
WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"
WIDGET_STATE = "application/vnd.jupyter.widget-state+json"


def _criterion2_verdict(ex):
    return ex.verdict.value.split("Criterion 2")[1]


def test_slider_change_flips_the_verdict():
    ex = OuterLoopExplorer(kind="pd", kp=4.0, kd=3.0)
    assert ex.certificate.criterion2 and "holds" in _criterion2_verdict(ex)
    before = ex.pngs
    ex.sliders["kp"].value = 0.5  # |G(0)| = 0.5 < 1
    assert not ex.certificate.criterion2
    assert "fails" in _criterion2_verdict(ex)
    # the figures follow the gains: the Criterion 2 plot is redrawn
    assert ex.pngs[0] != before[0]
    ex.kind.value = "pid"
    assert ex.sliders["ki"].disabled is False


def test_kind_switch_changes_the_transfer_function():
    ex = OuterLoopExplorer(kind="pd")
    assert ex.transfer_function().den[0][0].tolist() == [1.0]
    ex.kind.value = "pid"
    assert ex.transfer_function().den[0][0].tolist() == [1.0, 0.0]


@pytest.mark.parametrize("kp, kd, stable, criterion2", [(4.0, 3.0, True, True), (0.5, 3.0, True, False),
                                                        (4.0, 0.02, True, False)])  # last: resonance near w = 2
def test_display_bundle_carries_the_widget_and_a_static_view(kp, kd, stable, criterion2):
    ex = OuterLoopExplorer(kind="pd", kp=kp, kd=kd)
    assert (ex.certificate.criterion1, ex.certificate.criterion2) == (stable, criterion2)
    bundle = ex._repr_mimebundle_()
    assert bundle[WIDGET_VIEW]["model_id"] == ex.widget().model_id
    static = bundle["text/html"]
    assert f"kp = {kp:.4g}, kd = {kd:.4g}" in static
    assert ex.verdict.value in static
    # one embedded PNG per figure, the same bytes the live Output shows
    assert static.count("data:image/png;base64,") == len(ex.pngs) == (3 if stable else 2)
    assert base64.b64encode(ex.pngs[0]).decode() in static
    assert ("criterion 2 holds" if criterion2 else "criterion 2 fails") in bundle["text/plain"]


def test_an_unstable_loop_has_no_error_response():
    ex = OuterLoopExplorer(kind="pid", kp=1.0, ki=100.0, kd=0.1)  # s^3 + 0.1 s^2 + s + 100: unstable
    assert not ex.certificate.criterion1
    assert len(ex.pngs) == 2 and ex._repr_mimebundle_()["text/html"].count("<img") == 2


def test_notebook_in_a_kernel_without_the_headless_variable(monkeypatch):
    """Run the notebook in a kernel (nbclient, as the report does), then move a slider there.

    No FLATDESIGN_HEADLESS: the display output carries the static view, and the callback
    redraws the widget's figures (Image widgets) to the new gains.
    """
    monkeypatch.delenv("FLATDESIGN_HEADLESS", raising=False)
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell(
        "import hashlib\n"
        "before = explorer.certificate.criterion2\n"
        "explorer.sliders['kp'].value = 0.5\n"
        "print(before, explorer.certificate.criterion2, hashlib.sha256(explorer.pngs[0]).hexdigest())"))
    NotebookClient(nb, timeout=120, kernel_name="python3").execute()
    before, after, digest = "".join(o.get("text", "") for o in nb.cells[-1].outputs).split()
    assert (before, after) == ("True", "False")

    [shown] = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs
               if WIDGET_VIEW in o.get("data", {})]
    static = shown["data"]["text/html"]
    assert "Static view at PD, kp = 4, kd = 3" in static and "Criterion 2</b> &#10004; holds" in static
    assert static.count("data:image/png;base64,") == 3

    state = nb.metadata["widgets"][WIDGET_STATE]["state"]
    assert not [m for m in state.values() if m["model_name"] == "OutputModel"]  # nothing nbclient must echo
    images = [base64.b64decode(b["data"]) for m in state.values() if m["model_name"] == "ImageModel"
              for b in m.get("buffers", []) if b["path"] == ["value"]]
    assert len(images) == 3 and all(i.startswith(b"\x89PNG") for i in images)
    assert hashlib.sha256(images[0]).hexdigest() == digest  # the Criterion 2 plot at kp = 0.5


def test_a_minimum_just_above_one_never_reads_as_one():
    # Criterion 2 is strict: a pass at 1 + 2^-52 must not be shown as "min ... = 1"
    ex = OuterLoopExplorer(kind="pd", kp=1.0 + 2.0**-52, kd=2.0)
    assert ex.certificate.criterion2
    assert "= 1 + 2.22e-16 at w = 0 rad/s" in ex.verdict.value
