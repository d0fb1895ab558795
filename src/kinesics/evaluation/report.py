"""Write an evaluation report: ``report.json`` (every figure) and ``report.html`` (with plots).

Plots are drawn with matplotlib's Agg backend and embedded in the HTML as base64 PNGs, so the
report is one self-contained file. Both files are written atomically.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from kinesics.errors import KinesicsError
from kinesics.fileio import atomic_write, clean_json

__all__ = ["KEY_FIGURES", "format_table", "write_report"]

#: Figures of the compact table and the comparison plot, in order.
KEY_FIGURES = ("posture_bacc", "posture_share", "posture_chance", "nod_f1", "lag_s",
               "style_lag_s", "mi_excess_bits",
               "code_jsd_bits", "speed_w1_rel", "jerk_ratio", "transition_ratio")

_COLOURS = {"real": "#555555", "value": "#1f77b4", "greedy": "#ff7f0e", "random": "#2ca02c"}


def _num(x: Any, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}"


def format_table(report: dict[str, Any], figures: tuple[str, ...] = KEY_FIGURES) -> str:
    """A compact text table: one row per policy (and ``real``), mean +- std of key figures."""
    rows = report["rows"]
    fig = report["figures"]
    names = [f for f in figures if any(fig[r][f]["n"] for r in rows)]
    width = max(12, *(len(n) for n in names))
    head = "row".ljust(8) + "".join(n.rjust(width + 2) for n in names)
    lines = [head]
    for r in rows:
        cells = []
        for n in names:
            s = fig[r][n]
            cells.append(("-" if s["mean"] is None else
                          f"{s['mean']:.3f}+-{s['std']:.3f}").rjust(width + 2))
        lines.append(r.ljust(8) + "".join(cells))
    lines.append(f"(mean +- std over {report['n_folds']} {report['spread_over']}; "
                 f"{report['n_seeds']} seeds per policy)")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- plots
def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _timeline_png(ex: dict[str, Any]) -> str | None:
    """Voice features, combinations, the answer's and generated postures, nods over time."""
    if not ex or "features" not in ex:
        return None
    plt = _plt()
    fps = float(ex["fps"])
    pols = list(ex.get("policies", {}))
    has_ans = "answer_posture" in ex
    n = 2 + (1 if has_ans else 0) + len(pols)
    fig, axes = plt.subplots(n, 1, figsize=(11, 1.5 * n + 0.6), sharex=True)
    axes = np.atleast_1d(axes)
    T = len(ex["combinations"])
    t = np.arange(T) / fps
    ax = axes[0]
    for name, vals, th in zip(ex["feature_names"], ex["features"], ex["thresholds"],
                              strict=True):
        v = np.asarray(vals, dtype=float)
        mu, sd = float(np.nanmean(v)), float(np.nanstd(v)) or 1.0
        line, = ax.plot(t, (v - mu) / sd, lw=0.9, label=name)
        for x in th:
            ax.axhline((x - mu) / sd, color=line.get_color(), ls=":", lw=0.8)
    ax.set_ylabel("feature (z)")
    ax.legend(loc="upper right", fontsize=7, ncol=3)
    ax.set_title(f"held-out take {ex['take']}: voice features (dotted: thresholds), "
                 "combinations and postures", fontsize=9)
    axes[1].step(t, ex["combinations"], where="post", color="k", lw=0.9)
    axes[1].set_ylabel("combination")
    k = 2
    truth = np.asarray(ex.get("answer_posture", []))
    ans_nods = ex.get("answer_nods", [])

    def posture_axis(a, states, label, colour, nods):
        if len(truth):
            a.step(t, truth, where="post", color="#bbbbbb", lw=3, label="answer")
        a.step(t, states, where="post", color=colour, lw=1.1, label=label)
        for x in ans_nods:
            a.axvline(x, color="#999999", lw=0.6, ls="--")
        if len(nods):
            a.plot(nods, np.full(len(nods), 1.35), "v", color=colour, ms=5)
        a.set_ylim(-1.5, 1.6)
        a.set_yticks([-1, 0, 1])
        a.set_ylabel(label, fontsize=8)

    if has_ans:
        posture_axis(axes[k], ex.get("real_posture", truth), "real", _COLOURS["real"],
                     ex.get("real_nods", []))
        k += 1
    for p in pols:
        posture_axis(axes[k], ex["policies"][p]["posture"], p, _COLOURS.get(p, "C4"),
                     ex["policies"][p]["nods"])
        k += 1
    axes[-1].set_xlabel("time (s); grey: answer posture, dashed: answer nods, "
                        "triangles: detected nods")
    return _png(fig)


