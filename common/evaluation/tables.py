"""The report's tables as text rows (the console and report.md print the same ones), in the paper's
method names: Table I with SCoTT-DP-WA*'s fallbacks on a line of their own and the paper's rows
per scenario, Table II with success at each stage and the sampling, the per-subtask table, the runs.

>>> _ms((0.74, None)), _ms((0.74, 0.012)), _pct((0.015, None)), _ms((None, None))
('0.740', '0.740 ± 0.012', '+1.5 %', '—')
"""

from __future__ import annotations

import math

from common.evaluation.paper import paper_table2
from common.evaluation.recompute import EXACT, FOCUSED, SCOTT_METHODS


def _ms(pair, fmt: str = ".3f") -> str:
    mean, spread = pair
    if mean is None:
        return "—"
    return f"{mean:{fmt}}" if spread is None else f"{mean:{fmt}} ± {spread:{fmt}}"


def _num(v, fmt: str = ".2f") -> str:
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:{fmt}}"


def _pct(pair) -> str:
    mean, spread = pair
    if mean is None:
        return "—"
    return f"{100 * mean:+.1f} %" + ("" if spread is None else f" ± {100 * spread:.1f} %")


def _yn(v) -> str:
    return {True: "yes", False: "no", None: "—"}[v]


def _widened(scales: list | None) -> str:
    """'2 (×2.25, ×3.375)': how many runs had their focus areas widened, and by how much."""
    if scales is None:
        return "—"
    return str(len(scales)) + (f" ({', '.join(f'×{s:g}' for s in scales)})" if scales else "")


def _runs(t: dict) -> str:
    """'10 (7 distinct paths)'; '10 (all one path)' when more runs than one drew the same path."""
    if t["runs"] == 1:
        return "1"
    return f"{t['runs']} ({'all one path' if t['identical'] else str(t['distinct_paths']) + ' distinct paths'})"


def _gain_length(t: dict) -> tuple[str, str]:
    """Means over the runs that meet G; where none does, the runs' own numbers, marked as missing G."""
    if t["meets"]:
        return _ms(t["avg_gain"]), _ms(t["length"])
    if t["all_gain"][0] is None:
        return "—", "—"
    return f"({_ms(t['all_gain'])}: misses G)", f"({_ms(t['all_length'])}: misses G)"


def _no_path(t: dict) -> str:
    """Runs without a path, and how many of them the solver proved infeasible.

    >>> _no_path({"no_path": 2, "no_path_proven": 1}), _no_path({"no_path": 1, "no_path_proven": 0})
    ('2 (1 proven infeasible)', '1')
    """
    return f"{t['no_path']}" + (f" ({t['no_path_proven']} proven infeasible)" if t["no_path_proven"] else "")


TABLE1_HEADER = ("scenario", "method", "runs", "no path", "complete", "fallbacks", "widened", "meets G",
                 "avg gain (runs meeting G)", "length (m) (runs meeting G)", "gain gap to DP-WA*",
                 "length gap to DP-WA*", "time (s)", "proven optimal", "search space cut", "time vs full DP-WA*",
                 "drives failed", "robot gain", "tracking RMS (m)")


def _drives(t: dict) -> str:
    """'1/2 (1 collision)': of the row's drives, how many failed, and how many of those touched a wall.

    >>> _drives({"drives": 2, "drives_failed": 1, "collided": 1}), _drives({"drives": 0}), _drives({"drives": 1,
    ...                                                                    "drives_failed": 0, "collided": 0})
    ('1/2 (1 collision)', '—', '0/1')
    """
    if not t.get("drives"):
        return "—"
    c = t["collided"]
    return f"{t['drives_failed']}/{t['drives']}" + (f" ({c} collision{'s' * (c != 1)})" if c else "")


