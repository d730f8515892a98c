"""documentation/index.html of every unit (fmus/documentation.py): the paper's equations by
number, one table row per variable with its unit, min, max and description as the
modelDescription has them, the dependencies by name, where the unit comes from; every text
escaped; the FMI 3.0 modelDescription gives the same table."""

import html
import xml.etree.ElementTree as ET
import zipfile
from html.parser import HTMLParser

import pytest
from test_fuzz import MODELS

from varload.fmus.documentation import index_html

EQUATIONS = {
    "ScaraPlant": ["eq 13", "eq 15", "eq 16", "eq 17", "eq 18", "Table 1"],
    "ScaraFeedback": ["eq 5", "eq 6", "eq 7"],
    "CranePlant": ["eq 23", "eq 24", "Table 2"],
    "CraneFeedback": ["eqs 24-33", "eq 29", "eq 31", "eq 32", "eq 33"],
    "ScaraReference": ["eq 20", "eq 36"],
    "CraneReference": ["eq 20", "eq 36"],
    "ScaraPreFilter": ["eqs 8-11"],
    "CranePreFilter": ["eqs 8-11"],
}


class Rows(HTMLParser):
    """The text of every table cell, row by row."""

    def __init__(self):
        super().__init__()
        self.rows, self.cell = [], None

    def handle_starttag(self, tag, attrs):
        if tag == "tr":
            self.rows.append([])
        elif tag in ("td", "th"):
            self.cell = ""

    def handle_endtag(self, tag):
        if tag in ("td", "th"):
            self.rows[-1].append(self.cell)
            self.cell = None

    def handle_data(self, data):
        if self.cell is not None:
            self.cell += data


def page_of(fmu):
    with zipfile.ZipFile(fmu) as z:
        return z.read("documentation/index.html").decode(), ET.fromstring(z.read("modelDescription.xml"))


@pytest.mark.parametrize("model", MODELS)
def test_page_describes_the_unit(fmu_dir, model):
    page, root = page_of(fmu_dir / f"{model}.fmu")
    for cited in EQUATIONS[model]:
        assert cited in page, cited
    assert "Wang" in page and "Kiss" in page and "varload 0.1.0" in page and "fmus/documentation.py" in page
    parser = Rows()
    parser.feed(page)
    header, *rows = parser.rows
    by_name = {r[0]: dict(zip(header, r)) for r in rows}
    scalars = list(root.find("ModelVariables"))
    assert [r[0] for r in rows] == [sv.get("name") for sv in scalars]  # every variable, in order
    for sv in scalars:
        typed, row = next(iter(sv)), by_name[sv.get("name")]
        assert row["value reference"] == sv.get("valueReference")
        assert row["description"] == sv.get("description", "")
        for key in ("unit", "start", "min", "max"):
            assert row[key] == typed.get(key, ""), (sv.get("name"), key)


def test_dependencies_named_and_physical_units_shown(fmu_dir):
    page, _ = page_of(fmu_dir / "CranePlant.fmu")
    parser = Rows()
    parser.feed(page)
    rows = {r[0]: r for r in parser.rows[1:]}
    assert rows["zm"][-1] == "none; at initialisation: L0, theta0"  # eq 24: zm = L cos(theta)
    assert rows["m"][5] == "kg" and rows["m"][7] == "0.0"  # unit and min of the load mass


def test_every_text_from_the_model_description_is_escaped():
    md = ET.fromstring(
        '<fmiModelDescription fmiVersion="2.0" modelName="A&lt;b&gt;" version="1&amp;2" '
        'description="&lt;script&gt;x&lt;/script&gt;"><ModelVariables>'
        '<ScalarVariable name="v&lt;1&gt;" valueReference="0" description="a &quot;b&quot; &amp; c">'
        '<Real start="1" unit="m&lt;"/></ScalarVariable></ModelVariables></fmiModelDescription>'
    )
    page = index_html(md)
    assert "<script>" not in page and "v<1>" not in page and "A<b>" not in page
    for text in ("A<b>", "<script>x</script>", "v<1>", 'a "b" & c', "m<", "1&2"):
        assert html.escape(text) in page, text


def test_fmi3_description_gives_the_same_table(native_dir, fmi3_dir):
    with zipfile.ZipFile(fmi3_dir / "CranePlant.fmu") as z:
        page3 = index_html(ET.fromstring(z.read("modelDescription.xml")))
    with zipfile.ZipFile(native_dir / "CranePlant.fmu") as z:
        page2 = index_html(ET.fromstring(z.read("modelDescription.xml")))
    rows2, rows3 = Rows(), Rows()
    rows2.feed(page2)
    rows3.feed(page3)
    assert "FMI 3.0 co-simulation" in page3 and "FMI 2.0 co-simulation" in page2
    table3 = {r[0]: r for r in rows3.rows[1:]}
    assert table3.pop("time")[2] == "independent"
    for row in rows2.rows[1:]:  # the same but the type names (Real -> Float64) and start spelling
        other = table3[row[0]]
        assert (row[:4], row[5], row[7:]) == (other[:4], other[5], other[7:]), row[0]


@pytest.mark.parametrize("model", MODELS)
def test_native_units_carry_the_page(fmu_dir, native_dir, fmi3_dir, model):
    """The native FMI 2.0 unit carries the page of its pythonfmu unit, the FMI 3.0 one that page
    or the page of its own modelDescription (fmus/native/fmi2.py and fmi3.py put them there)."""
    page, _ = page_of(fmu_dir / f"{model}.fmu")
    for fmu in (native_dir / f"{model}.fmu", fmi3_dir / f"{model}.fmu"):
        with zipfile.ZipFile(fmu) as z:
            assert "documentation/index.html" in z.namelist(), f"{fmu.parent.name}/{fmu.name} has no documentation/"
            own = index_html(ET.fromstring(z.read("modelDescription.xml")))  # or made from its own
            assert z.read("documentation/index.html").decode() in (page, own), fmu
