"""The coder / judge / verifier loop: regulation text in, an accepted Resin program out.

Per iteration: the coder (conversational) writes a candidate; the verifier (the Resin front
end) compiles it; the semantic probe checks the compiled targets; the judge (stateless)
gives a verdict. A candidate is accepted when the judge passes it, it compiles and the probe
finds nothing degenerate. Otherwise the judge's critique, the verifier's diagnostics and the
probe's findings go back to the coder. The coder's history is trimmed to the system
message, the first prompt and the last ``history_cycles`` revision cycles.
"""

from __future__ import annotations

import datetime as dt
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .client import ChatClient, ClientError
from .judge import judge as ask_judge
from .probe import probe as run_probe
from .prompts import coder_system_prompt, digest, first_coder_message, judge_system_prompt, revision_message
from .text import extract_program
from .trace import TRACE_FORMAT, save_trace
from .verifier import format_diagnostics, verify

__all__ = ["AgentRun", "best_candidate", "trim_history", "write_rules"]


@dataclass
class AgentRun:
    """The outcome of one run: whether a program was accepted, which, and the whole trace."""

    accepted: bool
    program: str | None  # the accepted program (None if none was accepted)
    trace: dict[str, Any]

    @property
    def iterations(self) -> list[dict[str, Any]]:
        return self.trace["iterations"]

    @property
    def error(self) -> str | None:
        return self.trace.get("error")


def trim_history(messages: list[dict[str, str]], cycles: int) -> list[dict[str, str]]:
    """System message + first prompt + the last ``cycles`` (answer, feedback) pairs."""
    head, tail = messages[:2], messages[2:]
    keep = max(0, cycles) * 2
    return head + (tail[-keep:] if keep and len(tail) > keep else tail if keep else [])


def _now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


def _totals(trace: dict[str, Any], started: float) -> dict[str, Any]:
    def role(name: str) -> dict[str, Any]:
        items = [it[name] for it in trace["iterations"] if it.get(name)]
        return {
            "prompt_tokens": sum(i["prompt_tokens"] for i in items),
            "completion_tokens": sum(i["completion_tokens"] for i in items),
            "seconds": sum(i["seconds"] for i in items),
        }

    coder, judge = role("coder"), role("judge")
    verifier = sum(
        it["verifier"]["seconds"] + (it["probe"] or {}).get("seconds", 0.0) for it in trace["iterations"]
    )
    tokens = sum(r["prompt_tokens"] + r["completion_tokens"] for r in (coder, judge))
    return {
        "iterations": len(trace["iterations"]),
        "seconds": time.perf_counter() - started,
        "tokens": tokens,
        "coder": coder,
        "judge": judge,
        "verifier": {"seconds": verifier},
    }


