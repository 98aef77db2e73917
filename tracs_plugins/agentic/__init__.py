"""Agentic rule writing: regulations in plain language -> Resin programs (coder / judge / verifier loop).

Modules, one job each: ``client`` (chat completions, retries), ``prompts`` (from the vocabulary),
``text`` (answers unwrapped), ``verifier`` (the Resin front end), ``probe`` (degenerate targets),
``judge`` (verdicts), ``loop`` (:func:`write_rules`), ``trace`` (JSON traces), ``benchmark``,
``annotate``, ``table`` (Table 2), ``show``, ``cli`` (``tracs agent``). No Lightning, no torch.
"""

from .client import ChatClient, ChatReply, ClientError, ClientSettings, RetryPolicy
from .loop import AgentRun, write_rules
from .probe import ProbeResult, probe
from .verifier import VerifierResult, verify

__all__ = [
    "AgentRun",
    "ChatClient",
    "ChatReply",
    "ClientError",
    "ClientSettings",
    "ProbeResult",
    "RetryPolicy",
    "VerifierResult",
    "probe",
    "verify",
    "write_rules",
]
