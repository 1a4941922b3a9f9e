"""Reports from score JSONs: tables in the layout of the FORCE paper's Table 1
(offline: MPJPE, non-collision, foot slide, diversity) and Table 2 (online:
success, execution time, non-collision, foot slide), Markdown and HTML, with
the dataset's own values as a reference row, per-action and per-mass
breakdowns, and a plot."""

from __future__ import annotations

import html
import io
from pathlib import Path

from core.atomic_io import atomic_write_bytes, atomic_write_text

OFFLINE_COLUMNS = (("mpjpe_cm", "MPJPE (cm) ↓"),
                   ("mpjpe_root_relative_cm", "root-rel. MPJPE (cm) ↓"),
                   ("non_collision_pct", "Non-collision (%) ↑"),
                   ("penetration_cm", "Penetration (cm) ↓"), ("foot_slide_cm", "Foot slide (cm) ↓"),
                   ("diversity", "Diversity (m) →"), ("force_feasibility_pct", "Force feas. (%) ↑"),
                   ("com_resistance_r", "CoM–resistance r"))
ONLINE_COLUMNS = (("success_rate_pct", "Success (%) ↑"), ("execution_time_s", "Exec. time (s) ↓"),
                  ("non_collision_pct", "Non-collision (%) ↑"),
                  ("foot_slide_cm", "Foot slide (cm) ↓"), ("force_feasibility_pct",
                                                          "Force feas. (%) ↑"))


def _fmt(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.3f}" if abs(v) < 1 else f"{v:.2f}"
    return str(v)


def tables(scores: list[dict]) -> list[tuple[str, list[str], list[list[str]]]]:
    """(title, header, rows) of every table the reports show."""
    out = []
    off = [s for s in scores if s["protocol"] == "offline"]
    on = [s for s in scores if s["protocol"] == "online"]
    if off:
        header = ["Method"] + [c[1] for c in OFFLINE_COLUMNS]
        rows = [[s["method"]] + [_fmt(s.get(k)) for k, _ in OFFLINE_COLUMNS] for s in off]
        data = off[0]["dataset"]
        rows.append(["Data (ground truth)"] + [_fmt(data.get(k)) if k in data else "–"
                                               for k, _ in OFFLINE_COLUMNS])
        out.append(("Table 1 — offline protocol (test split)", header, rows))
    if on:
        header = ["Method"] + [c[1] for c in ONLINE_COLUMNS]
        rows = [[s["method"]] + [_fmt(s.get(k)) for k, _ in ONLINE_COLUMNS] for s in on]
        out.append(("Table 2 — online protocol (120 trials)", header, rows))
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


def plot(scores: list[dict], out: Path) -> Path | None:
    """Bar chart of the main figure per action and per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    width = 0.8 / max(1, len(scores))
    drawn = False
    for i, s in enumerate(scores):
        key = "mpjpe_cm" if s["protocol"] == "offline" else "success"
        groups = s.get("per_action") or {}
        names = list(groups)
        vals = [groups[g][key] if groups[g][key] is not None else 0.0 for g in names]
        if s["protocol"] == "online":
            vals = [100 * v for v in vals]
        ax.bar([k + i * width for k in range(len(names))], vals, width,
               label=f"{s['method']} ({s['protocol']})")
        ax.set_xticks([k + 0.4 - width / 2 for k in range(len(names))], names)
        drawn = True
    if not drawn:
        plt.close(fig)
        return None
    ax.set_ylabel("MPJPE (cm) offline / success (%) online")
    ax.legend(fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return atomic_write_bytes(out, buf.getvalue())


def write_reports(scores: list[dict], folder: str | Path) -> dict[str, Path]:
    folder = Path(folder)
    png = plot(scores, folder / "report.png")
    return {"markdown": atomic_write_text(folder / "report.md", markdown(scores)),
            "html": atomic_write_text(folder / "report.html",
                                      html_report(scores, png.name if png else None)),
            **({"plot": png} if png else {})}
