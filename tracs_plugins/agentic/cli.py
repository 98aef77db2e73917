"""``tracs agent write | benchmark | show | annotate | table``.

``write`` turns one regulation into a ``.resin`` file (and its trace beside it);
``benchmark`` runs regulations x models x seeds, resumably; ``show`` prints a trace;
``annotate`` records a human's y / n / skip per iteration (answers read from stdin);
``table`` writes Table 2 (Markdown, CSV, LaTeX).
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

__all__ = ["main"]


def _endpoint_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("endpoints (any OpenAI-compatible chat-completions server)")
    g.add_argument("--base-url", required=True, help="coder endpoint, e.g. http://localhost:8000/v1")
    g.add_argument("--judge-base-url", help="judge endpoint (default: --base-url)")
    g.add_argument(
        "--api-key-env",
        default="OPENAI_API_KEY",
        help="environment variable holding the coder's key (may be unset for local servers)",
    )
    g.add_argument(
        "--judge-api-key-env", help="environment variable of the judge's key (default: --api-key-env)"
    )
    g.add_argument(
        "--judge-model",
        help="judge model (default: the coder model; in a benchmark each coder model judges itself)",
    )
    g.add_argument("--coder-temperature", type=float, default=0.3)
    g.add_argument("--judge-temperature", type=float, default=0.0)
    g.add_argument("--max-tokens", type=int, default=4096, help="cap of one answer (both roles)")
    g.add_argument("--timeout", type=float, default=300.0, help="seconds per request")
    g.add_argument("--retries", type=int, default=5, help="retries per request (timeouts, resets, 429, 5xx)")
    g.add_argument(
        "--backoff", type=float, default=1.0, help="first retry delay in seconds (doubles, jittered)"
    )
    g.add_argument(
        "--max-backoff", type=float, default=30.0, help="cap of one retry delay, Retry-After included"
    )
    loop = p.add_argument_group("loop")
    loop.add_argument("--max-iterations", type=int, default=10)
    loop.add_argument(
        "--history-cycles",
        type=int,
        default=3,
        help="revision cycles the coder keeps besides its system and first message",
    )
    loop.add_argument("--probe-samples", type=int, default=4096, help="random points of the semantic probe")


def _settings(args: argparse.Namespace, coder_model: str, judge_model: str, seed: int | None) -> tuple:
    from .client import ClientSettings, RetryPolicy

    retry = RetryPolicy(args.retries, args.backoff, args.max_backoff, args.timeout)
    coder = ClientSettings(
        coder_model, args.base_url, args.coder_temperature, args.max_tokens, seed, args.api_key_env, retry
    )
    judge = ClientSettings(
        judge_model,
        args.judge_base_url or args.base_url,
        args.judge_temperature,
        args.max_tokens,
        seed,
        args.judge_api_key_env or args.api_key_env,
        retry,
    )
    return coder, judge


def _write(args: argparse.Namespace) -> int:
    from tracs_plugins.files import atomic_write_text

    from .client import ChatClient
    from .loop import write_rules

    reg = Path(args.regulation)
    try:
        text = reg.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        print(f"tracs agent write: error: cannot read the regulation {reg}: {exc}", file=sys.stderr)
        return 2
    out = Path(args.output)
    trace_path = (
        Path(args.trace) if args.trace else out.with_name(out.name.removesuffix(".resin") + ".trace.json")
    )
    coder, judge = _settings(args, args.coder_model, args.judge_model or args.coder_model, args.seed)
    run = write_rules(
        text,
        ChatClient(coder),
        ChatClient(judge),
        args.max_iterations,
        name=reg.stem,
        trace_path=trace_path,
        history_cycles=args.history_cycles,
        probe_samples=args.probe_samples,
        seed=args.seed,
    )
    n = len(run.iterations)
    if run.accepted and run.program is not None:
        atomic_write_text(out, run.program)
        warnings = run.trace.get("warnings") or []
        print(f"{out}: accepted at iteration {n}/{args.max_iterations} (trace: {trace_path})")
        for warning in warnings:
            print(f"  warning (semantic probe; the judge passed it and it compiled): {warning}")
        return 0
    why = run.error or f"no candidate accepted in {n} iterations"
    best = run.trace.get("best_candidate")
    kept = ""
    if best is not None:
        candidate = out.with_name(out.name.removesuffix(".resin") + ".candidate.resin")
        header = "".join(f"# not accepted: {' '.join(str(r).split())}\n" for r in best["not_accepted_because"])
        atomic_write_text(candidate, f"# best candidate (iteration {best['iteration']}) of `tracs agent write`\n"
                          + header + best["program"].rstrip() + "\n")
        kept = f"; the best candidate (iteration {best['iteration']}) is kept at {candidate} with its findings"
    print(
        f"tracs agent write: {why}; nothing written to {out}{kept} (see `tracs agent show {trace_path}`)",
        file=sys.stderr,
    )
    return 1


def _benchmark(args: argparse.Namespace) -> int:
    from .benchmark import run_benchmark

    coder, judge = _settings(args, args.models[0], args.judge_model or args.models[0], None)

    def report(path: Path, outcome: str) -> None:
        print(f"{path}: {outcome}", flush=True)

    try:
        s = run_benchmark(
            args.regulations,
            args.models,
            args.seeds,
            args.out,
            coder,
            judge,
            args.judge_model,
            args.max_iterations,
            args.history_cycles,
            args.probe_samples,
            on_run=report,
        )
    except FileNotFoundError as exc:
        print(f"tracs agent benchmark: error: {exc}", file=sys.stderr)
        return 2
    print(
        f"{args.out}: {s.done} run(s) done, {s.skipped} skipped (finished before), {s.accepted} accepted, "
        f"{s.failed} broke off (re-run to retry them)"
    )
    return 0


def _show(args: argparse.Namespace) -> int:
    from .show import render_trace
    from .trace import TraceError

    try:
        for path in args.traces:
            render_trace(path)
    except TraceError as exc:
        print(f"tracs agent show: error: {exc}", file=sys.stderr)
        return 2
    return 0


def _annotate(args: argparse.Namespace) -> int:
    from .annotate import annotate
    from .trace import TraceError

    try:
        n = annotate(args.trace_dir, sys.stdin, sys.stdout, redo=args.redo)
    except TraceError as exc:
        print(f"tracs agent annotate: error: {exc}", file=sys.stderr)
        return 2
    print(f"{n} answer(s) stored")
    return 0


def _table(args: argparse.Namespace) -> int:
    from .table import render_markdown, write_table
    from .trace import TraceError

    try:
        rows, paths = write_table(args.folder, args.out)
    except TraceError as exc:
        print(f"tracs agent table: error: {exc}", file=sys.stderr)
        return 2
    print(render_markdown(rows), end="")
    print("written: " + ", ".join(str(p) for p in paths.values()))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="tracs agent", description="write Resin rules from regulations with LLMs"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    w = sub.add_parser("write", help="one regulation -> an accepted .resin program (and its trace)")
    w.add_argument("regulation", metavar="REGULATION", help="plain-text regulation file")
    w.add_argument("--coder-model", required=True)
    w.add_argument("-o", "--output", required=True, metavar="OUT.resin")
    w.add_argument("--trace", help="trace file (default: OUT.trace.json beside OUT.resin)")
    w.add_argument("--seed", type=int, help="sampling seed, sent where the server supports it")
    _endpoint_args(w)
    b = sub.add_parser("benchmark", help="regulations x models x seeds (resumable)")
    b.add_argument("--regulations", required=True, metavar="DIR", help="folder of *.txt regulations")
    b.add_argument("--models", nargs="+", required=True, metavar="M", help="coder models")
    b.add_argument("--seeds", nargs="+", type=int, default=[1], metavar="S")
    b.add_argument("--out", required=True, metavar="DIR")
    _endpoint_args(b)
    s = sub.add_parser("show", help="print a trace readably")
    s.add_argument("traces", nargs="+", metavar="TRACE")
    a = sub.add_parser("annotate", help="mark each iteration's program y / n / skip (answers from stdin)")
    a.add_argument("trace_dir", metavar="TRACE_DIR")
    a.add_argument("--redo", action="store_true", help="ask again about iterations already answered")
    t = sub.add_parser("table", help="Table 2 (Markdown, CSV, LaTeX) from a folder of traces")
    t.add_argument("folder", metavar="DIR")
    t.add_argument("-o", "--out", help="output folder (default: DIR)")
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    return {"write": _write, "benchmark": _benchmark, "show": _show, "annotate": _annotate, "table": _table}[
        args.command
    ](args)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
