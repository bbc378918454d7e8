"""Signal temporal logic: requirements over named signals, parsed and monitored by rtamt.

A requirement is a formula such as ``always[8, end] (e_x <= 0.01)`` or
``eventually[0, 10] always (e_v <= 0.01)``. Its *robustness* is the signed margin by which the
signals satisfy it at t = 0 (> 0 holds, < 0 fails; for ``x <= c`` it is ``c - x``, ``always``
takes the minimum over its interval, ``eventually`` the maximum, ``until`` their max-min).

The parsing and the quantitative semantics are rtamt's dense-time offline monitor
(:class:`rtamt.StlDenseTimeSpecification`): signals are the sampled values, each held until
the next sample. This module only adds the testbed's spelling on top: intervals may be written
``[a, b]`` as well as ``[a:b]``, and ``end`` stands for the end of the run. It knows nothing of
robots; the names a formula may use are given by the caller.
"""
from __future__ import annotations

import difflib
import functools
import math
import re

from fts_mj.errors import RequirementError

# rtamt's words (operators, functions, units): every other identifier in a formula is a signal
_KEYWORDS = frozenset("""
always eventually historically once since until precedes unless next prev rise fall and or not
implies iff xor abs sqrt exp pow G F H O U S R X s ms us ns true false inf
""".split())
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_NUMBER = r"(?:[0-9]+(?:\.[0-9]*)?(?:[eE][-+]?[0-9]+)?|end)"
_INTERVAL = re.compile(rf"\[\s*({_NUMBER})\s*[,:]\s*({_NUMBER})\s*\]")
NAME = re.compile(r"[A-Za-z][A-Za-z0-9_\-]*")


def _translate(name: str, formula: str, t_end: float) -> str:
    """``formula`` in rtamt's spelling: ``[a, b]`` -> ``[a:b]``, ``end`` -> ``t_end`` [s];
    each interval checked (0 <= a <= b, finite)."""
    def one(m: re.Match) -> str:
        a, b = (t_end if v == "end" else float(v) for v in (m.group(1), m.group(2)))
        if not (math.isfinite(a) and math.isfinite(b)) or a > b:
            raise RequirementError(f"requirement {name!r}: the interval {m.group(0)} must be [a, b] with "
                                   f"0 <= a <= b (times in seconds, 'end' = {t_end:g} s)")
        return f"[{a!r}:{b!r}]"

    text = _INTERVAL.sub(one, formula)
    if re.search(r"\[(?![0-9.eE+-]+:[0-9.eE+-]+\])", text):
        raise RequirementError(f"requirement {name!r}: an interval must be [a, b] with numbers of seconds or "
                               f"'end', got {formula!r}")
    return text


def signals_used(name: str, formula: str, known) -> list[str]:
    """The signal names ``formula`` uses, in order of first use; :class:`RequirementError` naming
    the requirement and the closest known name for one not in ``known``."""
    known = list(known)
    used = []
    bare = re.sub(r"(?<![A-Za-z0-9_.])[0-9]+(?:\.[0-9]*)?(?:[eE][-+]?[0-9]+)?", " ", formula)  # numbers out
    for ident in _IDENT.findall(bare):
        if ident in _KEYWORDS or ident == "end" or ident in used:
            continue
        if ident not in known:
            close = difflib.get_close_matches(ident, known, n=1, cutoff=0.5)
            hint = f"; did you mean {close[0]!r}?" if close else f"; signals: {', '.join(known[:12])}" + \
                (", ..." if len(known) > 12 else "")
            raise RequirementError(f"requirement {name!r} uses the unknown signal {ident!r}{hint}")
        used.append(ident)
    return used


@functools.lru_cache(maxsize=256)
def _compiled(name: str, formula: str, t_end: float, used: tuple[str, ...]):
    """The parsed rtamt specification (cached: scenarios are rebuilt often, formulas rarely change)."""
    import rtamt

    spec = rtamt.StlDenseTimeSpecification()
    for v in used:
        spec.declare_var(v, "float")
    spec.spec = _translate(name, formula, t_end)
    try:
        spec.parse()
    except Exception as exc:  # rtamt's syntax errors (RTAMTException and antlr's)
        msg = " ".join(str(exc).replace("RTAMT Exception:", "").split())
        raise RequirementError(f"requirement {name!r}: {formula!r} is not a formula rtamt can read ({msg})") from None
    return spec


def check(name: str, formula: str, known, t_end: float) -> list[str]:
    """Validate one requirement: its name, its formula's syntax and intervals, its signals.
    Returns the signals it uses. Raises :class:`RequirementError` (one line naming ``name``)."""
    if not isinstance(name, str) or not NAME.fullmatch(name):
        raise RequirementError(f"requirement name {name!r} must be a word of letters, digits, '_' or '-', "
                               "starting with a letter")
    if not isinstance(formula, str) or not formula.strip():
        raise RequirementError(f"requirement {name!r} needs a formula (a string), got {formula!r}")
    used = signals_used(name, formula, known)
    if not used:
        raise RequirementError(f"requirement {name!r}: {formula!r} names no signal")
    _compiled(name, formula, float(t_end), tuple(used))
    return used


def robustness(name: str, formula: str, t, signals: dict, t_end: float) -> float:
    """Robustness [the signals' unit] at t = 0 of ``formula`` over ``signals`` (name -> (n,) values
    at the times ``t`` (n,) [s], increasing), each value held until the next sample. NaN when a signal
    it uses is NaN somewhere its value matters."""
    import numpy as np

    used = check(name, formula, signals, t_end)
    spec = _compiled(name, formula, float(t_end), tuple(used))
    t = np.asarray(t, dtype=float).tolist()
    args = [[v, [list(p) for p in zip(t, np.asarray(signals[v], dtype=float).tolist())]] for v in used]
    out = spec.evaluate(*args)
    if not out:  # pragma: no cover - rtamt returns at least the sample at t = 0
        return math.nan
    return float(out[0][1])