def table1_rows(report: dict) -> list[tuple[str, ...]]:
    """Our rows per scenario, each SCoTT-DP-WA* row's fallbacks on the line below it, then the paper's rows."""
    out = []
    for s in dict.fromkeys(t["scenario"] for t in report["table1"]):
        for t in (t for t in report["table1"] if t["scenario"] == s):
            scott = t["method"] in SCOTT_METHODS
            dp = t["method"] in FOCUSED
            gain, length = _gain_length(t)
            out.append((s, t["label"], _runs(t), _no_path(t), str(t["complete"]) if scott else "—",
                        str(t["fallbacks"]) if dp else "—", _widened(t["widened"]) if dp else "—",
                        f"{t['meets']}/{t['runs']}", gain, length, _pct(t["gain_gap"]), _pct(t["length_gap"]),
                        _ms(t["time_s"], ".2f"), _yn(t["proven_optimal"]) if t["method"] in EXACT else "—",
                        "—" if not dp or t["reduction"][0] is None else f"{100 * t['reduction'][0]:.0f} %",
                        "—" if t["time_saving"] is None else f"{-100 * t['time_saving']:+.1f} %",
                        _drives(t), _ms(t["experienced_gain"]), _ms(t["tracking_rms"])))
            f = t.get("fallback")
            if f:
                gain, length = _gain_length(f)
                out.append((s, f"{t['label']} fallback: full DP-WA*'s path", str(f["runs"]),
                            "—", "—", str(f["runs"]), "—", f"{f['meets']}/{f['runs']}", gain, length,
                            _pct(f["gain_gap"]), _pct(f["length_gap"]), _ms(f["time_s"], ".2f"), "—", "—", "—",
                            _drives(f), _ms(f["experienced_gain"]), _ms(f["tracking_rms"])))
        for p in (p for p in report.get("paper", []) if p["scenario"] == s):
            time = "—" if p["time_s"] is None else f"{p['time_s']:g} ({p['time_scope']})"
            out.append((s, f"paper: {p['title']}", "—", "—", "—", "—", "—", "—", _num(p["avg_gain"]),
                        _num(p["length"]), "—", "—", time, "—", "—", "—", "—", "—", "—"))
    return out


TABLE2_HEADER = ("scenario", "method", "site", "model", "runs", "sampling", "complete", "success: first answer",
                 "after rule re-asks", "after G rounds", "model's route", "valid", "meets G", "fallbacks", "widened",
                 "avg gain (runs meeting G)", "length (m) (runs meeting G)", "gain gap to DP-WA*",
                 "length gap to DP-WA*", "time with model calls (s)")


def model_label(t: dict) -> str:
    """A site's model; a reference site is named for what it is.

    >>> model_label({"model": "reference-optimum", "reference": True}), model_label({"model": "", "reference": False})
    ('reference (not a model): reference-optimum', '—')
    """
    if t.get("reference"):
        return f"reference (not a model): {t['model']}"
    return t["model"] or "—"


def _sampling(t: dict) -> str:
    temps = ", ".join(f"{x:g}" for x in t["temperatures"]) or "?"
    seeds = [s for s in t["seeds"] if s is not None]
    seed = "no seed" if not seeds else (f"seed {seeds[0]}" if len(set(seeds)) == 1 else
                                        f"seeds {min(seeds)}–{max(seeds)}")
    return f"T {temps}, {seed}" + ("" if t["sampled"] or t["runs"] == 1 else " (not sampled: runs may repeat)")


def _k(k: int, n: int) -> str:
    return f"{k}/{n} ({100 * k / n:.0f} %)" if n else "—"


def table2_rows(report: dict) -> list[tuple[str, ...]]:
    rows = []
    for t in report["table2"]:
        n, dp = t["runs"], t["method"] in FOCUSED
        gain, length = _gain_length(t)
        rows.append((t["scenario"], t["title"], t["site"], model_label(t), _runs(t), _sampling(t),
                     f"{t['complete']}/{n}", _k(t["success"]["first"], n), _k(t["success"]["reasked"], n),
                     _k(t["success"]["g_rounds"], n), f"{t['model_route']}/{n}", f"{t['valid']}/{n}",
                     f"{t['meets']}/{n}", str(t["fallbacks"]) if dp else "—", _widened(t["widened"]) if dp else "—",
                     gain, length, _pct(t["gain_gap"]), _pct(t["length_gap"]), _ms(t["whole_s"], ".2f")))
    for p in paper_table2():  # the paper's four models, as reference rows
        rows.append(("paper", "SCoTT", "—", p["model"], "—", "—", "—", "—", "—",
                     _num(p.get("success"), ".0%"), "—", "—", "—", "—", "—", _num(p.get("avg_gain")),
                     _num(p.get("length")), "—", "—", _num(p.get("time_s"), ".1f")))
    return rows


SUBTASK_HEADER = ("scenario", "method", "site", "model", "runs", "coarse", "focus", "refine", "G rounds",
                  "total (all calls)")


