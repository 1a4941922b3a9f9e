"""Run every benchmark and write ``<out>/perf.json`` (printed too), ``<out>/summary.md``
(figure, unit, target, machine, commit) and ``<out>/tracking_scaling.png``."""

from __future__ import annotations

import argparse
import json
import os
import pkgutil
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

from core.atomic_io import atomic_write_json
from core.provenance import code_version, machine_info


def _run_isolated(mod: str) -> list[dict]:
    """Run one benchmark in a process of its own, so that the ones before it leave no
    caches, threads or child processes behind (and peak-memory readings are its own)."""
    code = (f"import json, resource, sys; from tests.perf import {mod} as m; "
            "figures = m.run(); "
            "peak = max(resource.getrusage(w).ru_maxrss for w in "
            "(resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)); "
            "sys.stdout.write('\\n@@FIGURES@@' + json.dumps([figures, peak]))")
    load = os.getloadavg()[0]
    proc = subprocess.run([sys.executable, "-c", code], check=True, stdout=subprocess.PIPE,
                          text=True)
    figures, peak_kib = json.loads(proc.stdout.rsplit("@@FIGURES@@", 1)[1])
    figures.append({"figure": f"{mod}: peak resident memory of one process (the benchmark "
                              "or its largest child)", "value": round(peak_kib / 1024),
                    "unit": "MiB"})
    figures.append({"figure": f"{mod}: load average (1 min) before / after, "
                              f"{os.cpu_count()} CPUs",
                    "value": f"{load:.2f} / {os.getloadavg()[0]:.2f}", "unit": ""})
    return figures


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.perf")
    parser.add_argument("--out", type=Path, default=Path("perf_out"))
    parser.add_argument("--only", default="", help="run only benchmarks whose name contains "
                        "this (or one of several, comma-separated)")
    parser.add_argument("--skip", default="", help="leave out benchmarks whose name contains "
                        "one of these (comma-separated)")
    args = parser.parse_args(argv)
    import tests.perf as pkg

    results, failed = [], []
    for mod in sorted(m.name for m in pkgutil.iter_modules(pkg.__path__)):
        only = [w for w in args.only.split(",") if w] or [""]
        skip = [w for w in args.skip.split(",") if w]
        if (not mod.startswith("bench_") or not any(w in mod for w in only)
                or any(w in mod for w in skip)):
            continue
        start = time.perf_counter()
        try:
            figures = _run_isolated(mod)
        except subprocess.CalledProcessError as exc:  # the others still run; exit 1
            failed.append(mod)
            figures = [{"figure": f"{mod}: FAILED (exit {exc.returncode}; its traceback "
                                  "is above)", "value": "failed", "unit": ""}]
        for f in figures:
            f.setdefault("target", None)
            f["benchmark"] = mod
        results += figures
        print(f"{mod}: {len(figures)} figure(s) in {time.perf_counter() - start:.1f} s",
              file=sys.stderr)
    report = {"code_version": code_version(), "machine": machine_info(),
              "date": datetime.now(UTC).isoformat(timespec="seconds"), "figures": results}
    atomic_write_json(args.out / "perf.json", report)
    from tests.perf.summary import write

    paths = write(report, args.out)
    print(json.dumps(report, indent=2))
    print(f"wrote {args.out / 'perf.json'}, " + ", ".join(str(p) for p in paths.values()),
          file=sys.stderr)
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
