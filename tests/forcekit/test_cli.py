"""The forcekit command line: generated options, validate's messages and exit codes."""

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import pytest

from core.config import option
from forcekit.cli import Command, build_parser, main
from forcekit.config import from_namespace
from tests.conftest import REPO, processed_arrays


def _forcekit(*args):
    return subprocess.run([sys.executable, "-m", "forcekit", *args], cwd=REPO,
                          capture_output=True, text=True, check=False)


def test_validate_prints_key_expected_actual_and_fails(tmp_path):
    arrays = processed_arrays()
    arrays["joints"] = np.zeros((12, 24, 3), np.float32)
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    res = _forcekit("validate", str(path))
    assert res.returncode == 1
    assert "key 'joints'" in res.stdout and "(T, 22, 3)" in res.stdout
    assert "(12, 24, 3)" in res.stdout and str(path) in res.stdout
    good = tmp_path / "good.npz"
    np.savez(good, **processed_arrays())
    res = _forcekit("validate", str(good))
    assert res.returncode == 0 and "valid processed" in res.stdout
    res = _forcekit("validate", str(path), "--json")
    doc = json.loads(res.stdout)
    assert doc["valid"] is False and doc["errors"][0]["key"] == "joints"


def test_body_info_json():
    res = _forcekit("body", "info", "--json")
    assert res.returncode == 0, res.stderr
    info = json.loads(res.stdout)
    assert info["joints"] == 52 and 1.6 <= info["height_m"] <= 1.9
    assert abs(sum(r["fraction"] for r in info["mass_split"].values()) - 1) < 1e-3
    assert len(info["hash"]) == 16


def test_errors_become_messages_and_exit_codes(tmp_path, capsys):
    assert main(["body", "pose", str(tmp_path / "missing"), "--out", str(tmp_path)]) == 2
    assert "no such motion file or folder" in capsys.readouterr().err


@dataclass
class _Cfg:
    path: Path = option(help="a path", positional=True)
    count: int = option(help="required count")
    mode: Literal["a", "b"] = option("a", "a mode")
    ratio: float = option(0.5, "a ratio")
    flag: bool = option(False, "a flag")
    names: list[str] = option(default_factory=lambda: ["x"], help="names")


