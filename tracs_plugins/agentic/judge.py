"""The judge: stateless, one verdict per candidate, read defensively.

It sees only the regulation and the candidate. The verdict is asked for as a JSON schema
(``response_format``) where the server supports it; any answer is parsed defensively
(reasoning traces, fences, prose around the JSON). An unreadable answer gets one repair
request; if that fails too, the verdict is FAIL with the reason, so the loop goes on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .client import ChatClient, ChatReply
from .prompts import JUDGE_SCHEMA, judge_messages, judge_repair_message
from .text import JudgeParseError, parse_verdict

__all__ = ["JudgeResult", "judge"]


@dataclass
class JudgeResult:
    """One verdict and what it cost (tokens and seconds summed over the repair request)."""

    verdict: bool
    critique: str
    parsed: bool  # False: the verdict is a FAIL because no readable answer came back
    raw: list[str] = field(default_factory=list)  # the judge's answers as received
    repaired: bool = False
    finish_reasons: list[str | None] = field(default_factory=list)
    prompt_tokens: int = 0
    completion_tokens: int = 0
    seconds: float = 0.0
    retries: int = 0
    failures: list[str] = field(default_factory=list)

    def add(self, reply: ChatReply) -> None:
        self.raw.append(reply.text)
        self.finish_reasons.append(reply.finish_reason)
        self.prompt_tokens += reply.prompt_tokens
        self.completion_tokens += reply.completion_tokens
        self.seconds += reply.seconds
        self.retries += reply.retries
        self.failures += reply.failures

    def to_json(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _read(reply: ChatReply) -> tuple[bool, str]:
    if reply.truncated:
        try:
            return parse_verdict(reply.text)
        except JudgeParseError:
            raise JudgeParseError(
                "the answer was cut off by the token limit (finish_reason=length)"
            ) from None
    return parse_verdict(reply.text)


def judge(client: ChatClient, regulation: str, program: str) -> JudgeResult:
    """The judge's verdict on ``program``; a FAIL with the reason if no readable verdict comes back.

    Raises:
        ClientError: the endpoint could not be reached (retries spent).
    """
    messages = judge_messages(regulation, program)
    reply = client.complete(messages, response_format=JUDGE_SCHEMA)
    result = JudgeResult(False, "", False)
    result.add(reply)
    try:
        result.verdict, result.critique = _read(reply)
        result.parsed = True
        return result
    except JudgeParseError as exc:
        first_error = str(exc)
    repair = [
        *messages,
        {"role": "assistant", "content": reply.text},
        {"role": "user", "content": judge_repair_message(first_error)},
    ]
    second = client.complete(repair, response_format=JUDGE_SCHEMA)
    result.add(second)
    result.repaired = True
    try:
        result.verdict, result.critique = _read(second)
        result.parsed = True
    except JudgeParseError as exc:
        result.verdict = False
        result.critique = (
            f"FAIL: the judge gave no readable verdict ({first_error}; after one repair "
            f"request: {exc}); the program was not assessed"
        )
    return result
