"""``tracs agent show TRACE``: a trace as a person reads it (rich panels, one per iteration)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .trace import load_annotations, load_trace

__all__ = ["render_trace"]


def _role(settings: dict[str, Any]) -> str:
    return (
        f"{settings['model']} @ {settings['base_url']} (temperature {settings['temperature']}, "
        f"max_tokens {settings['max_tokens']}, seed {settings.get('seed')}, key ${settings['api_key_env']})"
    )


def render_trace(path: str | Path, console: Any = None) -> None:
    """Print the trace at ``path``: settings, every iteration (program, verdicts, costs), totals."""
    from rich.console import Console, Group
    from rich.panel import Panel
    from rich.syntax import Syntax
    from rich.text import Text

    console = console or Console()
    trace = load_trace(path)
    notes = load_annotations(path)
    s = trace["settings"]
    status = (
        "ACCEPTED"
        if trace["accepted"]
        else trace["status"].upper()
        if trace["status"] != "finished"
        else "REJECTED"
    )
    head = Text()
    head.append(f"{path}\n", style="bold")
    head.append(
        f"regulation: {trace['regulation'].get('name')}  status: {status}  "
        f"iterations: {len(trace['iterations'])}/{s['max_iterations']}\n"
    )
    head.append(f"coder: {_role(s['coder'])}\njudge: {_role(s['judge'])}\n")
    head.append(
        f"history cycles {s['history_cycles']}, probe samples {s['probe_samples']}, "
        f"prompts {s['prompts']['coder_system']} / {s['prompts']['judge_system']}\n"
    )
    head.append(trace["regulation"]["text"].strip(), style="italic")
    console.print(Panel(head, title="tracs agent trace"))
    for it in trace["iterations"]:
        parts: list[Any] = [Syntax(it["program"] or "(empty)", "prolog", line_numbers=True, word_wrap=True)]
        c, j, v, p = it["coder"], it.get("judge") or {}, it["verifier"], it.get("probe")
        info = Text()
        info.append(
            f"coder: {c['finish_reason']}, {c['prompt_tokens']}+{c['completion_tokens']} tokens, "
            f"{c['seconds']:.2f} s, {c['retries']} retries\n"
        )
        for failure in c.get("failures", []):
            info.append(f"  retried: {failure}\n", style="yellow")
        info.append(
            f"verifier: {v['summary']} ({v['seconds']:.2f} s)\n", style="green" if v["compiled"] else "red"
        )
        for d in v["diagnostics"]:
            where = f"{d['line']}:{d['column']}" if d.get("line") else "program"
            hint = f" (hint: {d['hint']})" if d.get("hint") else ""
            info.append(f"  {where} {d['severity']} [{d['code']}] {d['message']}{hint}\n")
        if p is not None:
            info.append(
                f"probe: {'ok' if p['ok'] else 'degenerate'} over {p['samples']} samples, "
                f"range {p['target_range']}\n",
                style="green" if p["ok"] else "red",
            )
            for f in p["findings"]:
                info.append(f"  {f}\n")
        verdict = "PASS" if j.get("verdict") else "FAIL"
        info.append(
            f"judge: {verdict}"
            + (" (skipped)" if j.get("skipped") else "")
            + (" (repaired)" if j.get("repaired") else "")
            + f", {j.get('prompt_tokens', 0)}+{j.get('completion_tokens', 0)} tokens, "
            f"{j.get('seconds', 0.0):.2f} s\n",
            style="green" if j.get("verdict") else "red",
        )
        info.append(f"  {j.get('critique', '')}\n")
        if it["iteration"] in notes:
            human = {True: "correct", False: "wrong", None: "skipped"}[notes[it["iteration"]]]
            info.append(f"human: {human}\n", style="cyan")
        parts.append(info)
        title = f"iteration {it['iteration']}" + (" - accepted" if it["accepted"] else "")
        console.print(Panel(Group(*parts), title=title, border_style="green" if it["accepted"] else "red"))
    t = trace["totals"]
    summary = (
        (
            f"{t.get('iterations', 0)} iterations, {t.get('tokens', 0)} tokens "
            f"(coder {t['coder']['prompt_tokens']}+{t['coder']['completion_tokens']}, "
            f"judge {t['judge']['prompt_tokens']}+{t['judge']['completion_tokens']}), "
            f"{t.get('seconds', 0.0):.1f} s (coder {t['coder']['seconds']:.1f}, "
            f"judge {t['judge']['seconds']:.1f}, verifier {t['verifier']['seconds']:.1f})"
        )
        if t
        else "no totals"
    )
    if trace.get("error"):
        summary += f"\nerror: {trace['error']}"
    console.print(Panel(summary, title=status))