def test_options_are_generated_from_dataclasses(capsys):
    cmd = Command(("group", "thing"), _Cfg, lambda c: 0, "help")
    parser = build_parser([cmd])
    ns = parser.parse_args(["group", "thing", "p", "--count", "3", "--mode", "b", "--flag",
                            "--names", "u", "v"])
    assert from_namespace(_Cfg, ns) == _Cfg(Path("p"), 3, "b", 0.5, True, ["u", "v"])
    assert from_namespace(_Cfg, parser.parse_args(["group", "thing", "p", "--count", "1"])) == \
        _Cfg(Path("p"), 1)
    for bad in (["p", "--count", "3", "--mode", "c"], ["p"], ["p", "--count", "x"]):
        with pytest.raises(SystemExit):
            parser.parse_args(["group", "thing", *bad])
    with pytest.raises(SystemExit):
        parser.parse_args(["group", "thing", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "a ratio (default: 0.5)" in text and "{a,b}" in text and "--no-flag" in text


def test_help_lists_commands():
    res = _forcekit("--help")
    assert res.returncode == 0
    for word in ("body", "validate", "demo", "score", "compare"):
        assert word in res.stdout


def test_every_command_help_renders():
    """argparse %-formats help texts: a '%' in an option's help must not break --help."""
    parser = build_parser()
    sub = next(a for a in parser._actions if a.choices and isinstance(a.choices, dict))
    stack = list(sub.choices.values())
    seen = 0
    while stack:
        p = stack.pop()
        p.format_help()
        seen += 1
        for a in p._actions:
            if a.choices and isinstance(a.choices, dict):
                stack.extend(a.choices.values())
    assert seen > 20


@dataclass
class _Inner:
    """inner options"""

    on_m: float = option(0.05, "threshold")


@dataclass
class _Outer:
    name: str = option("x", "a name")
    inner: _Inner = option(default_factory=_Inner, help="nested")


def test_nested_config_dataclasses_get_prefixed_options():
    parser = build_parser([Command(("outer",), _Outer, lambda c: 0, "help")])
    cfg = from_namespace(_Outer, parser.parse_args(["outer", "--inner-on-m", "0.1"]))
    assert cfg == _Outer("x", _Inner(0.1))
    from core.config import to_dict

    assert to_dict(cfg) == {"name": "x", "inner": {"on_m": 0.1}}


@dataclass
class _Tuned:
    inner: _Inner = option(default_factory=lambda: _Inner(0.5), help="nested, tuned")


def test_a_nested_default_factory_sets_the_nested_defaults():
    """The parent's default of a nested config wins over the nested class's own defaults
    (``forcekit baselines`` sets its training budget this way)."""
    parser = build_parser([Command(("tuned",), _Tuned, lambda c: 0, "help")])
    assert from_namespace(_Tuned, parser.parse_args(["tuned"])) == _Tuned(_Inner(0.5))
    assert from_namespace(_Tuned, parser.parse_args(["tuned", "--inner-on-m", "2"])
                          ) == _Tuned(_Inner(2.0))
    from baselines.stage import DEFAULT_TRAIN, BaselinesConfig

    ns = build_parser([Command(("b",), BaselinesConfig, lambda c: 0, "h")]).parse_args(
        ["b", "--data", "d"])
    cfg = from_namespace(BaselinesConfig, ns)
    assert {k: getattr(cfg.train, k) for k in DEFAULT_TRAIN} == DEFAULT_TRAIN


def test_sim_command_writes_a_valid_session_and_refuses_bad_motion(tmp_path, capsys):
    out = tmp_path / "session"
    assert main(["sim", "--out", str(out), "--takes", "1", "--seconds", "5", "--scale", "0.2",
                 "--cameras", "1", "--calibration-poses", "2", "--no-mkv", "--seed", "7"]) == 0
    text = capsys.readouterr().out
    assert "take_000: procedural carry" in text and "valid session" in text
    assert not list(out.rglob("*.mkv")) and (out / "ground_truth" / "truth.json").is_file()
    assert main(["sim", "--out", str(tmp_path / "x"), "--motion", "dance"]) == 2
    assert "'procedural' or 'force:PATH'" in capsys.readouterr().err
    assert main(["sim", "--out", str(tmp_path / "y"), "--motion",
                 f"force:{tmp_path / 'nothing'}"]) == 2
    assert "no processed sequences to replay" in capsys.readouterr().err
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_a_mistyped_option_is_named_before_a_missing_one(capsys):
    """argparse reports a missing required option first: ``splits --dta X`` said only
    that --data is required. The unknown option comes first, with the nearest one."""
    with pytest.raises(SystemExit) as err:
        main(["splits", "--dta", "X"])
    assert err.value.code == 2
    msg = capsys.readouterr().err
    assert "unrecognized arguments: --dta (did you mean --data?)" in msg
    assert "required: --data" in msg
    with pytest.raises(SystemExit):  # a global option is not "unknown"
        main(["--log-level", "info", "splits"])
    assert "unrecognized" not in capsys.readouterr().err


def test_building_the_cli_imports_no_heavy_library():
    """``forcekit --help`` / ``--version`` build every command's options: none of that
    may import torch, open3d, cv2, pxr, ray, depthai, fastapi or scipy (2 s of the 3.5 s
    ``--version`` took while the baselines' settings lived beside their trainer)."""
    code = ("import sys; from forcekit.cli import build_parser; build_parser(); "
            "print(' '.join(sorted(sys.modules)))")
    loaded = set(subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                                text=True, check=True).stdout.split())
    heavy = {"torch", "open3d", "cv2", "pxr", "ray", "depthai", "fastapi", "scipy",
             "sqlalchemy", "trimesh", "matplotlib"}
    assert not heavy & {m.split(".")[0] for m in loaded}


def test_the_leaderboard_table_cuts_no_metric_name():
    from forcekit.commands.server import format_leaderboard

    board = {"phase": "test", "protocol": "offline",
             "metrics": [{"key": "mpjpe_cm"}, {"key": "non_collision_pct"},
                         {"key": "force_feasibility_pct"}],
             "entries": [{"rank": 1, "method": "a method with a long name, v2",
                          "scores": {"mpjpe_cm": 6.04, "non_collision_pct": 84.1,
                                     "force_feasibility_pct": None}}]}
    text = format_leaderboard(board).splitlines()
    assert text[0] == "test / offline"
    for key in ("non_collision_pct", "force_feasibility_pct", "mpjpe_cm"):
        assert key in text[1]
    assert "a method with a long name, v2" in text[2] and text[2].endswith("-")
    assert text[1].index("non_collision_pct") + len("non_collision_pct") == \
        text[2].index("84.10") + len("84.10")  # right-aligned under its header


def test_status_prints_every_figure_and_every_score_version():
    from forcekit.commands.server import format_status

    st = {"id": 7, "method": "m", "protocol": "offline", "state": "scored",
          "queue_position": None, "reason": None,
          "scores": {"mpjpe_cm": 6.041, "per_action": {"carry": {"mpjpe_cm": 5.0}},
                     "foot_slide_cm": {"mean": 1.5, "ci": [1.2, 1.9]}, "n": 30},
          "score_versions": [
              {"version": 1, "scorer_version": "forcekit 0.1.0", "gt_sha256": "ab" * 32,
               "settings": {"collision": True}, "seconds": 12.25, "source": "upload",
               "created_at": "2026-12-17T03:00:00Z"},
              {"version": 2, "scorer_version": "forcekit 0.2.0", "gt_commitment": "cd" * 32,
               "settings": {}, "seconds": 9.0, "source": "rescore",
               "created_at": "2026-12-18T03:00:00Z"}]}
    text = format_status(st)
    assert "mpjpe_cm: 6.041" in text and "foot_slide_cm: 1.500 [1.200, 1.900]" in text
    assert "n: 30.000" in text and "per_action" not in text
    assert "score version 1: scorer forcekit 0.1.0, ground truth sha256 abababababab, " \
           "settings {collision=True}, 12.2 s, upload" in text
    assert "score version 2: scorer forcekit 0.2.0, ground-truth commitment cdcdcdcdcdcd" in text
