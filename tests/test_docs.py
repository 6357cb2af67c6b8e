"""The documentation site: it builds strictly, its generated pages are in sync, its snippets run.

* ``docs/design-files.md`` is generated from the design-file schema by ``docs/gen_reference.py``;
  the page as checked out must equal the generated text (so the reference cannot drift).
* Every fenced ``python`` block of ``docs/howto/*.md`` is executed, page by page in one namespace
  (a page reads as one session), headless, in a temporary working directory; every ``sh`` block
  of those pages is run by bash with ``flexctrl`` meaning this interpreter's ``flexctrl.cli``.
* ``mkdocs build --strict`` succeeds (after regenerating the reference page), which also checks
  every internal link and every mkdocstrings ``:::`` target of the API reference.
* Every public module has an API page in the nav, and the convergence table of the model how-to
  matches what the code computes.
* ``docs/architecture.md``'s import graph and tables are generated from the source tree by
  ``docs/gen_architecture.py`` (in sync as checked out); its import analysis finds imports against
  the pipeline in a tree built to have them, and the real tree has none at module level.
"""

from __future__ import annotations

import importlib.util
import os
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import flexctrl

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
HOWTO_PAGES = sorted((DOCS / "howto").glob("*.md"))
REFERENCE_PAGE = DOCS / "design-files.md"
# Snapshot taken at collection, before test_site_builds_strict regenerates the page: the sync test
# compares what was checked out, whatever the order the tests run in.
REFERENCE_AS_CHECKED_OUT = REFERENCE_PAGE.read_text() if REFERENCE_PAGE.exists() else None

# Public modules deliberately left out of the API reference, each with its reason.
API_EXCLUDED: dict[str, str] = {}

_FENCE = re.compile(r"^```(?P<lang>[\w+-]*)[^\n]*\n(?P<body>.*?)^```[ \t]*$", re.M | re.S)


def _blocks(page: Path, lang: str) -> list[tuple[int, str]]:
    """(first line number of the code, code) of every fenced block of language ``lang``."""
    text = page.read_text()
    out = []
    for m in _FENCE.finditer(text):
        if m.group("lang") == lang:
            out.append((text.count("\n", 0, m.start("body")) + 1, m.group("body")))
    return out


def _load_script(name: str):
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, DOCS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # its dataclasses look their module up while being defined
    spec.loader.exec_module(mod)
    return mod


