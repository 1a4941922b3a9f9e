"""The Ray executor: the same stage on a local Ray instance (2 CPUs) gives the local
executor's outputs byte for byte, and reports failures the same way."""

from __future__ import annotations

import dataclasses

import pytest

from core.config import RunOptions
from core.errors import ConfigError, StageError
from core.runner import run_stage
from processing.motion_joints import BodyPoseConfig, BodyPoseStage
from tests.processing.release_builder import synthetic_sequence, write_release


def _files(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and ".forcekit" not in p.parts}


@pytest.mark.slow
def test_ray_outputs_equal_the_local_executor_byte_for_byte(tmp_path):
    from tests.conftest import need

    need("ray")
    seqs = {f"s{i}": synthetic_sequence(frames=120, lift_at=1.0, seed=i) for i in range(3)}
    release = write_release(tmp_path / "release", seqs,
                            [(n, 1, "B", "F", 1, 0) for n in seqs])
    local = BodyPoseConfig(motion=release / "force_npz", out=tmp_path / "local",
                           model="standin", run=RunOptions(progress=False))
    on_ray = dataclasses.replace(local, out=tmp_path / "ray",
                                 run=RunOptions(executor="ray", workers=2, progress=False))
    a = run_stage(BodyPoseStage(), local)
    b = run_stage(BodyPoseStage(), on_ray)
    assert len(a.ran) == len(b.ran) == 3
    fa, fb = _files(local.out), _files(on_ray.out)
    assert sorted(fa) == sorted(fb) and len(fa) >= 3
    for name in fa:
        assert fa[name] == fb[name], name
    # the stamps written by the Ray run make a local rerun skip every item
    again = run_stage(BodyPoseStage(), dataclasses.replace(on_ray,
                                                           run=RunOptions(progress=False)))
    assert len(again.skipped) == 3 and not again.ran
    # a failing item is reported, naming it, as with the local executor
    (release / "force_npz" / "s1.npz").write_bytes(b"not an npz")
    with pytest.raises(StageError, match="s1"):
        run_stage(BodyPoseStage(), dataclasses.replace(on_ray, out=tmp_path / "ray2"))


def test_an_unknown_executor_is_refused(tmp_path):
    cfg = BodyPoseConfig(motion=tmp_path, out=tmp_path / "o", run=RunOptions(executor="dask"))
    with pytest.raises(ConfigError, match="executor 'dask'"):
        run_stage(BodyPoseStage(), cfg)
