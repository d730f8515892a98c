"""``documentation/index.html`` of a unit, generated from its modelDescription.

What the unit computes (the equations of Wang & Kiss 2019 by number), a table of its variables
(value reference, causality, variability, type, unit, start, min, max, description, and for an
output the variables it depends on) and where it comes from. Plain functions over the parsed
modelDescription of FMI 2.0 (``ScalarVariable``) or FMI 3.0 (``Float64``, ``Int32``, ...); every
text is passed through ``html.escape``.

Examples
--------
>>> import xml.etree.ElementTree as ET
>>> md = ET.fromstring('<fmiModelDescription fmiVersion="2.0" modelName="CranePlant" version="0.1.0">'
...                    '<ModelVariables/></fmiModelDescription>')
>>> "eq 23" in index_html(md)
True
"""

from __future__ import annotations

import html
import xml.etree.ElementTree as ET

PAPER = (
    "J. Wang, B. Kiss, <i>Pre-filter design for exact linearisation-based tracking control of "
    "variable-load machines</i>, 2019"
)

# what each unit computes, by the paper's equation numbers (docs/design.md and the modules' docstrings)
EQUATIONS = {
    "ScaraPlant": [
        "The four-joint SCARA arm (RRTR) of section 3.2: H(q) q&#776;&#776; + C(q, q&#775;) q&#775; + "
        "B(q&#775;) + G(q) = &tau; (eq 13) with the inertia matrix of eq 15 (D24 and D44, missing from the "
        "print, added from the end disc's kinetic energy), the Coriolis terms of eq 16 from the Christoffel "
        "symbols of H, viscous friction B (eq 17) and gravity on the vertical slide G3 = -(m3 + m4) g "
        "(eq 18); parameters of Table 1 (m4 and the frictions uncertain).",
        "Integrated with classical RK4 in equal substeps of at most max_substep inside each communication "
        "step, &tau; held; no feedthrough.",
    ],
    "ScaraFeedback": [
        "Computed-torque exact linearisation at the nominal parameters p0: &tau; = H0(q) v + C0(q, q&#775;) "
        "q&#775; + B0(q&#775;) + G0 (eqs 13-18 at p0) with the tracking law of eq 5, v = y<sub>r</sub>'' + "
        "&lambda;1 (y<sub>r</sub>' - q&#775;) + &lambda;2 (y<sub>r</sub> - q), so that at p = p0 each joint "
        "error obeys eq 6 and the loop from the reference to q is G0 of eq 7.",
        "Static and feedthrough: &tau; is computed from the current inputs when it is read. With "
        "feedforward false the reference derivatives count as 0 (the error wiring of eqs 8-11).",
    ],
    "CranePlant": [
        "The 2-D overhead crane: the equations of motion of eq 23 from the Lagrangian (the printed "
        "R&#775; &theta;&#775; sin &theta; term of the third row removed), load position "
        "x<sub>m</sub> = R + &rho; + L sin &theta;, z<sub>m</sub> = L cos &theta; (the flat output, eq 24); "
        "parameters of Table 2 (m and M uncertain). A slack rope (tension T<sub>L</sub> &le; 0), L &le; 0 "
        "or |&theta;| &ge; &pi;/2 is an error.",
        "Integrated with classical RK4 in equal substeps of at most max_substep, F and T held.",
    ],
    "CraneFeedback": [
        "Dynamic flatness-based exact linearisation of the crane at the nominal parameters (eqs 24-33, "
        "blocks A, B, C of Fig. 7): flat output y = (x<sub>m</sub>, z<sub>m</sub>) (eq 24), its derivatives "
        "from the state and &zeta; (eq 33), the tracking law v = y<sub>r</sub><sup>(4)</sup> + "
        "&Sigma; &lambda;<sub>i</sub> e<sup>(i)</sup> (eq 32) for the error dynamics of eq 31; block A solves "
        "eq 27 (eq 28) for &zeta;2' and &theta;&#776;, block B eq 29 for the cart and rope accelerations "
        "(eq 30 as printed is inconsistent with eq 29), block C the first two rows of eq 23 for F and T.",
        "State &zeta;1 = rope tension T<sub>L</sub> (eq 26), &zeta;2 its rate, integrated with RK4 substeps; "
        "F and T are feedthrough.",
    ],
    "Reference": [
        "The reference y<sub>r</sub> and its time derivatives, by kind: 0 a step at t_step (section 3.2); "
        "1 that step through the reference model M(s) = &omega;<sub>m</sub>&sup2; / (s&sup2; + 2 &xi;<sub>m</sub> "
        "&omega;<sub>m</sub> s + &omega;<sub>m</sub>&sup2;) (eq 20), exact through M's own state; 2 the "
        "sinusoid offset + amplitude sin(&omega; t + phase) (the crane's eq 36: x<sub>m,r</sub> = sin 2t, "
        "z<sub>m,r</sub> = 3 - cos 2t); 3 that sinusoid as the nominal loop follows it from rest (minus the "
        "free response of the error dynamics of eqs 6 / 31 with the gains lambda)."
    ],
    "PreFilter": [
        "The robustifying pre-filter K(s) in state space, x<sub>K</sub>' = A x<sub>K</sub> + B e, "
        "k = C x<sub>K</sub> + D e, e = r - y: u = K (r - y) in the error wiring of eqs 8-11, u = r + K (r - y) "
        "when additive, u = r when not enabled (the loop without pre-filter).",
        "The state is advanced exactly over each communication step with e held: the matrix exponential "
        "of [[A, B], [0, 0]] h, computed once per step size h.",
    ],
}