def _gen_reference():
    spec = importlib.util.spec_from_file_location("gen_reference", DOCS / "gen_reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_design_file_reference_is_in_sync_with_the_schema():
    assert REFERENCE_AS_CHECKED_OUT is not None, "docs/design-files.md is missing; run python docs/gen_reference.py"
    assert REFERENCE_AS_CHECKED_OUT == _gen_reference().generate(), (
        "docs/design-files.md is out of date with flexctrl.design.schema; run python docs/gen_reference.py"
    )


def test_howto_pages_have_snippets():
    assert HOWTO_PAGES, "no how-to pages found"
    for page in HOWTO_PAGES:
        assert _blocks(page, "python") or _blocks(page, "sh"), f"{page.name} has no runnable snippet"


@pytest.mark.parametrize("page", HOWTO_PAGES, ids=lambda p: p.stem)
def test_howto_python_snippets_run(page, tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "__main__"}
    try:
        for line, code in _blocks(page, "python"):
            # Pad so that a traceback points at the line of the Markdown page.
            exec(compile("\n" * (line - 1) + code, str(page), "exec"), namespace)  # noqa: S102
    finally:
        plt.close("all")


@pytest.mark.parametrize("page", [p for p in HOWTO_PAGES if _blocks(p, "sh")], ids=lambda p: p.stem)
def test_howto_shell_snippets_run(page, tmp_path):
    prelude = f'set -euo pipefail\nflexctrl() {{ "{sys.executable}" -m flexctrl.cli "$@"; }}\n'
    env = dict(os.environ, MPLBACKEND="Agg")
    for line, code in _blocks(page, "sh"):
        out = subprocess.run(["bash", "-c", prelude + code], cwd=tmp_path, env=env, capture_output=True,
                             text=True, timeout=300)
        assert out.returncode == 0, f"{page.name}:{line}: exit {out.returncode}\n{out.stdout}\n{out.stderr}"


def _public_modules() -> list[str]:
    names = ["flexctrl"]
    for m in pkgutil.walk_packages(flexctrl.__path__, "flexctrl."):
        if not any(part.startswith("_") for part in m.name.split(".")):
            names.append(m.name)
    return sorted(names)


def test_every_public_module_has_an_api_page():
    nav = (ROOT / "mkdocs.yml").read_text()
    missing = []
    for name in _public_modules():
        if name in API_EXCLUDED:
            continue
        page = DOCS / "api" / ("index.md" if name == "flexctrl" else f"{name}.md")
        rel = page.relative_to(DOCS).as_posix()
        if not page.exists() or f"::: {name}" not in page.read_text() or rel not in nav:
            missing.append(f"{name} (docs/{rel} with '::: {name}', listed in the nav of mkdocs.yml)")
    assert not missing, "modules without an API page: " + "; ".join(missing)


def test_site_builds_strict(tmp_path):
    assert _gen_reference().main([]) == 0  # regenerate docs/design-files.md if the schema changed
    site = tmp_path / "site"
    out = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(ROOT / "mkdocs.yml"),
                          "-d", str(site)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, f"mkdocs build --strict failed:\n{out.stdout}\n{out.stderr}"
    for page in ["index.html", "getting-started.html", "theory.html", "numerics.html", "design-files.html",
                 *[f"howto/{p.stem}.html" for p in HOWTO_PAGES]]:
        assert (site / page).is_file(), f"{page} was not built"
    # mkdocstrings rendered the API (an anchor per documented object), not an empty page.
    roots = (site / "api" / "flexctrl.modal.roots.html").read_text()
    assert 'id="flexctrl.modal.roots.wave_numbers"' in roots
    reference = (site / "design-files.html").read_text()
    assert "joint_stiffness" in reference and "schema_version" in reference


def _convergence_table() -> list[list[str]]:
    text = (DOCS / "howto" / "models.md").read_text()
    m = re.search(r"^\| modes per link \|.*?\n\|[- |]+\n((?:\|.*\n)+)", text, re.M)
    assert m, "the mode-convergence table is missing from docs/howto/models.md"
    return [[c.strip() for c in row.strip().strip("|").split("|")] for row in m.group(1).splitlines()]


def test_mode_convergence_table_matches_the_code():
    from flexctrl.design import load_design

    design = load_design(ROOT / "src" / "flexctrl" / "designs" / "two_link.toml")
    rows = _convergence_table()
    assert [r[0] for r in rows] == [str(n) for n in range(1, 7)]
    for row in rows:
        n = int(row[0])
        m = flexctrl.coupled_model(design.arm, design.configuration, n_modes=n, lumping=design.lumping)
        f = m.natural_frequencies[design.arm.n_links:] / (2 * np.pi)
        expected = [str(m.ss.nstates)] + [f"{v:.4f}" for v in f[:3]]
        expected += ["–"] * (4 - len(expected))
        assert row[1:] == expected, f"{n} modes per link: table says {row[1:]}, the code gives {expected}"


def test_sphinx_markup_hook_renders_roles_and_math():
    spec = importlib.util.spec_from_file_location("sphinx_markup", DOCS / "hooks" / "sphinx_markup.py")
    hook = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hook)
    html = ('<p>see :func:<code>input_shaper</code> and :class:<code>~flexctrl.errors.ParameterError</code>, '
            ':math:<code>\\omega_d</code></p>\n<p>.. math:: y = 1</p>\n<p>.. math::</p>\n'
            '<div class="highlight"><pre><span></span><code>V = 0\n</code></pre></div>')
    out = hook.render(html)
    assert "<code>input_shaper</code>" in out and "<code>ParameterError</code>" in out and ":func:" not in out
    assert '<span class="arithmatex">\\(\\omega_d\\)</span>' in out
    assert '<div class="arithmatex">\\[y = 1\\]</div>' in out and '<div class="arithmatex">\\[V = 0\\]</div>' in out
    table = hook.render("<p>====  =====\nname  unit\n====  =====\n<code>q</code>    m and\n      more\n"
                        "tau   N m\n====  =====</p>")
    assert table == ("<table><thead><tr><th>name</th><th>unit</th></tr></thead><tbody>"
                     "<tr><td><code>q</code></td><td>m and more</td></tr><tr><td>tau</td><td>N m</td></tr></tbody></table>")