def _mi_png(report: dict[str, Any]) -> str:
    plt = _plt()
    rows = report["rows"]
    fig, ax = plt.subplots(figsize=(6, 3))
    x = np.arange(len(rows))
    mi = [report["figures"][r]["mi_bits"]["mean"] or 0.0 for r in rows]
    ch = [report["figures"][r]["mi_chance_bits"]["mean"] or 0.0 for r in rows]
    err = [report["figures"][r]["mi_bits"]["std"] or 0.0 for r in rows]
    ax.bar(x - 0.2, mi, 0.4, yerr=err, color=[_COLOURS.get(r, "C4") for r in rows],
           label="MI", capsize=3)
    ax.bar(x + 0.2, ch, 0.4, color="#dddddd", edgecolor="k", hatch="//", label="chance")
    ax.set_xticks(x, rows)
    ax.set_ylabel("bits")
    ax.set_title("I(voice features; motion codes) vs circular-shift chance", fontsize=9)
    ax.legend(fontsize=8)
    return _png(fig)


def _bars_png(report: dict[str, Any]) -> str:
    plt = _plt()
    rows = report["rows"]
    names = [f for f in KEY_FIGURES if f != "posture_chance"
             and any(report["figures"][r][f]["n"] for r in rows)]
    ncol = 4
    nrow = max(1, math.ceil(len(names) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.0 * ncol, 2.5 * nrow))
    axes = np.atleast_1d(axes).ravel()
    for ax, name in zip(axes, names, strict=False):
        x = np.arange(len(rows))
        s = [report["figures"][r][name] for r in rows]
        mean = np.array([np.nan if v["mean"] is None else v["mean"] for v in s])
        std = np.array([0.0 if v["std"] is None else v["std"] for v in s])
        lo = np.array([np.nan if v["min"] is None else v["min"] for v in s])
        hi = np.array([np.nan if v["max"] is None else v["max"] for v in s])
        ax.bar(x, np.nan_to_num(mean), yerr=std, capsize=3,
               color=[_COLOURS.get(r, "C4") for r in rows])
        ax.plot(x, lo, "k_", ms=10)
        ax.plot(x, hi, "k_", ms=10)
        if name == "posture_share":
            ch = [report["figures"][r]["posture_chance"]["mean"] for r in rows]
            ax.plot(x, [np.nan if c is None else c for c in ch], "kx", label="chance")
            ax.legend(fontsize=7)
        ax.set_xticks(x, rows, fontsize=7)
        ax.set_title(name, fontsize=9)
    for ax in axes[len(names):]:
        ax.axis("off")
    fig.suptitle(f"per-policy figures: bar = mean, error bar = std, ticks = min/max over "
                 f"{report['n_folds']} {report['spread_over']}", fontsize=9)
    fig.tight_layout()
    return _png(fig)


# ----------------------------------------------------------------------------- html
def _figure_table(report: dict[str, Any]) -> str:
    rows = report["rows"]
    desc = report.get("figure_descriptions", {})
    out = ["<table><tr><th>figure</th>" + "".join(f"<th>{html.escape(r)}</th>" for r in rows)
           + "<th>meaning</th></tr>"]
    for name in report["figures"][rows[0]]:
        cells = []
        if not any(report["figures"][r][name]["n"] for r in rows):
            continue
        for r in rows:
            s = report["figures"][r][name]
            cells.append("<td>-</td>" if s["mean"] is None else
                         f"<td>{s['mean']:.3f} &plusmn; {s['std']:.3f}<br><small>"
                         f"[{s['min']:.3f}, {s['max']:.3f}]</small></td>")
        d = desc.get(name, {})
        out.append(f"<tr><td>{html.escape(name)}</td>{''.join(cells)}<td><small>"
                   f"{html.escape(d.get('group', ''))}: {html.escape(d.get('description', ''))}"
                   "</small></td></tr>")
    out.append("</table>")
    return "\n".join(out)


def _mi_table(report: dict[str, Any]) -> str:
    folds = report.get("folds") or []
    info = next((f["model"] for f in folds if f.get("model")), None)
    if not info or "mi_table" not in info:
        return "<p>no quantizer table</p>"
    mt = info["mi_table"]
    out = ["<table><tr><th>voice dimension</th><th>threshold(s)</th><th>MI (bits)</th>"
           "<th>chance mean</th><th>chance p95</th><th>above chance</th><th>selected</th></tr>"]
    for d in mt.get("dimensions", []):
        out.append("<tr>" + "".join(f"<td>{html.escape(str(v))}</td>" for v in (
            d["name"], ", ".join(f"{x:.4g}" for x in d["thresholds"]), _num(d["mi_bits"], 4),
            _num(d["chance_mean_bits"], 4), _num(d["chance_p95_bits"], 4),
            d["above_chance"], d["selected"])) + "</tr>")
    sel = mt.get("selection", {})
    out.append("</table>")
    out.append(f"<p>selection ({html.escape(str(sel.get('kind')))}): "
               f"{html.escape(', '.join(sel.get('names', [])))}; joint MI "
               f"{_num(sel.get('joint_mi_bits'), 4)} bits vs chance "
               f"{_num(sel.get('joint_chance_mean_bits'), 4)}; motion-code entropy "
               f"{_num(mt.get('code_entropy_bits'), 3)} bits (first fold's model).</p>")
    return "\n".join(out)