COLUMNS = (
    "name",
    "value reference",
    "causality",
    "variability",
    "type",
    "unit",
    "start",
    "min",
    "max",
    "description",
    "depends on",
)


def _kind(root: ET.Element) -> str:
    """The EQUATIONS key of a unit (``ScaraReference`` -> ``Reference``)."""
    name = root.get("modelName", "")
    for suffix in ("Reference", "PreFilter"):
        if name.endswith(suffix):
            return suffix
    return name


def variables(root: ET.Element) -> list[dict]:
    """One dict per model variable (the COLUMNS but "depends on"), FMI 2.0 or 3.0."""
    out = []
    for var in root.find("ModelVariables"):
        typed = next(iter(var), None) if var.tag == "ScalarVariable" else var
        out.append(
            {
                "name": var.get("name"),
                "value reference": var.get("valueReference"),
                "causality": var.get("causality", "local"),
                "variability": var.get("variability", "continuous"),
                "type": typed.tag if typed is not None else var.tag,
                **{k: typed.get(k, "") if typed is not None else "" for k in ("unit", "start", "min", "max")},
                "description": var.get("description", ""),
            }
        )
    return out


def dependencies(root: ET.Element, names: list[str], vrs: list[str]) -> dict[str, tuple[str, str]]:
    """{output name: (its Outputs dependencies, its InitialUnknowns dependencies)} as names."""
    fmi3 = root.get("fmiVersion", "").startswith("3")
    by_ref = dict(zip(vrs, names))

    def named(refs: str | None) -> str:
        if refs is None:
            return "(not given)"
        keys = refs.split()
        return ", ".join(by_ref[k] if fmi3 else names[int(k) - 1] for k in keys) or "none"

    def table(fmi2_list: str, fmi3_tag: str) -> dict:
        found = root.findall(f"ModelStructure/{fmi3_tag}" if fmi3 else f"ModelStructure/{fmi2_list}/Unknown")
        key = "valueReference" if fmi3 else "index"
        return {
            (by_ref[u.get(key)] if fmi3 else names[int(u.get(key)) - 1]): named(u.get("dependencies")) for u in found
        }

    outputs, initial = table("Outputs", "Output"), table("InitialUnknowns", "InitialUnknown")
    return {name: (outputs.get(name, ""), initial.get(name, "")) for name in outputs}


def variable_table(root: ET.Element) -> str:
    """The variables as an HTML table (escaped)."""
    rows = variables(root)
    deps = dependencies(root, [r["name"] for r in rows], [r["value reference"] for r in rows])
    head = "".join(f"<th>{html.escape(c)}</th>" for c in COLUMNS)
    body = []
    for r in rows:
        on = deps.get(r["name"])
        r = {**r, "depends on": f"{on[0]}; at initialisation: {on[1]}" if on else ""}
        body.append("<tr>" + "".join(f"<td>{html.escape(str(r[c]))}</td>" for c in COLUMNS) + "</tr>")
    return f"<table>\n<tr>{head}</tr>\n" + "\n".join(body) + "\n</table>"


def index_html(root: ET.Element, fmi_version: str | None = None) -> str:
    """The page of the unit whose modelDescription is ``root``.

    Parameters
    ----------
    root : xml.etree.ElementTree.Element
        The parsed modelDescription.xml (FMI 2.0 or 3.0).
    fmi_version : str, optional
        The FMI version the page names (default the modelDescription's ``fmiVersion``).

    Returns
    -------
    str
        A complete HTML document.
    """
    e = html.escape
    name = root.get("modelName", "")
    version = fmi_version or root.get("fmiVersion", "")
    paragraphs = "\n".join(f"<p>{p}</p>" for p in EQUATIONS.get(_kind(root), []))  # our own markup
    experiment = root.find("DefaultExperiment")
    default = (
        ""
        if experiment is None
        else ("<p>Default experiment: " + e(", ".join(f"{k} = {v}" for k, v in experiment.attrib.items())) + ".</p>")
    )
    return f"""<!DOCTYPE html>
<html lang="en">
<head><meta charset="utf-8"><title>{e(name)}</title>
<style>body {{ font-family: sans-serif; max-width: 70em; }} table {{ border-collapse: collapse; }}
td, th {{ border: 1px solid #aaa; padding: 2px 6px; text-align: left; vertical-align: top; }}</style></head>
<body>
<h1>{e(name)}</h1>
<p>{e(root.get("description", ""))}</p>
<h2>What it computes</h2>
<p>After {PAPER}; equation numbers are the paper's.</p>
{paragraphs}
<p>Every parameter is checked when the unit is initialised (and a tunable one again after it
changes): not finite or outside [min, max] is fmi2Error naming the variable and its value (a
min / max the maths excludes, such as a mass of 0, is rejected too); an input that is not finite
is fmi2Error when it is set.</p>
{default}
<h2>Variables</h2>
{variable_table(root)}
<h2>Where it comes from</h2>
<p>varload {e(root.get("version", ""))} (author {e(root.get("author", ""))}, license
{e(root.get("license", ""))}), FMI {e(version)} co-simulation. The unit is the Python class in
<code>fmus/</code> over the model code of <code>plants/</code> and <code>controllers/</code>;
<code>varload build</code> (<code>fmus/build.py</code>) wrote it with pythonfmu, and
<code>fmus/native</code> generates the C of its native FMI 2.0 and FMI 3.0 twins by tracing
the same Python. This page was generated by <code>fmus/documentation.py</code> from the
modelDescription.</p>
</body>
</html>
"""
