"""``tracs rules check FILE...`` and ``tracs rules eval FILE --set ATOM=VALUE ...``.

``check`` prints every diagnostic as ``path:line:col: severity: message (hint: ...)``
(the verifier's feedback to an LLM coder) and exits 1 if any file has an error.
``eval`` prints P(target) for one point; values are numbers, ``true``/``false`` or
``N(mean,std)`` for Density atoms.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Sequence

from tracs_plugins.resin.checker import check_program
from tracs_plugins.resin.errors import Diagnostic, ResinError
from tracs_plugins.resin.parser import parse_with_diagnostics
from tracs_plugins.resin.program import compile_program, load_rules
from tracs_plugins.resources import locate_rules, shipped_rules
from tracs_plugins.sources import Exponential, LogNormal, Normal, Uniform
from tracs_plugins.vocabulary import SourceKind

__all__ = ["main", "parse_assignment", "check_file"]

_NORMAL = re.compile(r"^(?:N|Normal)\(\s*([^,\s]+)\s*,\s*([^,\s)]+)\s*\)$")
_DISTRIBUTION = re.compile(r"^(LogNormal|Exponential|Uniform)\(([^()]*)\)$")
_FAMILIES = {"LogNormal": LogNormal, "Exponential": Exponential, "Uniform": Uniform}


def parse_assignment(text: str) -> tuple[str, float | Normal]:
    """``'distance(crossing)=N(6,2)'`` -> ``('distance(crossing)', Normal(6.0, 2.0))``; also
    ``LogNormal(mu,sigma)``, ``Exponential(rate)``, ``Uniform(low,high)``."""
    if "=" not in text:
        raise ValueError(f"expected ATOM=VALUE, got {text!r} (e.g. --set 'speed=3')")
    key, raw = (part.strip() for part in text.split("=", 1))
    key = re.sub(r"\s+", "", key)
    m = _NORMAL.match(raw)
    try:
        if m:
            return key, Normal(float(m.group(1)), float(m.group(2)))
        d = _DISTRIBUTION.match(raw)
        if d:
            return key, _FAMILIES[d.group(1)](*(float(x) for x in d.group(2).split(",")))
        if raw.lower() in ("true", "false"):
            return key, 1.0 if raw.lower() == "true" else 0.0
        return key, float(raw)
    except ValueError:
        raise ValueError(f"cannot read the value of {key!r}: {raw!r} (use a number, true/false or N(mean,std))") from None


def check_file(path: str) -> tuple[list[Diagnostic], str | None]:
    """All diagnostics of one file, and a one-line summary if it compiled."""
    try:
        text = locate_rules(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        return [Diagnostic(f"cannot read file: {exc}", path=path, code="io",
                           hint="check the path, or name a shipped program (`tracs rules list`)")], None
    program, syntax, failed = parse_with_diagnostics(text, path)
    diagnostics = check_program(program)
    if syntax:
        # Statements that failed to parse define nothing: drop the follow-on errors they cause.
        def cascade(d: Diagnostic) -> bool:
            if d.code == "undefined-atom":
                return any(f"'{name}" in d.message for name in failed)
            return d.code in ("no-target", "unused-source")

        diagnostics = syntax + [d for d in diagnostics if not cascade(d)]
        return sorted(diagnostics, key=lambda d: (d.line or 0, d.column or 0)), None
    diagnostics = sorted(diagnostics, key=lambda d: (d.line or 0, d.column or 0))
    if any(d.is_error for d in diagnostics):
        return diagnostics, None
    try:
        compiled = compile_program(program)
    except ResinError as exc:
        return diagnostics + exc.diagnostics, None
    diagnostics = diagnostics + [d for d in compiled.diagnostics if d.code == "unreached-source"]  # after grounding
    atoms = ", ".join(f"{k} ({v.value})" for k, v in compiled.required_atoms.items())
    summary = f"{path}: ok: targets {', '.join(compiled.targets)}; atoms: {atoms or 'none'}"
    return diagnostics, summary


def _check(args: argparse.Namespace) -> int:
    failed = False
    report = []
    for path in args.files:
        diagnostics, summary = check_file(path)
        failed |= any(d.is_error for d in diagnostics) or summary is None
        if args.format == "json":
            report.append({"file": path, "ok": summary is not None,
                           "diagnostics": [d.__dict__ | {"text": d.format()} for d in diagnostics]})
            continue
        for d in diagnostics:
            print(d.format())
        if summary:
            print(summary)
        else:
            errors = sum(d.is_error for d in diagnostics)
            print(f"{path}: {errors} error(s), {len(diagnostics) - errors} warning(s)")
    if args.format == "json":
        print(json.dumps(report, indent=2))
    return 1 if failed else 0


def _eval(args: argparse.Namespace) -> int:
    try:
        values = dict(parse_assignment(s) for s in args.set)
    except ValueError as exc:
        print(f"tracs rules eval: error: {exc}", file=sys.stderr)
        return 2
    try:
        program = load_rules(args.files)
        for d in program.diagnostics:
            print(d.format(), file=sys.stderr)
        unused = sorted(set(values) - set(program.required_atoms))
        for key in unused:
            print(f"tracs rules eval: warning: '{key}' is not used by the program (ignored)", file=sys.stderr)
        targets = [args.target] if args.target else program.targets
        for target in targets:
            needed = program.target_atoms(target)
            point = {}
            for key, kind in needed.items():
                if key in values:
                    v = values[key]
                    if kind is SourceKind.DENSITY and not isinstance(v, Normal):
                        v = Normal(float(v), 0.0)  # an exact value is a point mass
                    point[key] = v
            p = program.probability(point, target)
            print(f"P({target}) = {p:.6g}")
    except ResinError as exc:
        print(str(exc), file=sys.stderr)
        return 1
    return 0


def _list(args: argparse.Namespace) -> int:
    for name, path in shipped_rules().items():
        print(f"{name:<18} {path}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="tracs rules", description="check and evaluate Resin rule programs")
    sub = parser.add_subparsers(dest="command", required=True)
    p_check = sub.add_parser("check", help="parse, check and compile; print every diagnostic")
    p_check.add_argument("files", nargs="+", metavar="FILE", help="a .resin path or a shipped program's name (all, ...)")
    p_check.add_argument("--format", choices=("text", "json"), default="text")
    p_eval = sub.add_parser("eval", help="print P(target) for one point")
    p_eval.add_argument("files", nargs="+", metavar="FILE", help="one file, or several (conjunction of targets)")
    p_eval.add_argument("--set", action="append", default=[], metavar="ATOM=VALUE",
                        help="e.g. 'over(drivable_area)=0.7', 'distance(crossing)=N(6,2)', speed=3, is_bus=1")
    p_eval.add_argument("--target", help="target atom or topic (default: every target)")
    sub.add_parser("list", help="the shipped rule programs (usable by name wherever a rules file is asked for)")
    from .cli_draw import register as register_draw

    register_draw(sub)
    sub.add_parser("explain", add_help=False, help="the states and atoms that decided a scenario's scores "
                                                   "(`tracs rules explain RULES SCENARIO_DIR [--cache DIR]`)")
    sub.add_parser("learn", help="fit the P(...) clause weights to data (tracs rules learn --help)")
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["explain"]:  # its own parser (tracs_plugins/rules/cli_explain.py)
        from .cli_explain import main as explain_main

        return explain_main(argv[1:])
    if argv[:1] == ["learn"]:  # its own module and options (cli_learn.py)
        from .cli_learn import main as learn

        return learn(argv[1:])
    args = parser.parse_args(argv)
    if hasattr(args, "handler"):  # sub-commands in their own modules (cli_<name>.py) set their handler
        return args.handler(args)
    return {"check": _check, "eval": _eval, "list": _list}[args.command](args)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
