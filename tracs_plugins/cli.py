"""The ``tracs`` console script: one entry point, subcommands loaded on demand.

Each subcommand lives in the module that owns its behaviour and exposes
``main(argv: list[str]) -> int``; importing only the chosen one keeps ``tracs rules
check`` fast (no torch/Lightning import) while ``tracs fit`` gets the full LightningCLI.
"""

from __future__ import annotations

import importlib
import os
import sys

__all__ = ["main", "COMMANDS"]

#: (command, optional sub-command) -> (module, help). Longest match wins.
COMMANDS: dict[tuple[str, ...], tuple[str, str]] = {
    ("rules",): ("tracs_plugins.rules.cli", "check and evaluate Resin rule programs"),
    ("rules", "landscape"): ("tracs_plugins.starmap.landscape_cli", "draw P(target) over a scene"),
    ("rules", "audit"): ("tracs_plugins.audit.cli", "score the recorded futures: do the data comply with the rules?"),
    ("agent",): ("tracs_plugins.agentic.cli", "write Resin rules from regulations with LLMs (coder/judge loop)"),
    ("starmap",): ("tracs_plugins.starmap.cli", "compute and draw Transitional StaR Map relations"),
    ("sim",): ("tracs_plugins.sim.cli", "generate AV2-format scenarios with Eclipse SUMO"),
    ("trust",): ("tracs_plugins.lightning.trust_cli", "fit and evaluate the trust gate"),
    ("report",): ("tracs_plugins.reports.cli", "tables and plots from result files"),
    ("stream",): ("tracs_plugins.stream.cli", "reactive scoring frame by frame (`tracs stream replay DIR`)"),
    ("demo",): ("tracs_plugins.lightning.demo", "run the whole pipeline on the embedded default"),
    ("fit",): ("tracs_plugins.lightning.cli", "LightningCLI: train (reference backbone, trust head)"),
    ("validate",): ("tracs_plugins.lightning.cli", "LightningCLI: validate"),
    ("test",): ("tracs_plugins.lightning.cli", "LightningCLI: test with the TraCS callback"),
    ("predict",): ("tracs_plugins.lightning.cli", "LightningCLI: predict and fill the prediction cache"),
}

_LIGHTNING = {"fit", "validate", "test", "predict"}


def _usage() -> str:
    lines = ["usage: tracs COMMAND [ARGS...]", "", "commands:"]
    for key, (_, text) in COMMANDS.items():
        lines.append(f"  {' '.join(key):<18} {text}")
    lines.append("")
    lines.append("Run `tracs COMMAND --help` for the options of a command. A mistake in what you give is one")
    lines.append("line and exit status 2; `tracs --debug COMMAND ...` (or TRACS_DEBUG=1) shows the traceback.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--debug" in argv:  # tracebacks instead of one line, for every command (= TRACS_DEBUG=1)
        argv.remove("--debug")
        os.environ["TRACS_DEBUG"] = "1"
    if not argv or argv[0] in {"-h", "--help", "help"}:
        print(_usage())
        return 0
    if argv[0] in {"--version", "-V"}:
        from tracs_plugins import __version__

        print(f"tracs {__version__}")
        return 0
    key: tuple[str, ...] | None = None
    if len(argv) >= 2 and (argv[0], argv[1]) in COMMANDS:
        key, rest = (argv[0], argv[1]), argv[2:]
    elif (argv[0],) in COMMANDS:
        key, rest = (argv[0],), argv[1:]
    if key is None:
        print(f"tracs: unknown command {argv[0]!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[key][0])
    if key[0] in _LIGHTNING:
        rest = [key[0], *rest]
    from tracs_plugins.errors import TracsError, debug_enabled, one_line

    try:
        result = module.main(rest)
    except TracsError as exc:  # any command: a user's mistake is one line and exit 2
        if debug_enabled():
            raise
        print(f"tracs {' '.join(key)}: error: {one_line(exc)}", file=sys.stderr)
        return 2
    return int(result or 0)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
