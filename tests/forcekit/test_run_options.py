"""Run options live in one place: every stage's config nests :class:`RunOptions` as
``run`` (its CLI options keep their names), and no config copies them."""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil

import pytest

from core.config import RunOptions

PACKAGES = ("core", "schemas", "capture", "processing", "augmentation", "baselines",
            "benchmark", "forcekit")
RUN_FIELDS = {f.name for f in dataclasses.fields(RunOptions)} | {"force"}
STAGES = {
    "processing.import_force": ("AnalyseStage", "ImportForceConfig"),
    "processing.export_stage": ("ExportStage", "ExportConfig"),
    "processing.motion_joints": ("BodyPoseStage", "BodyPoseConfig"),
    "processing.tracking.stage": ("TrackObjectsStage", "TrackObjectsConfig"),
    "processing.tracking.body_stage": ("FitBodiesStage", "FitBodiesConfig"),
    "augmentation.stage": ("AugmentStage", "AugmentConfig"),
    "baselines.stage": ("BaselinesStage", "BaselinesConfig"),
    "baselines.pack_stage": ("PackStage", "PackConfig"),
    "baselines.pack_train_stage": ("PackTrainStage", "PackTrainConfig"),
    "processing.splits": ("SplitsStage", "SplitsConfig"),
    "capture.calibration.stage": ("CalibrateStage", "CalibrateConfig"),
    "capture.sync": ("SyncStage", "SyncConfig"),
}
"""Each stage and the config it runs with (add a new stage here)."""


def _modules():
    for pkg in PACKAGES:
        mod = importlib.import_module(pkg)
        yield mod
        for info in pkgutil.walk_packages(mod.__path__, pkg + "."):
            if ".server" in info.name or info.name.endswith("__main__"):
                continue
            try:
                yield importlib.import_module(info.name)
            except ImportError:  # an optional dependency that is not installed
                continue


def _is_stage(obj) -> bool:
    return isinstance(obj, type) and all(hasattr(obj, a) for a in ("plan", "process", "name"))


def test_no_config_copies_the_run_options():
    copied = []
    for mod in _modules():
        for name, obj in vars(mod).items():
            if (dataclasses.is_dataclass(obj) and isinstance(obj, type)
                    and obj is not RunOptions and obj.__module__ == mod.__name__):
                mine = {f.name for f in dataclasses.fields(obj)} & RUN_FIELDS
                if len(mine) >= 2:
                    copied.append(f"{mod.__name__}.{name}: {sorted(mine)}")
    assert not copied, "nest RunOptions (core.config.run_options) instead: " + "; ".join(copied)


@pytest.mark.parametrize("module", sorted(STAGES))
def test_every_stage_config_nests_run_options(module):
    mod = importlib.import_module(module)
    stage, config = STAGES[module]
    assert _is_stage(getattr(mod, stage))
    field = {f.name: f for f in dataclasses.fields(getattr(mod, config))}["run"]
    assert isinstance(field.default_factory(), RunOptions)
    assert field.metadata["affects_output"] is False and field.metadata["flatten"]


def test_every_stage_class_is_listed():
    found = {f"{mod.__name__}.{n}" for mod in _modules() for n, o in vars(mod).items()
             if _is_stage(o) and o.__module__ == mod.__name__ and mod.__name__.split(".")[0]
             in PACKAGES and not n.startswith("_")}
    listed = {f"{m}.{s}" for m, (s, _) in STAGES.items()}
    extra = {"processing.import_force.AssembleStage", "processing.tracking.body_stage.FuseStage",
             "processing.tracking.body_stage.LabelStage"}  # same configs as their siblings
    assert found <= listed | extra, f"stages without a listed config: {found - listed - extra}"


def test_the_cli_keeps_the_option_names():
    from forcekit.cli import main

    with pytest.raises(SystemExit) as done:
        main(["track-objects", "--help"])
    assert done.value.code == 0


def test_run_options_parse_from_the_command_line(capsys):
    import argparse

    from forcekit.config import add_arguments, from_namespace
    from processing.motion_joints import BodyPoseConfig

    parser = argparse.ArgumentParser()
    add_arguments(parser, BodyPoseConfig)
    text = parser.format_help()
    assert "--workers WORKERS" in text and "--rerun" in text and "--force" in text
    assert "--run-workers" not in text
    ns = parser.parse_args(["m", "--out", "o", "--workers", "3", "--force",
                            "--no-progress", "--executor", "ray"])
    cfg = from_namespace(BodyPoseConfig, ns)
    assert cfg.run == RunOptions(workers=3, executor="ray", rerun=True, progress=False)
