"""Sphinx extension of the fts-mj site: the pages that are generated, not written.

- ``{res}`NAME``` (a role) and ```{results-table} NAME``` (a directive) render the text of a
  result span from ``results/*.json`` (written by ``python -m fts_mj.studies.numbers``): the
  site quotes no measured number that is not read from such a file. An unknown NAME is a
  build warning, hence an error under ``sphinx-build -W``.
- ```{fts-cli}``` renders every ``fts-mj`` command's ``--help`` from the parser itself
  (``fts_mj.cli.build_parser``), so a command added to ``fts_mj.cli.COMMANDS`` appears here.
- ```{results-status}``` lists the results files and what made each.
- ```{fts-keys}``` renders the scenario schema ``fts-mj keys`` prints (``fts_mj.scenario.schema``).
"""
from __future__ import annotations

import json
import re
from pathlib import Path

from docutils import nodes
from docutils.parsers.rst import directives
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective

log = logging.getLogger(__name__)


def _spans(app) -> dict[str, dict]:
    """NAME -> {"text", "study", ...} of every span in the results folder (read once per build)."""
    cache = getattr(app, "_fts_spans", None)
    if cache is None:
        from fts_mj.studies.results import load_spans

        cache = app._fts_spans = load_spans(Path(app.config.fts_results_dir))
    return cache


def res_role(name, rawtext, text, lineno, inliner, options=None, content=None):
    """``{res}`NAME``: the span's text, parsed as inline Markdown."""
    app = inliner.document.settings.env.app
    span = _spans(app).get(text.strip())
    if span is None:
        msg = inliner.reporter.warning(f"no result span {text.strip()!r} in {app.config.fts_results_dir}",
                                       line=lineno)
        return [nodes.problematic(rawtext, rawtext)], [msg]
    parsed, messages = inliner.parse(span["text"], lineno, inliner, inliner.parent)
    return [nodes.inline(rawtext, "", *parsed, classes=["fts-result"])], messages


class ResultsTable(SphinxDirective):
    """A block span (a Markdown table, or several lines) of the results, parsed in place."""

    required_arguments = 1

    def run(self):
        name = self.arguments[0]
        span = _spans(self.env.app).get(name)
        if span is None:
            log.warning(f"no result span {name!r} in {self.config.fts_results_dir}",
                        location=(self.env.docname, self.lineno))
            return []
        box = nodes.container(classes=["fts-result"])
        self.state.nested_parse(span["text"].splitlines(), self.content_offset, box)
        return [box]


def _table(header: list[str], rows: list[list[str]], widths: list[int]) -> nodes.table:
    """A docutils table of plain-text cells."""
    table = nodes.table()
    group = nodes.tgroup(cols=len(header))
    table += group
    for w in widths:
        group += nodes.colspec(colwidth=w)
    head = nodes.thead()
    group += head
    body = nodes.tbody()
    group += body
    for target, cells in ((head, [header]), (body, rows)):
        for cells_ in cells:
            row = nodes.row()
            for c in cells_:
                entry = nodes.entry()
                entry += nodes.paragraph(text=c)
                row += entry
            target += row
    return table


class ResultsStatus(SphinxDirective):
    """One row per results file: study, provenance, code fingerprint, git revision, spans."""

    def run(self):
        from fts_mj.studies.results import load_results

        rows = []
        for study, rec in load_results(Path(self.config.fts_results_dir)).items():
            made = rec.get("made") or {}
            git = made.get("git") or "-"
            rows.append([f"{study}.json", rec.get("provenance", "-"), made.get("code") or "-",
                         git[:12] + ("+dirty" if git.endswith("+dirty") else ""), str(len(rec["spans"])),
                         rec.get("note") or ""])
        return [_table(["file", "provenance", "code", "git", "spans", "note"], rows, [12, 10, 16, 14, 5, 43])]


class FtsKeys(SphinxDirective):
    """Every scenario key, one table per section, from the schema `fts-mj keys` prints."""

    def run(self):
        from fts_mj.cli.keys import _cell
        from fts_mj.scenario import schema

        out = []
        by_section: dict[str, list[dict]] = {}
        for r in schema():
            by_section.setdefault(r["key"].partition(".")[0], []).append(r)
        for section, rows in by_section.items():
            sec = nodes.section(ids=[f"keys-{section}"], names=[f"keys-{section}"])
            sec += nodes.title(text=f"[{section}]")
            cols = ["key", "type", "default", "range", "unit", "meaning"]
            body = [[_cell(r[f]) for f in cols[:5]] + [r["doc"] + (f" (rule: {r['rule']})" if r["rule"] else "")]
                    for r in rows]
            sec += _table(cols, body, [18, 8, 10, 10, 6, 48])
            out.append(sec)
        return out


def _help(text: str) -> nodes.literal_block:
    """A --help text as a plain literal block (no syntax highlighting guessed for it)."""
    block = nodes.literal_block(text=text.rstrip())
    block["language"] = "text"
    return block


class FtsCli(SphinxDirective):
    """One section per `fts-mj` command holding its ``--help`` as argparse prints it."""

    option_spec = {"width": directives.positive_int}

    def run(self):
        import os

        from fts_mj.cli import build_parser

        os.environ["COLUMNS"] = str(self.options.get("width", 100))  # argparse wraps to this width
        parser = build_parser()
        sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
        out = []
        top = nodes.section(ids=["cli-fts-mj"], names=["cli-fts-mj"])
        top += nodes.title(text="fts-mj")
        top += _help(parser.format_help())
        out.append(top)
        for name, p in sub.choices.items():
            sec = nodes.section(ids=[f"cli-{name}"], names=[f"cli-{name}"])
            sec += nodes.title(text=f"fts-mj {name}")
            sec += _help(p.format_help())
            out.append(sec)
        return out


_LONE_STAR = re.compile(r"(?<![*\\])\*(?!\*)")
_BULLET = re.compile(r"^([ \t]*)\\\*([ \t])", re.M)
_LITERAL = re.compile(r"(``.*?``|:[\w:]+:`[^`]*`|`[^`]*`)", re.S)


def plain_docstring(app, what, name, obj, options, lines):
    """The docstrings are written as plain text with Sphinx roles, not full reStructuredText:
    ``|x_i - x0|`` is an absolute value, not a substitution, and a lone ``*`` a product, not
    emphasis. Escape both (outside literals and roles, which may span lines; a ``*`` that
    starts a bullet stays) so that autodoc renders them as written."""
    text = "\n".join(lines)
    parts = _LITERAL.split(text)
    text = "".join(p if k % 2 else _LONE_STAR.sub(r"\\*", p.replace("|", "\\|")) for k, p in enumerate(parts))
    lines[:] = _BULLET.sub(r"\1*\2", text).split("\n")


def setup(app):
    app.connect("autodoc-process-docstring", plain_docstring)
    app.add_config_value("fts_results_dir", "results", "env")
    app.add_role("res", res_role)
    app.add_directive("results-table", ResultsTable)
    app.add_directive("results-status", ResultsStatus)
    app.add_directive("fts-keys", FtsKeys)
    app.add_directive("fts-cli", FtsCli)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
