"""What is left of a model's answer once its wrapping is removed.

Models add things despite instructions: reasoning traces (``<think>...</think>``, also an
unclosed one cut off by the token limit), Markdown code fences, a sentence before the
code. The coder's program and the judge's JSON are taken out of that here, in one place.
"""

from __future__ import annotations

import json
import re
from typing import Any

from tracs_plugins.errors import TracsError

__all__ = ["JudgeParseError", "extract_program", "parse_verdict", "strip_reasoning"]

_THINK = re.compile(r"<(think|thinking|reasoning)>.*?</\1>", re.DOTALL | re.IGNORECASE)
_OPEN_THINK = re.compile(r"<(think|thinking|reasoning)>.*", re.DOTALL | re.IGNORECASE)
_FENCE = re.compile(r"```[ \t]*([A-Za-z0-9_+-]*)[ \t]*\n(.*?)(?:```|\Z)", re.DOTALL)


class JudgeParseError(TracsError, ValueError):
    """The judge's answer holds no readable verdict."""


def strip_reasoning(text: str) -> str:
    """``text`` without reasoning blocks; a stray closing tag keeps only what follows it."""
    text = _THINK.sub("", text)
    for tag in ("</think>", "</thinking>", "</reasoning>"):
        if tag in text:
            text = text.rsplit(tag, 1)[1]
    return _OPEN_THINK.sub("", text).strip()


def extract_program(text: str) -> str:
    """The Resin program in a coder's answer: reasoning removed, the first fenced block if any."""
    text = strip_reasoning(text)
    blocks = _FENCE.findall(text)
    if blocks:
        return "\n".join(body.strip("\n") for _, body in blocks[:1]).strip() + "\n"
    return text.strip() + ("\n" if text.strip() else "")


def _first_object(text: str) -> Any:
    decoder = json.JSONDecoder()
    for start in [m.start() for m in re.finditer(r"\{", text)]:
        try:
            value, _ = decoder.raw_decode(text, start)
        except json.JSONDecodeError:
            continue
        if isinstance(value, dict):
            return value
    raise JudgeParseError("no JSON object found")


def _as_bool(value: Any) -> bool:
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.strip().lower() in ("true", "pass", "passed", "yes", "accept"):
        return True
    if isinstance(value, str) and value.strip().lower() in ("false", "fail", "failed", "no", "reject"):
        return False
    raise JudgeParseError(f"'verdict' must be true or false, got {value!r}")


def parse_verdict(text: str) -> tuple[bool, str]:
    """``(verdict, critique)`` from a judge's answer: JSON, possibly fenced or after a reasoning trace.

    Raises:
        JudgeParseError: no JSON object with a boolean ``verdict``.
    """
    cleaned = strip_reasoning(text)
    blocks = _FENCE.findall(cleaned)
    candidates = [body for _, body in blocks] + [cleaned]
    last: JudgeParseError | None = None
    for candidate in candidates:
        try:
            obj = _first_object(candidate)
            if "verdict" not in obj:
                raise JudgeParseError(f"JSON object without 'verdict' (keys: {sorted(obj)})")
            critique = obj.get("critique", "")
            return _as_bool(obj["verdict"]), critique if isinstance(critique, str) else json.dumps(critique)
        except JudgeParseError as exc:
            last = exc
    raise last or JudgeParseError("empty answer")
