"""Progress outside a terminal: plain periodic lines, no carriage returns or escapes."""

import io

from core.progress import PlainProgress, bar


def test_plain_lines_when_not_a_terminal():
    out = io.StringIO()
    p = PlainProgress(total=4, desc="track-objects", unit="item", every_s=0.0, stream=out)
    for _ in range(4):
        p.update(1)
    p.set_postfix(loss="0.0123")
    p.close()
    p.close()  # once
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("track-objects: 1/4 item (25 %), 0 s, about")
    assert lines[-1].startswith("track-objects: 4/4 item (100 %)")
    assert lines[-1].endswith("loss 0.0123") and "left" not in lines[-1]
    assert len(lines) == 5
    assert "\r" not in out.getvalue() and "\x1b" not in out.getvalue()


def test_lines_are_periodic_and_disable_is_silent():
    out = io.StringIO()
    p = PlainProgress(total=1000, desc="x", every_s=3600, stream=out)
    for _ in range(1000):
        p.update(1)
    assert out.getvalue() == ""  # nothing before the period, however many updates
    p.close()
    assert out.getvalue().count("\n") == 1
    quiet = io.StringIO()
    q = PlainProgress(total=3, disable=True, every_s=0.0, stream=quiet)
    q.update(3)
    q.close()
    assert quiet.getvalue() == ""


def test_bar_picks_plain_progress_off_a_terminal(capsys):
    items = list(bar(range(3), desc="shape library"))  # pytest's stderr is no terminal
    assert items == [0, 1, 2]
    err = capsys.readouterr().err
    assert err.strip() == "shape library: 3/3 it (100 %), 0 s"
