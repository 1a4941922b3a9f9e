"""The ``forcekit`` command: one entry point, sub-commands generated from the
stages' configuration dataclasses.

Library code raises :class:`~core.errors.ForcekitError`; only here are errors
turned into a message on stderr and an exit code (1, or 2 for bad
configuration; 130 on Ctrl-C).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from core.errors import ForcekitError
from forcekit.config import add_arguments, from_namespace


@dataclass(frozen=True)
class Command:
    """A sub-command: words (``("body", "info")``), its config dataclass, the
    function that runs it (returns an exit code or ``None`` for 0), one-line help, and
    optionally ``epilog``: a function giving text for the end of ``--help``, called only
    when the help is shown (e.g. the registered readers or methods)."""

    words: tuple[str, ...]
    config: type
    run: Callable[[Any], int | None]
    help: str
    epilog: Callable[[], str] | None = None


class _Parser(argparse.ArgumentParser):
    """An argument parser whose epilog may be a function, evaluated when the help is
    formatted (so that listing plug-ins costs nothing on a normal run)."""

    argv: list[str] = []
    """The command line being parsed (set by :func:`main`), for :meth:`error`."""
    GLOBAL = ("--version", "--log-level", "--log-json", "--help", "-h")

    def format_help(self) -> str:
        if callable(self.epilog):
            self.epilog = self.epilog()
        return super().format_help()

    def error(self, message: str):
        """argparse names a missing required option before an unknown one: a typo
        (``--dta X``) would be reported as ``--data`` missing. Name the unknown options
        first, with the nearest known one."""
        import difflib

        known = [o for o in self._option_string_actions if o.startswith("--")]
        unknown = [a.split("=", 1)[0] for a in self.argv if a.startswith("--")
                   and a.split("=", 1)[0] not in known and a.split("=", 1)[0] not in self.GLOBAL]
        if unknown and "required" in message:
            hints = []
            for u in unknown:
                near = difflib.get_close_matches(u, known, n=1)
                hints.append(f"{u}" + (f" (did you mean {near[0]}?)" if near else ""))
            message = f"unrecognized arguments: {', '.join(hints)}; {message}"
        super().error(message)


def all_commands() -> list[Command]:
    from forcekit.commands import (
        augment,
        baselines,
        benchmark,
        body,
        capture,
        dataset,
        demo,
        export,
        import_force,
        inspect,
        plot_render,
        server,
        sim,
        track,
        validate,
        view,
    )

    return [*body.COMMANDS, *import_force.COMMANDS, *dataset.COMMANDS, *export.COMMANDS,
            *plot_render.COMMANDS, *benchmark.COMMANDS, *baselines.COMMANDS, *sim.COMMANDS,
            *inspect.COMMANDS, *capture.COMMANDS, *track.COMMANDS,
            *validate.COMMANDS, *augment.COMMANDS, *server.COMMANDS,
            *view.COMMANDS, *demo.COMMANDS]


def build_parser(commands: Sequence[Command] | None = None) -> argparse.ArgumentParser:
    commands = list(commands or all_commands())
    parser = _Parser(
        prog="forcekit",
        description="Toolkit and benchmark for physics-aware human-object interaction data.",
    )
    from core.provenance import code_version

    parser.add_argument("--version", action="version", version=code_version())
    parser.add_argument("--log-level", dest="_log_level", default="warning",
                        choices=("debug", "info", "warning", "error"),
                        help="level of the packages' log messages on stderr (default warning)")
    parser.add_argument("--log-json", dest="_log_json", action="store_true",
                        help="log as JSON lines (one object per message) instead of text")
    subs = parser.add_subparsers(dest="_command", metavar="COMMAND")
    subs.required = True
    groups: dict[tuple[str, ...], Any] = {(): subs}
    for cmd in commands:
        parent = ()
        for word in cmd.words[:-1]:
            key = (*parent, word)
            if key not in groups:
                grp = groups[parent].add_parser(word, help=f"{word} commands")
                groups[key] = grp.add_subparsers(dest=f"_{'_'.join(key)}", metavar="COMMAND")
                groups[key].required = True
            parent = key
        p = groups[parent].add_parser(cmd.words[-1], help=cmd.help, description=cmd.help,
                                      epilog=cmd.epilog, formatter_class=(
                                          argparse.RawDescriptionHelpFormatter if cmd.epilog
                                          else argparse.HelpFormatter))
        add_arguments(p, cmd.config)
        p.set_defaults(_run=cmd)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    _Parser.argv = list(sys.argv[1:] if argv is None else argv)
    ns = parser.parse_args(argv)
    cmd: Command = ns._run
    from core.logs import setup_logging

    setup_logging(ns._log_level.upper(), ns._log_json)
    try:
        config = from_namespace(cmd.config, ns)
        code = cmd.run(config)
    except ForcekitError as err:
        print(f"forcekit {' '.join(cmd.words)}: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())
