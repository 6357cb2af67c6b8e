"""MkDocs hook: render the Sphinx markup of flexctrl's docstrings legibly.

flexctrl's numpydoc docstrings use a little Sphinx/reStructuredText markup (cross-reference roles
such as ``:func:`input_shaper```, ``:math:`\\omega``` and ``.. math::`` blocks), which
mkdocstrings renders as Markdown, i.e. literally (``:func:input_shaper``). This hook rewrites
the rendered HTML of every page:

* ``:func:`x```, ``:class:`~a.b.C```, ... (any role but ``math``) -> ``x``, ``C`` as code (the
  ``~`` prefix keeps the last dotted name, as Sphinx does);
* ``:math:`x``` -> inline math, and ``.. math:: x`` or a ``.. math::`` line followed by an
  indented block -> display math (typeset by MathJax through pymdownx.arithmatex's classes);
* an reStructuredText *simple table* (``=====  =====`` borders), which Markdown runs together into
  one paragraph -> an HTML table (continuation lines, with an empty first column, are joined to
  the row above, as in reStructuredText). A paragraph that does not parse as one is left alone.

It changes presentation only; the text of the docstrings stays the source of truth.
"""

from __future__ import annotations

import html as _html
import re

_ROLE = re.compile(r":(?:py:)?(?:func|class|meth|mod|attr|data|exc|obj|const|term|ref):<code>(~?)([^<]*)</code>")
_MATH_ROLE = re.compile(r":math:<code>([^<]*)</code>")
_MATH_LINE = re.compile(r"<p>\.\. math:: ?(.+?)</p>", re.S)
_MATH_BLOCK = re.compile(
    r"<p>\.\. math::</p>\s*<div class=\"highlight\"><pre>(?:<span></span>)?<code>(.*?)</code></pre></div>", re.S)


_BORDER = r"=+(?: +=+)+"
_RST_TABLE = re.compile(rf"<p>({_BORDER}\n(?:(?!</p>).)*?\n{_BORDER})</p>", re.S)


def _rst_table(m: re.Match) -> str:
    raw = re.sub(r"<code>(.*?)</code>", r"``\1``", m.group(1))
    if re.search(r"</?[a-zA-Z]", raw):  # other inline markup: columns no longer line up
        return m.group(0)
    lines = _html.unescape(raw).split("\n")
    borders = [i for i, line in enumerate(lines) if re.fullmatch(_BORDER, line.strip())]
    if len(borders) != 3 or borders[0] != 0 or borders[2] != len(lines) - 1:
        return m.group(0)
    starts = [b.start() for b in re.finditer(r"=+", lines[0])]

    def cells(line: str) -> list[str]:
        return [line[a:b].strip() for a, b in zip(starts, starts[1:] + [None])]

    def render(text: str) -> str:
        return re.sub(r"``(.*?)``", r"<code>\1</code>", _html.escape(text, quote=False))

    header = [" ".join(col).strip() for col in zip(*(cells(line) for line in lines[1:borders[1]]))]
    rows: list[list[str]] = []
    for line in lines[borders[1] + 1:borders[2]]:
        if not line.strip():
            continue
        c = cells(line)
        if c[0] or not rows:
            rows.append(c)
        else:
            rows[-1] = [f"{a} {b}".strip() for a, b in zip(rows[-1], c)]
    head = "".join(f"<th>{render(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{render(c)}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _role(m: re.Match) -> str:
    name = m.group(2)
    if m.group(1):
        name = name.rsplit(".", 1)[-1]
    return f"<code>{name}</code>"


def _strip_spans(code_html: str) -> str:
    return re.sub(r"</?span[^>]*>", "", code_html)


def render(html: str) -> str:
    """The page's HTML with the Sphinx markup rewritten (see module docstring)."""
    html = _MATH_BLOCK.sub(lambda m: f'<div class="arithmatex">\\[{_strip_spans(m.group(1)).strip()}\\]</div>', html)
    html = _MATH_LINE.sub(lambda m: f'<div class="arithmatex">\\[{m.group(1).strip()}\\]</div>', html)
    html = _MATH_ROLE.sub(lambda m: f'<span class="arithmatex">\\({m.group(1)}\\)</span>', html)
    html = _RST_TABLE.sub(_rst_table, html)
    return _ROLE.sub(_role, html)


def on_page_content(html: str, **kwargs) -> str:
    """MkDocs event: rewrite the page's rendered HTML."""
    return render(html)