def _write_tree(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        path = root / "flexctrl" / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root / "flexctrl"


def test_architecture_analysis_lists_imports_against_the_pipeline(tmp_path):
    """On a small tree with known imports: kinds (module, lazy, typing), stages, upward imports, inference."""
    gen = _load_script("gen_architecture")
    src = _write_tree(tmp_path, {
        "__init__.py": '"""Top level."""\nfrom .errors import E\n',
        "errors.py": '"""Exception types."""\nclass E(Exception):\n    pass\n',
        "params.py": '"""Parameters."""\nfrom .errors import E\n',
        "models/__init__.py": '"""Models."""\n',
        "models/arm.py": "from ..params import E\nfrom ..controllers.pd import joint_pd  # upward, at load time\n",
        "controllers/__init__.py": '"""Controllers."""\n',
        "controllers/pd.py": ("from typing import TYPE_CHECKING\nfrom . import base\nif TYPE_CHECKING:\n"
                              "    from ..design import Design\nelse:\n    import flexctrl.models.arm\n"
                              "def joint_pd():\n    from ..robustness.truth import plants  # upward, lazy\n"
                              "    return plants\n"),
        "controllers/base.py": "",
        "robustness/__init__.py": '"""Robustness."""\n',
        "robustness/truth.py": "from .. import __version__\n",
        "design/__init__.py": '"""Design files: :mod:`.schema` and :func:`~flexctrl.design.loader.load`."""\n',
        "newstage.py": '"""A module no stage names."""\nfrom .models import arm\n',
        "broken.py": "def (:\n",
    })
    graph = gen.import_graph(src)
    kinds = {(i.source, i.target): i.kind for i in graph.imports}
    assert kinds[("flexctrl.models.arm", "flexctrl.controllers.pd")] == "module"
    assert kinds[("flexctrl.controllers.pd", "flexctrl.robustness.truth")] == "lazy"
    assert kinds[("flexctrl.controllers.pd", "flexctrl.design")] == "typing"
    assert kinds[("flexctrl.controllers.pd", "flexctrl.models.arm")] == "module"  # the else of TYPE_CHECKING runs
    assert kinds[("flexctrl.controllers.pd", "flexctrl.controllers.base")] == "module"  # "from . import base"
    assert kinds[("flexctrl.robustness.truth", "flexctrl")] == "module"  # the package root, for an attribute
    against = {(i.source, i.target, i.kind) for i in graph.against_pipeline()}
    assert against == {("flexctrl.models.arm", "flexctrl.controllers.pd", "module"),
                       ("flexctrl.controllers.pd", "flexctrl.robustness.truth", "lazy"),
                       ("flexctrl.controllers.pd", "flexctrl.design", "typing"),
                       ("flexctrl.robustness.truth", "flexctrl", "module")}
    # an undeclared package sits in the earliest stage its imports allow, marked inferred
    new = graph.packages["flexctrl.newstage"]
    assert new.inferred and new.stage == graph.packages["flexctrl.models"].stage
    assert graph.packages["flexctrl.design"].summary == "Design files: `.schema` and `load`."
    assert len(graph.unreadable) == 1 and "broken.py" in graph.unreadable[0]
    page = gen.generate(src, api=tmp_path / "no-api")
    assert "| module | `flexctrl.models.arm` | `flexctrl.controllers.pd` | models | controllers |" in page
    assert "| lazy | `flexctrl.controllers.pd` | `flexctrl.robustness.truth` | controllers | robustness |" in page
    assert "inferred" in page and "broken.py" in page
    figure = gen.draw(graph, tmp_path / "graph.svg")
    assert "<svg" in figure.read_text()


def test_architecture_page_is_generated_from_the_tree(tmp_path):
    gen = _load_script("gen_architecture")
    text = (DOCS / "architecture.md").read_text()
    assert gen.splice(text, gen.generate()) == text, (
        "docs/architecture.md is out of date with src/flexctrl; run python docs/gen_architecture.py")
    graph = gen.import_graph()
    assert not graph.unreadable
    for name in graph.packages:
        assert f"`{name}`" in text, f"{name} is missing from docs/architecture.md"
    # the pipeline holds at load time: no package imports a later stage at module level
    upward = [f"{i.source}:{i.line} imports {i.target}" for i in graph.against_pipeline() if i.kind == "module"]
    assert not upward, "imports against the pipeline at module level: " + "; ".join(upward)
    png = gen.draw(graph, tmp_path / "architecture.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (DOCS / "figures" / "architecture.png").is_file()  # the page's figure is committed
