"""``reports/index.html``: one section per built-in plant and per built-in design, from the report's JSON.

The page is built from the same dictionaries ``make report`` writes to
``derivation.json`` (per plant: :func:`flatdesign.report.derivation.derivation_summary`)
and ``designs.json`` (per design: verdicts, metrics, sweep summary, figure
files), so the page and the files never disagree. Every text that comes
from a design or a plant is HTML-escaped.

Per plant: its description, actuators and their limits, saturation,
relative degrees, singular set and guard, and the verdict of every proof
and numeric check.

Per design: the verdict table (Criteria 1 and 2, exact, for ``G`` and for
the loop as it runs, sampled), the tracking metrics, the figures of
:data:`FIGURES` (certificate, trajectory and errors, actuators, sweep
summary) and the sweep's numbers.

Examples
--------
>>> html = index_html({}, {}, [], generated="now")
>>> "<h1>flatdesign design report</h1>" in html
True
"""

from __future__ import annotations

import html

from flatdesign import registry

__all__ = ["FIGURES", "FIGURE_GROUPS", "index_html", "figure_description", "design_anchor", "plant_anchor"]

#: The figures of a design section, in display order: file -> (group, description).
FIGURES = {
    "criterion2.png": ("certificate", "the certificate of Criterion 2: |(iw)^r - G(iw)| against 1 over the "
                                      "frequency, with its exact minimum"),
    "fig15_trajectory.png": ("trajectory and errors", "reference and path in the plane (the article's Fig. 15)"),
    "fig17_errors.png": ("trajectory and errors", "tracking errors per flat-output channel and |e| over time "
                                                  "(the article's Fig. 17)"),
    "error_log.png": ("trajectory and errors", "|e| on a log scale with the 0.01 m settling band and the "
                                               "settling time marked"),
    "actuators.png": ("actuators", "each actuator command against its limit, the saturated samples shaded"),
    "fig16_rates.png": ("actuators", "the plant's angle and its rate over time (the article's Fig. 16)"),
    "sweep_envelope.png": ("sweep summary", "Monte Carlo sweep: the envelope of |e| over the runs (median, "
                                            "95th percentile, max; log scale) and the region the paths cover"),
    "sweep_settling.png": ("sweep summary", "Monte Carlo sweep: histogram of the settling times, the runs "
                                            "that did not settle counted apart"),
}
FIGURE_GROUPS = ("certificate", "trajectory and errors", "actuators", "sweep summary")

_STYLE = """body{font-family:sans-serif;max-width:1200px;margin:2em auto;line-height:1.35}
table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #999;padding:3px 8px;vertical-align:top}
th{background:#eee;text-align:left}figure{display:inline-block;margin:4px;vertical-align:top}
figcaption{font-size:85%;max-width:440px}.ok{color:#060;font-weight:bold}.bad{color:#a00;font-weight:bold}
section{border-top:2px solid #ccc;margin-top:1.5em}"""


def _e(text) -> str:
    return html.escape(str(text))


def _fmt(value, spec) -> str:
    return "n/a" if value is None else format(value, spec)


def _verdict(ok: bool, yes: str = "holds", no: str = "FAILS") -> str:
    return f'<span class="ok">{yes}</span>' if ok else f'<span class="bad">{no}</span>'


def design_anchor(name: str) -> str:
    """The ``id`` of a design's section (a name may hold only letters, digits, ``_ . -``)."""
    return f"design-{name}"


def plant_anchor(name: str) -> str:
    """The ``id`` of a plant's section (plant names are identifiers)."""
    return f"plant-{name}"


def figure_description(name: str) -> str:
    """What figure file ``name`` shows (for the page and ``reports/README.md``)."""
    return FIGURES.get(name, ("", "figure"))[1]


