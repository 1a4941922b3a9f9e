"""Reports from score JSONs: tables in the layout of the FORCE paper's Table 1
(offline: MPJPE, non-collision, foot slide, diversity) and Table 2 (online:
success, execution time, non-collision, foot slide), Markdown and HTML, with
the dataset's own values as a reference row, per-action and per-mass
breakdowns, and a plot."""

from __future__ import annotations

import html
import io
from pathlib import Path

from benchmark import registry
from core.atomic_io import atomic_write_bytes, atomic_write_text


def columns(protocol: str) -> tuple[tuple[str, str], ...]:
    """(key, header) of the protocol's metrics, from :mod:`benchmark.registry`."""
    return tuple((m.key, f"{m.header} {m.arrow}".strip())
                 for m in registry.for_protocol(protocol))


def _fmt(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.3f}" if abs(v) < 1 else f"{v:.2f}"
    return str(v)


def _cell(score: dict, key: str) -> str:
    """The figure with its 95 % interval when there is one."""
    ci = score.get(f"{key}_ci95")
    v = _fmt(score.get(key))
    return v if not ci or score.get(key) is None else f"{v} [{_fmt(ci[0])}, {_fmt(ci[1])}]"


def tables(scores: list[dict]) -> list[tuple[str, list[str], list[list[str]]]]:
    """(title, header, rows) of every table the reports show."""
    out = []
    for protocol, title in (
            ("offline", "Table 1 — offline protocol (test split; 95 % bootstrap intervals)"),
            ("online", "Table 2 — online protocol (120 trials; 95 % bootstrap intervals)")):
        sel = [s for s in scores if s["protocol"] == protocol]
        if not sel:
            continue
        cols = columns(protocol)
        rows = [[s["method"]] + [_cell(s, k) for k, _ in cols] for s in sel]
        data = sel[0].get("dataset") or {}
        rows.append(["Data (ground truth)"] + [_fmt(data.get(k)) if k in data else "–"
                                               for k, _ in cols])
        out.append((title, ["Method"] + [c[1] for c in cols], rows))
    for s in scores:
        for key, title in (("per_action", "per action"), ("per_mass", "per added mass (kg)")):
            groups = s.get(key) or {}
            if not groups:
                continue
            fields = [f for f in next(iter(groups.values())) if f != "n"]
            header = [title, "n"] + fields
            rows = [[g, str(v["n"])] + [_fmt(v[f]) for f in fields] for g, v in groups.items()]
            out.append((f"{s['method']} ({s['protocol']}) — {title}", header, rows))
    return out


def markdown(scores: list[dict]) -> str:
    parts = ["# Benchmark report", ""]
    for title, header, rows in tables(scores):
        parts += [f"## {title}", "", "| " + " | ".join(header) + " |",
                  "|" + "---|" * len(header)]
        parts += ["| " + " | ".join(r) + " |" for r in rows]
        parts.append("")
    return "\n".join(parts)


def html_report(scores: list[dict], plot_name: str | None = None) -> str:
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>Benchmark report</title>",
             "<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse;"
             "margin-bottom:2em}td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}"
             "th:first-child,td:first-child{text-align:left}</style></head><body>",
             "<h1>Benchmark report</h1>"]
    for title, header, rows in tables(scores):
        parts.append(f"<h2>{html.escape(title)}</h2><table><tr>"
                     + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>")
        for r in rows:
            parts.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>")
        parts.append("</table>")
    if plot_name:
        parts.append(f"<img src='{html.escape(plot_name)}' alt='per-action figures'>")
    parts.append("</body></html>")
    return "\n".join(parts)


PANELS = (("offline", "mpjpe_cm", "offline: MPJPE (cm, lower is better)"),
          ("online", "success_rate_pct", "online: success (%, higher is better)"))
"""One panel per protocol, each in its own unit."""


def plot(scores: list[dict], out: Path) -> Path | None:
    """:func:`figure` as a PNG at ``out`` (None when there is nothing to draw)."""
    import matplotlib.pyplot as plt

    fig = figure(scores)
    if fig is None:
        return None
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return atomic_write_bytes(out, buf.getvalue())


def figure(scores: list[dict]):
    """The main figure per action and per method: a panel per protocol (MPJPE in cm
    offline, success in % online), the actions every method of that protocol was scored
    on side by side (a method without a figure for an action leaves its bar out, not
    the group), each bar labelled with its value, the legend below the panels. A
    matplotlib figure, or None."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = []
    for protocol, key, title in PANELS:
        rows = [s for s in scores if s["protocol"] == protocol and s.get("per_action")]
        actions = sorted({a for s in rows for a in s["per_action"]})
        if rows and actions:
            panels.append((rows, actions, key, title))
    if not panels:
        return None
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4), squeeze=False)
    handles = {}
    for ax, (rows, actions, key, title) in zip(axes[0], panels, strict=True):
        width = 0.8 / len(rows)
        for i, s in enumerate(rows):
            xs = [k + (i - (len(rows) - 1) / 2) * width for k, a in enumerate(actions)
                  if (s["per_action"].get(a) or {}).get(key) is not None]
            vals = [s["per_action"][a][key] for a in actions
                    if (s["per_action"].get(a) or {}).get(key) is not None]
            bars = ax.bar(xs, vals, width, color=f"C{_method_index(scores, s['method'])}")
            ax.bar_label(bars, fmt="%.1f", fontsize=7)  # a zero shows as 0.0, not as nothing
            handles.setdefault(s["method"], bars)
        ax.set_xticks(range(len(actions)), actions, rotation=20, ha="right")
        ax.set_title(title, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle("Benchmark per action")
    fig.legend(list(handles.values()), list(handles), loc="upper center",
               bbox_to_anchor=(0.5, 0.0), ncol=min(4, len(handles)), fontsize=8, frameon=False)
    return fig


def _method_index(scores: list[dict], method: str) -> int:
    """The same colour for a method in every panel."""
    return list(dict.fromkeys(s["method"] for s in scores)).index(method) % 10


def write_reports(scores: list[dict], folder: str | Path) -> dict[str, Path]:
    folder = Path(folder)
    png = plot(scores, folder / "report.png")
    return {"markdown": atomic_write_text(folder / "report.md", markdown(scores)),
            "html": atomic_write_text(folder / "report.html",
                                      html_report(scores, png.name if png else None)),
            **({"plot": png} if png else {})}
