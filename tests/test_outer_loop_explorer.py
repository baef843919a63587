"""The interactive design notebook's widget callback, driven headless."""

from pathlib import Path

import nbformat
from nbclient import NotebookClient

from flatdesign.report.outer_loop_explorer import OuterLoopExplorer

NOTEBOOK = Path(__file__).resolve().parent.parent / "notebooks" / "02_outer_loop_design.ipynb"


def test_slider_change_flips_the_verdict(monkeypatch):
    monkeypatch.setenv("FLATDESIGN_HEADLESS", "1")
    ex = OuterLoopExplorer(kind="pd", kp=4.0, kd=3.0)
    assert ex.certificate.criterion2 and "holds" in ex.verdict.value.split("Criterion 2")[1]
    ex.sliders["kp"].value = 0.5  # |G(0)| = 0.5 < 1
    assert not ex.certificate.criterion2
    assert "fails" in ex.verdict.value.split("Criterion 2")[1]
    ex.kind.value = "pid"
    assert ex.sliders["ki"].disabled is False


def test_kind_switch_changes_the_transfer_function(monkeypatch):
    monkeypatch.setenv("FLATDESIGN_HEADLESS", "1")
    ex = OuterLoopExplorer(kind="pd")
    assert ex.transfer_function().den[0][0].tolist() == [1.0]
    ex.kind.value = "pid"
    assert ex.transfer_function().den[0][0].tolist() == [1.0, 0.0]


def test_notebook_callback_in_a_kernel(monkeypatch):
    """Run the notebook in a kernel, then move a slider there and read the new verdict."""
    monkeypatch.setenv("FLATDESIGN_HEADLESS", "1")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell(
        "before = explorer.certificate.criterion2\n"
        "explorer.sliders['kp'].value = 0.5\n"
        "print(before, explorer.certificate.criterion2)"))
    NotebookClient(nb, timeout=120, kernel_name="python3").execute()
    text = "".join(o.get("text", "") for o in nb.cells[-1].outputs)
    assert text.split() == ["True", "False"]