def _overview(designs: dict) -> str:
    rows = []
    for name, info in designs.items():
        m, c, s = info["metrics"], info["certificate"], info.get("sampled_certificate") or {}
        rows.append(
            f'<tr><td>{_e(name)}</td><td><a href="#{_e(plant_anchor(info.get("plant", "")))}">'
            f'{_e(info.get("plant", ""))}</a></td><td>{"yes" if c["criterion1"] else "no"}</td>'
            f"<td>{'yes' if c['criterion2'] else 'no'} (min {_fmt(c['criterion2_min'], '.3f')})</td>"
            f"<td>{'yes' if s.get('criterion1') else 'no'} / {'yes' if s.get('criterion2') else 'no'}</td>"
            f"<td>{_fmt(m['max_error_m'], '.3f')}</td><td>{_fmt(m['settling_time_s'], '.2f')}"
            f"{'' if m['settled'] else ' (not settled)'}</td>"
            f"<td>{_fmt(m['steady_state_mean_error_m'], '.2e')}</td>"
            f"<td>{_fmt(m['max_actuator_fraction'], '.3f')}</td></tr>")
    # Numbers a plant's source publication reports (its PlantExtras.reported), beside the designs.
    for plant in registry.BUILTIN_PLANTS:
        reported = registry.get(plant).extras.reported
        if reported:
            rows.append(f"<tr><td><i>{_e(reported['source'])} (reported)</i></td><td>{_e(plant)}</td>"
                        f"<td></td><td></td><td></td><td>{_e(reported['max_error_m'])}</td>"
                        f"<td>{_e(reported['settling_time_s'])}</td>"
                        f"<td>{_e(reported['steady_state_mean_error_m'])}</td><td></td></tr>")
    return ("<table><tr><th>design</th><th>plant</th><th>criterion 1</th><th>criterion 2</th>"
            "<th>sampled criteria 1 / 2</th><th>max |e| (m)</th><th>settling (s)</th>"
            "<th>steady-state mean |e| (m)</th><th>peak actuator / limit</th></tr>" + "".join(rows) + "</table>")


def _proof_verdict(value: bool, proof: dict | None) -> str:
    """What a verified entry is: a symbolic proof (``proof`` given) or a numeric check."""
    if proof is None:
        return _verdict(value, "checked numerically", "check FAILED")
    failed = "REFUTED (a counterexample was found)" if proof.get("status") == "refuted" else "NOT proved"
    return _verdict(value, "proved symbolically", failed)


def _plant_section(name: str, summary: dict) -> str:
    params = summary.get("parameters", {})
    by_symbol = {p["symbol"]: (key, p["unit"]) for key, p in params.items()}
    limits = []
    for act in summary["actuator_inputs"]:
        limit = summary["actuator_limits"].get(act)
        if isinstance(limit, list):  # a range [low, high]
            key, unit = by_symbol.get(limit[1], ("", ""))
            text = f"{_e(limit[0])} &le; {act} &le; {_e(limit[1])}"
        else:
            key, unit = by_symbol.get(limit, ("", ""))
            text = f"|{act}| &le; {_e(limit)}"
        limits.append(text + (f" (<code>{_e(key)}</code>, {_e(unit)})" if key else ""))
    physical = ", ".join(f"<code>{_e(k)}</code> ({_e(p['unit'])})" for k, p in params.items()
                         if p["kind"] == "physical")
    rows = [
        ("state", ", ".join(summary["model"]["state"])),
        ("relative degrees (per flat-output channel)", ", ".join(map(str, summary["relative_degrees"]))),
        ("actuators and limits", None),
        ("saturation", summary["saturation"]),
        ("physical parameters", None),
        ("decoupling determinant", f"det M = {summary['decoupling_determinant']}"),
        ("singularity", summary["singularity_guard"]),
    ]
    cells = []
    for label, text in rows:
        if label == "actuators and limits":
            value = "; ".join(limits) or "none declared"
        elif label == "physical parameters":
            value = physical or "none"
        else:
            value = _e(text)
        cells.append(f"<tr><th>{_e(label)}</th><td>{value}</td></tr>")
    proofs = summary.get("proofs", {})
    items = []
    for key, value in summary["verified"].items():
        proof = proofs.get(key)
        statement = f"<br><small>{_e(proof['statement'])}</small>" if proof and proof.get("statement") else ""
        items.append(f"<li>{_e(key)}: {_proof_verdict(value, proof)}{statement}</li>")
    return (f'<section id="{_e(plant_anchor(name))}"><h3>Plant <code>{_e(name)}</code></h3>'
            f"<p>{_e(summary.get('description', ''))}</p><table>{''.join(cells)}</table>"
            f"<h4>Proofs and checks</h4><ul>{''.join(items)}</ul></section>")


