"""FORCE import: seconds per 1000 frames for import + labelling, USD export and rendering.

Uses the release sample beside the checkout when present (4 sequences),
else a synthetic release."""

import os
import tempfile
import time
from pathlib import Path

from core.config import RunOptions
from tests.conftest import FORCE_SAMPLE

SEQUENCES = ["0630_19-1", "0630_76-2", "260923_10_1_1", "040723_10_3_1"]
RENDER_FRAMES = 120


def _release(tmp: Path) -> tuple[Path, list[str]]:
    if (FORCE_SAMPLE / "force_npz").is_dir():
        return FORCE_SAMPLE, SEQUENCES
    from tests.processing.release_builder import synthetic_sequence, write_release

    seqs = {f"syn{i}": synthetic_sequence(frames=1200, seed=i) for i in range(4)}
    ann = [(n, 1, "B", "F", 1, 10) for n in seqs]
    return write_release(tmp / "release", seqs, ann), list(seqs)


def run():
    os.environ.setdefault("FORCEKIT_CACHE", tempfile.mkdtemp())
    from processing.export_usd import export_usd
    from processing.import_force import ImportForceConfig, import_force
    from processing.render import RenderConfig, Renderer
    from processing.sequence import load_sequence

    tmp = Path(tempfile.mkdtemp())
    release, names = _release(tmp)
    from core.body.standin import load_standin

    load_standin()  # build the cache outside the timing
    cfg = ImportForceConfig(release=release, out=tmp / "out", model="standin", only=names,
                            run=RunOptions(progress=False))
    t = time.perf_counter()
    res = import_force(cfg)
    import_s = time.perf_counter() - t
    paths = res["assemble"].outputs
    frames = sum(load_sequence(p).frames for p in paths)
    t = time.perf_counter()
    for p in paths:
        export_usd(p, tmp / "usd" / f"{p.stem}.usdc")
    usd_s = time.perf_counter() - t
    seq = load_sequence(paths[0])
    rcfg = RenderConfig(sequence=seq.path, out=tmp / "r.mp4")
    renderer = Renderer(seq, rcfg)
    t = time.perf_counter()
    for f in range(min(RENDER_FRAMES, seq.frames)):
        renderer.frame(f)
    render_s = time.perf_counter() - t
    rendered = min(RENDER_FRAMES, seq.frames)
    src = "FORCE sample" if release == FORCE_SAMPLE else "synthetic release"
    return [
        {"figure": f"import + labelling, 1 worker ({len(paths)} {src} sequences, "
                   f"{frames} frames)", "value": round(1000 * import_s / frames, 2),
         "unit": "s / 1000 frames"},
        {"figure": "USD export (UsdSkel + object + label attributes)",
         "value": round(1000 * usd_s / frames, 2), "unit": "s / 1000 frames"},
        {"figure": f"render {rcfg.width}x{rcfg.height} (raycasting, without encoding)",
         "value": round(1000 * render_s / rendered, 2), "unit": "s / 1000 frames"},
    ]
