"""The Markdown summary and the scaling plot of a ``make perf`` run."""

from __future__ import annotations

from pathlib import Path

from core.atomic_io import atomic_path, atomic_write_text


def _value(f: dict) -> str:
    v = f.get("value")
    return "–" if v is None else (f"{v:,.2f}" if isinstance(v, float) else str(v))


def markdown(report: dict) -> str:
    """One table row per figure: benchmark, figure, value, unit, target; with the machine
    and commit in the header."""
    m = report["machine"]
    machine = ", ".join(f"{k} {v}" for k, v in m.items()) if isinstance(m, dict) else str(m)
    lines = [f"# forcekit performance ({report['date']})", "",
             f"- commit: `{report['code_version']}`", f"- machine: {machine}", "",
             "| benchmark | figure | value | unit | target |", "|---|---|---|---|---|"]
    for f in report["figures"]:
        if "scaling" in f:
            continue
        name = f.get("name") or f.get("figure", "")
        target = f.get("target")
        lines.append(f"| {f['benchmark'][6:]} | {name} | {_value(f)} | {f.get('unit', '')} | "
                     f"{'' if target is None else target} |")
    scaling = [f for f in report["figures"] if "scaling" in f]
    if scaling:
        lines += ["", "Tracking time against work (seconds; `tracking_scaling.png`):", "",
                  "| varied | value | " + " | ".join(_stages(scaling)) + " |",
                  "|---|---|" + "---|" * len(_stages(scaling))]
        for axis in ("frames", "takes", "cameras"):
            for x in sorted({f["scaling"]["x"] for f in scaling if f["scaling"]["axis"] == axis}):
                row = {f["scaling"]["stage"]: _value(f) for f in scaling
                       if f["scaling"]["axis"] == axis and f["scaling"]["x"] == x}
                lines.append(f"| {axis} | {x} | " + " | ".join(row.get(s, "") for s in
                                                                _stages(scaling)) + " |")
    return "\n".join(lines) + "\n"


def _stages(scaling: list[dict]) -> list[str]:
    seen: list[str] = []
    for f in scaling:
        if f["scaling"]["stage"] not in seen:
            seen.append(f["scaling"]["stage"])
    return seen


def plot_scaling(figures: list[dict], path: Path) -> Path | None:
    """Seconds per tracking stage against frames, takes and cameras (one panel each)."""
    scaling = [f for f in figures if "scaling" in f]
    if not scaling:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes_names = ("frames", "takes", "cameras")
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), sharey=True)
    for ax, axis in zip(axes, axes_names, strict=True):
        for stage in _stages(scaling):
            pts = sorted((f["scaling"]["x"], f["value"]) for f in scaling
                         if f["scaling"]["axis"] == axis and f["scaling"]["stage"] == stage)
            if pts:
                ax.plot(*zip(*pts, strict=True), marker="o", label=stage,
                        linewidth=2.5 if stage == "total" else 1.2)
        ax.set_xlabel({"frames": "camera frames (one take, 2 cameras)",
                       "takes": "takes (5 s each, 2 cameras)",
                       "cameras": "cameras (one 5 s take)"}[axis])
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("seconds")
    axes[-1].legend(fontsize=8)
    fig.suptitle("forcekit tracking: time against work (--scale 0.25)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path


def write(report: dict, out: Path) -> dict[str, Path]:
    paths = {"markdown": atomic_write_text(out / "summary.md", markdown(report))}
    png = plot_scaling(report["figures"], out / "tracking_scaling.png")
    if png is not None:
        paths["plot"] = png
    return paths