def _verdict_table(info: dict) -> str:
    c, s, m = info["certificate"], info.get("sampled_certificate") or {}, info["metrics"]
    order = c.get("order", 2)
    expr = "|G(iw) + w^2|" if order == 2 else f"|(iw)^{order} - G(iw)|"
    rows = [
        (f"Criterion 1: s^{order} - G stable (exact)", _verdict(c["criterion1"]), c["criterion1_reason"]),
        (f"Criterion 2: min {expr} > 1 (exact)",
         _verdict(c["criterion2"]) + f" (min {_fmt(c['criterion2_min'], '.4g')})", c["criterion2_reason"]),
    ]
    if s:
        ts = _fmt(s.get("sample_time"), "g")
        rows += [
            (f"sampled Criterion 1 at Ts = {ts} s ({s.get('method', '')})", _verdict(s["criterion1"])
             + f" (spectral radius {_fmt(s.get('spectral_radius'), '.6g')})", s["criterion1_reason"]),
            (f"sampled Criterion 2 at Ts = {ts} s", _verdict(s["criterion2"])
             + f" (min {_fmt(s.get('criterion2_min'), '.4g')})", s["criterion2_reason"]),
        ]
    settled = m["settled"]
    rows += [
        ("settles (|e| &le; 0.01 m at the end)", _verdict(settled, "yes", "NO"),
         f"settling time {_fmt(m['settling_time_s'], '.3f')} s"),
        ("actuator limits respected", _verdict(m["actuator_limit_respected"], "yes", "NO"),
         f"peak actuator / limit {_fmt(m['max_actuator_fraction'], '.3f')}; saturated "
         f"{_fmt(None if m['saturated_fraction'] is None else 100 * m['saturated_fraction'], '.2f')} % of samples"),
    ]
    body = "".join(f"<tr><td>{label}</td><td>{verdict}</td><td><small>{_e(detail)}</small></td></tr>"
                   for label, verdict, detail in rows)
    return f"<table><tr><th>check</th><th>verdict</th><th>why</th></tr>{body}</table>"


_METRICS = (("max |e|", "m", "max_error_m", ".4f"), ("settling time (|e| <= 0.01 m)", "s", "settling_time_s", ".3f"),
            ("steady-state mean |e|", "m", "steady_state_mean_error_m", ".2e"),
            ("peak actuator / limit", "", "max_actuator_fraction", ".3f"),
            ("saturated samples", "fraction", "saturated_fraction", ".4f"), ("IAE", "m s", "iae_m_s", ".4f"))


def _limit_text(limit) -> str:
    """A metrics entry of ``actuator_limits``: ``L``, or ``[low, high]`` for a range."""
    if isinstance(limit, list):
        return f"[{limit[0]:.4g}, {limit[1]:.4g}]"
    return format(limit, ".4g")


def _metrics_table(m: dict) -> str:
    rows = "".join(f"<tr><td>{_e(label)}</td><td>{_fmt(m.get(key), spec)}</td><td>{_e(unit)}</td></tr>"
                   for label, unit, key, spec in _METRICS)
    rows += (f"<tr><td>peak actuators</td><td>{_e(', '.join(format(v, '.4g') for v in m['peak_actuators']))}"
             f"</td><td>limits {_e(', '.join(_limit_text(v) for v in m['actuator_limits']))}</td></tr>")
    return f"<table><tr><th>metric</th><th>value</th><th>unit</th></tr>{rows}</table>"