def _bars_table(report: dict[str, Any]) -> str:
    out = ["<table><tr><th>bar</th><th>measured</th><th>pass</th></tr>"]
    for name, b in report.get("bars", {}).items():
        val = _num(b.get("value"))
        if "chance" in b:
            val += f" (chance {_num(b.get('chance'))})"
        ok = {True: "yes", False: "no", None: "-"}[b.get("pass")]
        out.append(f"<tr><td>{html.escape(name)}</td><td>{val}</td><td>{ok}</td></tr>")
    out.append("</table>")
    return "\n".join(out)


def _folds_table(report: dict[str, Any]) -> str:
    rows = report["rows"]
    out = ["<table><tr><th>fold</th><th>held out</th>" + "".join(
        f"<th>{html.escape(r)} posture / nod F1</th>" for r in rows) + "<th>features</th></tr>"]
    for f in report.get("folds", []):
        cells = []
        for r in rows:
            g = f["figures"].get(r, {})
            cells.append(f"<td>{_num(g.get('posture_share'))} / {_num(g.get('nod_f1'))}</td>")
        feats = ", ".join(x["name"] for x in (f.get("model") or {}).get("features", []))
        out.append(f"<tr><td>{f['fold']}</td><td>{html.escape(', '.join(f['test']))}</td>"
                   f"{''.join(cells)}<td>{html.escape(feats)}</td></tr>")
    out.append("</table>")
    return "\n".join(out)


_CSS = ("body{font-family:sans-serif;max-width:1200px;margin:1em auto;color:#222}"
        "table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #ccc;"
        "padding:3px 6px;font-size:13px;vertical-align:top}th{background:#f0f0f0}"
        "img{max-width:100%}pre{background:#f6f6f6;padding:6px;font-size:12px}")


def render_html(report: dict[str, Any]) -> str:
    """The report as one self-contained HTML page (plots as embedded PNGs)."""
    imgs = []
    tl = _timeline_png(report.get("example") or {})
    if tl:
        imgs.append(("Features and chosen states over time", tl))
    imgs.append(("Mutual information with chance baselines", _mi_png(report)))
    imgs.append(("Per-policy comparison", _bars_png(report)))
    title = f"kinesics evaluation: {html.escape(str(report.get('capture', '')))}"
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{title}</title>"
             f"<style>{_CSS}</style></head><body><h1>{title}</h1>",
             f"<p>takes: {html.escape(', '.join(report.get('takes', [])))}; known answer: "
             f"{report.get('has_answer')}; {report['n_folds']} {report['spread_over']}; "
             f"policies {', '.join(report['policies'])}; {report['n_seeds']} seeds each; "
             f"{_num(report.get('seconds'), 1)} s.</p>",
             "<p>Row <b>real</b>: responsiveness figures of the held-out real motion itself "
             "(the ceiling); distance figures (code JSD, speed W1, jerk ratio) of the training "
             "takes' real motion against the held-out take (the floor two real takes "
             "reach).</p>",
             "<h2>Bars</h2>", _bars_table(report),
             "<h2>Figures</h2>", "<p>mean &plusmn; std [min, max]</p>", _figure_table(report)]
    for name, png in imgs:
        parts.append(f"<h2>{html.escape(name)}</h2><img alt='{html.escape(name)}' "
                     f"src='data:image/png;base64,{png}'>")
        if name.startswith("Mutual"):
            parts.append(_mi_table(report))
    diag = report.get("diagnosis")
    if diag:
        parts.append("<h2>Ceilings per step (diagnosis)</h2><p>posture share (or bits) each "
                     "step allows when the steps before it are replaced by oracles; see "
                     "kinesics.evaluation.diagnose.</p><table><tr><th>ceiling</th><th>mean "
                     "&plusmn; std [min, max]</th></tr>")
        for name, s in diag.get("figures", {}).items():
            if s.get("mean") is not None:
                parts.append(f"<tr><td>{html.escape(name)}</td><td>{s['mean']:.3f} &plusmn; "
                             f"{s['std']:.3f} [{s['min']:.3f}, {s['max']:.3f}]</td></tr>")
        parts.append("</table>")
    parts += ["<h2>Folds</h2>", _folds_table(report),
              "<h2>Settings and versions</h2><pre>" + html.escape(json.dumps(
                  clean_json({"settings": report.get("settings"),
                              "versions": report.get("versions"),
                              "seed": report.get("seed")}), indent=1)) + "</pre>",
              "</body></html>"]
    return "\n".join(parts)


def write_report(report: dict[str, Any], out_dir: str | os.PathLike) -> dict[str, Path]:
    """Write ``report.json`` and ``report.html`` into ``out_dir`` (created if missing).

    Returns
    -------
    dict
        ``{"json": path, "html": path}``.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise KinesicsError(f"cannot write the report into {out}: it is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    text = json.dumps(clean_json(report), indent=1, allow_nan=False)
    page = render_html(report)
    jp, hp = out / "report.json", out / "report.html"
    with atomic_write(jp, "w", encoding="utf-8") as fh:
        fh.write(text)
    with atomic_write(hp, "w", encoding="utf-8") as fh:
        fh.write(page)
    return {"json": jp, "html": hp}