def best_candidate(iterations: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The candidate to keep when none was accepted: compiled before not, judge PASS before FAIL,
    fewer probe findings before more, later before earlier; with why it was not accepted."""
    def rank(r: dict[str, Any]) -> tuple:
        compiled = bool(r.get("verifier") and r["verifier"].get("compiled"))
        passed = bool(r.get("judge") and r["judge"].get("verdict"))
        findings = len(r["probe"]["findings"]) if r.get("probe") else 99
        return (compiled, passed, -findings, r["iteration"])

    kept = [r for r in iterations if (r.get("program") or "").strip()]
    if not kept:
        return None
    best = max(kept, key=rank)
    why: list[str] = []
    if not (best.get("verifier") and best["verifier"].get("compiled")):
        why.append("does not compile")
    if not (best.get("judge") and best["judge"].get("verdict")):
        why.append(f"judge: {best['judge']['critique']}" if best.get("judge") else "not judged")
    if best.get("probe") and not best["probe"]["ok"]:
        why += [f"probe: {f}" for f in best["probe"]["findings"]]
    return {"iteration": best["iteration"], "program": best["program"], "not_accepted_because": why}


def write_rules(
    regulation_text: str,
    coder: ChatClient,
    judge: ChatClient,
    max_iterations: int = 10,
    *,
    name: str | None = None,
    trace_path: str | Path | None = None,
    history_cycles: int = 3,
    probe_samples: int = 4096,
    seed: int | None = None,
    on_iteration: Callable[[dict[str, Any]], None] | None = None,
) -> AgentRun:
    """Run the loop until a candidate is accepted or ``max_iterations`` are spent.

    Args:
        regulation_text: the regulation in plain language (the coder's first message).
        coder, judge: clients of the two roles (may be different models on different endpoints).
        max_iterations: the iteration budget.
        name: the regulation's name in the trace (e.g. the file's stem).
        trace_path: where the trace is written after every iteration (atomically); None: not written.
        history_cycles: revision cycles the coder keeps besides its system and first message.
        probe_samples: random points of the semantic probe.
        seed: recorded in the trace and used by the probe (the clients carry their own sampling seed).
        on_iteration: called with each finished iteration's record.

    An endpoint that cannot be reached ends the run with ``status: error`` (the trace keeps
    what was done); it never raises, so a batch goes on.
    """
    if max_iterations < 1:
        raise ValueError(f"Expected `max_iterations` >= 1 but got {max_iterations}")
    started = time.perf_counter()
    system, first = coder_system_prompt(), first_coder_message(regulation_text)
    trace: dict[str, Any] = {
        "format": TRACE_FORMAT,
        "status": "running",
        "started": _now(),
        "finished": None,
        "regulation": {"name": name, "text": regulation_text, "digest": digest(regulation_text)},
        "settings": {
            "coder": coder.settings.describe(),
            "judge": judge.settings.describe(),
            "max_iterations": max_iterations,
            "history_cycles": history_cycles,
            "probe_samples": probe_samples,
            "seed": seed,
            "prompts": {"coder_system": digest(system), "judge_system": digest(judge_system_prompt())},
        },
        "iterations": [],
        "accepted": False,
        "accepted_iteration": None,
        "final_program": None,
        "best_candidate": None,
        "warnings": [],
        "error": None,
        "totals": {},
    }

    def save() -> None:
        trace["totals"] = _totals(trace, started)
        if trace_path is not None:
            save_trace(trace_path, trace)

    save()
    messages = [{"role": "system", "content": system}, {"role": "user", "content": first}]
    accepted_program: str | None = None
    for number in range(1, max_iterations + 1):
        t0 = time.perf_counter()
        record: dict[str, Any] = {
            "iteration": number,
            "program": None,
            "coder": None,
            "verifier": None,
            "probe": None,
            "judge": None,
            "accepted": False,
            "feedback": None,
        }
        try:
            sent = trim_history(messages, history_cycles)
            reply = coder.complete(sent)
        except ClientError as exc:
            trace.update(status="error", error=f"coder: {exc}", finished=_now())
            save()
            return AgentRun(False, None, trace)
        program = extract_program(reply.text)
        record["program"] = program
        record["coder"] = {
            "answer": reply.text,
            "finish_reason": reply.finish_reason,
            "prompt_tokens": reply.prompt_tokens,
            "completion_tokens": reply.completion_tokens,
            "seconds": reply.seconds,
            "retries": reply.retries,
            "failures": reply.failures,
            "messages_sent": len(sent),
            "messages_trimmed": len(messages) - len(sent),
        }
        verdict = verify(program)
        record["verifier"] = verdict.to_json()
        if verdict.program is not None:
            record["probe"] = run_probe(verdict.program, regulation_text, probe_samples, seed or 0).to_json()
        if reply.truncated or not program.strip():
            why = "cut off by the token limit" if reply.truncated else "empty"
            record["judge"] = {
                "verdict": False,
                "critique": f"not judged: the coder's answer was {why}",
                "parsed": False,
                "skipped": True,
                "raw": [],
                "prompt_tokens": 0,
                "completion_tokens": 0,
                "seconds": 0.0,
                "retries": 0,
                "failures": [],
            }
        else:
            try:
                record["judge"] = ask_judge(judge, regulation_text, program).to_json() | {"skipped": False}
            except ClientError as exc:
                record["seconds"] = time.perf_counter() - t0
                trace["iterations"].append(record)
                trace.update(status="error", error=f"judge: {exc}", finished=_now())
                save()
                return AgentRun(False, None, trace)
        probe_ok = record["probe"] is not None and record["probe"]["ok"]
        if (not probe_ok and record["probe"] is not None and not record["probe"].get("degenerate")
                and record["judge"]["verdict"] and verdict.compiled):
            # the probe reads words, the judge reads the rule: an ignored mention both the judge
            # and the compiler contradict is a warning, not another revision
            record["warnings"] = list(record["probe"]["findings"])
            probe_ok = True
        record["accepted"] = bool(record["judge"]["verdict"] and verdict.compiled and probe_ok)
        if not record["accepted"]:
            parts: list[tuple[str, str]] = []
            if not record["judge"]["verdict"]:
                parts.append(("Judge's critique", record["judge"]["critique"]))
            if not verdict.compiled:
                parts.append(
                    ("Verifier diagnostics (Resin front end)", format_diagnostics(verdict.diagnostics))
                )
            elif not probe_ok:
                parts.append(
                    (
                        "Semantic probe (the compiled program evaluated on random inputs)",
                        "\n".join(f"- {f}" for f in record["probe"]["findings"]),
                    )
                )
            record["feedback"] = revision_message(parts, truncated=reply.truncated)
            messages += [
                {"role": "assistant", "content": reply.text or "(empty answer)"},
                {"role": "user", "content": record["feedback"]},
            ]
        record["seconds"] = time.perf_counter() - t0
        trace["iterations"].append(record)
        if record["accepted"]:
            accepted_program = program
            trace.update(accepted=True, accepted_iteration=number, final_program=program,
                         warnings=record.get("warnings", []))
        if on_iteration is not None:
            on_iteration(record)
        if accepted_program is not None:
            break
        save()
    if accepted_program is None:
        trace["final_program"] = trace["iterations"][-1]["program"] if trace["iterations"] else None
        trace["best_candidate"] = best_candidate(trace["iterations"])
    trace.update(status="finished", finished=_now())
    save()
    return AgentRun(accepted_program is not None, accepted_program, trace)