def _sweep_text(sweep: dict) -> str:
    med = sweep["metrics"]
    return (f"<p>{sweep['runs']} runs of {_fmt(sweep['duration_s'], 'g')} s (seed {sweep['seed']}; initial offsets, "
            f"plant-parameter mismatch, measurement noise and disturbance drawn per run: "
            f"<code>flatdesign.simulation.sweeps</code>): <b>{sweep['failed_to_settle']}</b> not settled, "
            f"<b>{sweep['diverged']}</b> diverged, <b>{sweep['actuator_limit_violations']}</b> actuator-limit "
            f"violations. Settling time median {_fmt(med['settling_time_s']['median'], '.3g')} s, 95th percentile "
            f"{_fmt(med['settling_time_s']['p95'], '.3g')} s; max |e| median "
            f"{_fmt(med['max_error_m']['median'], '.3g')} m, 95th percentile {_fmt(med['max_error_m']['p95'], '.3g')} m.</p>")


def _figures(name: str, files, group: str) -> str:
    out = []
    for f in files:
        if FIGURES.get(f, ("",))[0] == group:
            out.append(f'<figure><img src="figures/{_e(name)}/{_e(f)}" width="440" alt="{_e(name)}: {_e(f)}">'
                       f"<figcaption>{_e(figure_description(f))}</figcaption></figure>")
    return "".join(out)


def _design_section(name: str, info: dict) -> str:
    files = info.get("figures", [])
    sweep = info.get("sweep")
    parts = [f'<section id="{_e(design_anchor(name))}"><h3>Design <code>{_e(name)}</code></h3>',
             f"<p>{_e(info['description'])}<br>plant <a href=\"#{_e(plant_anchor(info.get('plant', '')))}\">"
             f"<code>{_e(info.get('plant', ''))}</code></a>; outer loop {_e(info.get('loop', ''))}</p>",
             "<h4>Verdicts</h4>", _verdict_table(info), "<h4>Metrics of the nominal run</h4>",
             _metrics_table(info["metrics"])]
    for group in FIGURE_GROUPS:
        figs = _figures(name, files, group)
        if group == "sweep summary" and sweep:
            parts.append(f"<h4>{_e(group.capitalize())}</h4>{_sweep_text(sweep)}{figs}")
        elif figs:
            parts.append(f"<h4>{_e(group.capitalize())}</h4>{figs}")
    parts.append("</section>")
    return "".join(parts)


def index_html(plants: dict, designs: dict, pages, generated: str) -> str:
    """The whole page: overview, one section per plant and per design, notebook links.

    Parameters
    ----------
    plants : dict
        Plant name -> :func:`~flatdesign.report.derivation.derivation_summary`.
    designs : dict
        Design name -> the entry of ``designs.json``.
    pages : sequence of Path
        The rendered notebook pages (linked by file name).
    generated : str
        When the report was made (shown at the top).
    """
    links = "".join(f'<li><a href="{_e(p.name)}">{_e(p.stem)}</a></li>' for p in pages)
    toc = ("<ul>" + "".join(f'<li><a href="#{_e(plant_anchor(n))}">plant {_e(n)}</a></li>' for n in plants)
           + "".join(f'<li><a href="#{_e(design_anchor(n))}">design {_e(n)}</a></li>' for n in designs) + "</ul>")
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>flatdesign design report</title>
<style>{_STYLE}</style></head><body>
<h1>flatdesign design report</h1><p>Generated {_e(generated)}.</p>{toc}
<h2>Designs at a glance</h2>{_overview(designs)}
<p>Criteria 1 and 2 are decided exactly for the outer loop G; the sampled criteria for the loop as it runs at its
sample time. Both are linear: the actuator limits are judged by the simulation (peak actuator / limit).</p>
<h2>Plants</h2>{''.join(_plant_section(n, s) for n, s in plants.items())}
<h2>Designs</h2>{''.join(_design_section(n, i) for n, i in designs.items())}
<h2>Notebooks</h2><ul>{links or '<li>(not rendered: --skip-notebooks)</li>'}</ul>
<p>Details: <a href="derivation.txt">derivation.txt</a>, <a href="derivation.json">derivation.json</a>,
<a href="designs.json">designs.json</a>, <a href="c_export/">c_export/</a>; what each file is:
<a href="README.md">README.md</a>.</p></body></html>"""
