"""fts-mj keys: every scenario key with its type, default, range, unit and meaning.

The listing is :func:`fts_mj.scenario.schema`, the metadata the validation itself reads, so
what it says a key accepts is what a scenario file is checked against."""
from __future__ import annotations

import json
import textwrap


def add_parser(sub, name):
    """The `fts-mj keys` subcommand's arguments."""
    p = sub.add_parser(name, help="list every scenario key: type, default, allowed range, unit, meaning")
    p.add_argument("--json", action="store_true", help="print the keys as a JSON list (one object per key)")
    p.add_argument("--section", metavar="NAME", help="only the keys of this section, e.g. gains")
    p.set_defaults(func=main)


def _cell(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, str):
        return v
    return json.dumps(v)


def table(rows: list[dict], *, width: int = 100) -> str:
    """The keys as a plain-text table: one line of key, type, default, range, unit, then the
    meaning (and a cross-key rule, when there is one) indented below."""
    cols = ("key", "type", "default", "range", "unit")
    cells = [[_cell(r[c]) for c in cols] for r in rows]
    caps = {"type": 22, "default": 16, "range": 14}  # longer values are given in full on the meaning line
    widths = [max(len(c), *(min(len(row[k]), caps.get(c, 1000)) for row in cells)) for k, c in enumerate(cols)]
    lines = ["  ".join(c.upper().ljust(w) for c, w in zip(cols, widths)).rstrip()]
    for r, row in zip(rows, cells):
        shown = [v if len(v) <= w else v[: w - 1] + "…" for v, w in zip(row, widths)]
        lines.append("  ".join(v.ljust(w) for v, w in zip(shown, widths)).rstrip())
        text = r["doc"] + (f" (rule: {r['rule']})" if r["rule"] else "") \
            + (f" (only with {r['needs']}; refused otherwise)" if r.get("needs") else "")
        for k, v in enumerate(row):
            if len(v) > widths[k]:
                text += f"; {cols[k]}: {v}"
        lines += textwrap.wrap(text, width=width, initial_indent="    ", subsequent_indent="    ")
    return "\n".join(lines)


def main(args) -> int:
    """Run the subcommand; returns the exit status."""
    from fts_mj.errors import ScenarioError
    from fts_mj.scenario import SECTIONS, _unknown, schema

    rows = schema()
    if args.section:
        if args.section not in SECTIONS:
            raise ScenarioError(_unknown(args.section, list(SECTIONS), "section"))
        rows = [r for r in rows if r["key"].partition(".")[0] == args.section]
    if args.json:
        print(json.dumps(rows, indent=1, ensure_ascii=False))
    else:
        print(table(rows))
    return 0
