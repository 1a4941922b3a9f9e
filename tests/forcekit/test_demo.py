"""``forcekit demo``'s parts that a run does not check by itself: the quick and full
presets behind ``make demo [FULL=1]``, and the ticker that keeps a line of progress
coming while a step prints nothing."""

import time

from forcekit.cli import build_parser
from forcekit.commands import demo


def test_presets_and_overrides():
    quick = demo.DemoConfig()
    assert [quick.preset(k) for k in ("takes", "seconds", "fps", "sequences")] == \
        [3, 5.0, 15.0, 4]
    full = demo.DemoConfig(full=True)
    assert [full.preset(k) for k in ("takes", "seconds", "fps")] == [4, 6.0, 30.0]
    assert demo.DemoConfig(full=True, fps=15.0).preset("fps") == 15.0
    args = build_parser().parse_args(["demo", "--full", "--takes", "5"])
    assert args.full is True and args.takes == 5


def test_the_ticker_prints_while_a_step_is_silent(monkeypatch, capsys):
    monkeypatch.setattr(demo, "TICK_S", 0.05)
    with demo._Ticker("a silent step"):
        time.sleep(0.28)
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "a silent step" in ln]
    assert 3 <= len(lines) <= 6, lines
    time.sleep(0.15)  # and stops when the step ends
    assert "a silent step" not in capsys.readouterr().out