def subtask_rows(report: dict) -> list[tuple[str, ...]]:
    """Per subtask: model-call latency (s) and tokens (in + out), mean ± spread over runs."""
    def cell(u):
        if u["calls"][0] in (None, 0):
            return "—"
        return f"{_ms(u['latency_s'], '.2f')} s, {_ms(u['tokens'], '.0f')} tok"
    return [(t["scenario"], t["title"], t["site"], model_label(t), str(t["runs"]),
             *(cell(t["usage"][k]) for k in ("coarse", "focus", "refine", "g_rounds", "total")))
            for t in report["subtasks"]]


RUNS_HEADER = ("scenario", "method", "site", "run", "state", "T", "seed", "length (m)", "avg gain", "valid",
               "meets G", "complete", "model's route", "success: first / re-asks / G rounds", "fallback", "widened",
               "drive", "time (s)")


def _drive(r: dict) -> str:
    """A run's drive: 'ok', 'failed: collision (2 contacts)', 'failed: not reached (time_limit)', or '—'.

    >>> _drive({"drive": "collision", "collisions": 2}), _drive({"drive": "ok"}), _drive({"drive": None})
    ('failed: collision (2 contacts)', 'ok', '—')
    """
    d = r.get("drive")
    if d in (None, "ok"):
        return d or "—"
    n = r.get("collisions") or 0
    return f"failed: {d}" + (f" ({n} contact{'s' * (n != 1)})" if d == "collision" else "")


def runs_rows(report: dict) -> list[tuple[str, ...]]:
    out = []
    for r in report["runs"]:
        scott = r["method"] in SCOTT_METHODS
        ok = "—" if not scott else " / ".join(_yn(r["success"][k]) for k in ("first", "reasked", "g_rounds"))
        out.append((r["scenario"], r["title"], r["site"] or "—", str(r["run"]), str(r["state"]),
                    _num(r.get("temperature"), "g"), _num(r.get("seed"), "d"), _num(r["length"], ".3f"),
                    _num(r["avg_gain"], ".3f"), _yn(r["valid"]), _yn(r["meets"]),
                    _yn(r["complete"]) if scott else "—", _yn(r["model_route"]) if scott else "—", ok,
                    _yn(r.get("fallback")), "—" if r.get("widened") is None else f"×{r['widened']:g}",
                    _drive(r), _num(r["time_s"], ".2f")))
    return out


def column_parts(header, rows, width: int, keys: int = 2) -> list[list[int]]:
    """The columns of a table too wide for `width`, in parts that fit: each part repeats the first `keys`
    columns (what a row is) and takes the next columns while they fit whole — no header is cut, a header
    wraps between its words.  A column needs its longest cell, or at least its longest word; a key
    column wraps its cells beyond 24 characters.  Each column costs 3 more (padding and rule), a table 1.

    >>> column_parts(("scenario", "method", "avg gain", "length (m)"), [("path1", "A*", "0.700", "9.741")], 35)
    [[0, 1, 2], [0, 1, 3]]
    >>> column_parts(("scenario", "method", "avg gain"), [("path1", "A*", "0.700")], 200)
    [[0, 1, 2]]
    """
    need = column_widths(header, rows, keys)
    parts, part, used = [], [], 1 + sum(need[i] + 3 for i in range(keys))
    for i in range(keys, len(header)):
        if part and used + need[i] + 3 > width:
            parts.append(part)
            part, used = [], 1 + sum(need[k] + 3 for k in range(keys))
        part.append(i)
        used += need[i] + 3
    return [list(range(keys)) + p for p in parts + [part]]


def column_widths(header, rows, keys: int = 2) -> list[int]:
    """Each column's width: its longest cell (a key column's up to 24 characters), never below its
    longest word, header included (see `column_parts`).

    >>> column_widths(("scenario", "method", "avg gain (runs meeting G)"), [("path1", "DP-WA*", "0.700")])
    [8, 6, 7]
    """
    out = []
    for i, title in enumerate(header):
        cells = [r[i] for r in rows]
        word = max(len(w) for text in (title, *cells) for w in text.split() or [""])
        longest = max((len(c) for c in cells), default=0)
        out.append(max(word, min(longest, 24) if i < keys else longest))
    return out


def markdown_table(header, rows) -> str:
    """A GitHub-flavoured markdown table.

    >>> print(markdown_table(("a", "b"), [("1", "2")]))
    | a | b |
    | --- | --- |
    | 1 | 2 |
    """
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)
