"""One chat-completions client per role (coder, judge), robust to what real servers do.

Any OpenAI-compatible endpoint works (vLLM, Ollama, llama.cpp's server, hosted APIs): the
``openai`` package is pointed at ``base_url``. Retries are ours, not the library's, so the
policy (bounded exponential backoff with jitter, ``Retry-After`` honoured up to a cap) is
one documented, configurable thing that tests can shrink to milliseconds.

The API key is read from an environment variable at request time and never stored in
settings, traces, logs or error messages (every message is scrubbed of it).
"""

from __future__ import annotations

import logging
import os
import random
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any
from urllib.parse import urlsplit, urlunsplit

from tracs_plugins.errors import TracsError

__all__ = ["ChatClient", "ChatReply", "ClientError", "ClientSettings", "RetryPolicy", "public_url"]

log = logging.getLogger(__name__)

#: Placeholder sent when the key variable is unset: local servers (vLLM, Ollama, llama.cpp) ignore it.
_NO_KEY = "not-set"


class ClientError(TracsError, RuntimeError):
    """A request failed for good (retries spent, or a 4xx that retrying cannot fix)."""


@dataclass(frozen=True)
class RetryPolicy:
    """How often and how long to retry a failed request.

    Attributes:
        max_retries: retries after the first try (timeouts, resets, 429, 5xx, empty answers).
        base_delay: seconds before the first retry; doubles per retry (with jitter in [0.5, 1]).
        max_delay: cap of any single wait, ``Retry-After`` included.
        timeout: seconds one request may take before it counts as a timeout.
    """

    max_retries: int = 5
    base_delay: float = 1.0
    max_delay: float = 30.0
    timeout: float = 300.0

    def __post_init__(self) -> None:
        if self.max_retries < 0 or self.base_delay < 0 or self.max_delay < 0 or self.timeout <= 0:
            raise ValueError(f"Expected non-negative retries/delays and a positive timeout but got {self}")

    def delay(self, attempt: int, retry_after: float | None, rng: random.Random) -> float:
        """Seconds to wait before retry number ``attempt`` (0-based)."""
        if retry_after is not None:
            return min(self.max_delay, max(0.0, retry_after))
        return min(self.max_delay, self.base_delay * 2**attempt) * (0.5 + 0.5 * rng.random())


@dataclass(frozen=True)
class ClientSettings:
    """Where one role's requests go and how they are sampled (no secret in here).

    Attributes:
        model: model name as the server knows it.
        base_url: the OpenAI-compatible endpoint, e.g. ``http://localhost:8000/v1``.
        temperature: sampling temperature (coder 0.3, judge 0.0 by default in the loop).
        max_tokens: cap of one answer; a cut-off answer is reported, not hidden.
        seed: sampling seed, sent where the server supports it (ignored elsewhere).
        api_key_env: name of the environment variable holding the key (may be unset).
        retry: the retry policy.
    """

    model: str
    base_url: str
    temperature: float = 0.0
    max_tokens: int = 4096
    seed: int | None = None
    api_key_env: str = "OPENAI_API_KEY"
    retry: RetryPolicy = field(default_factory=RetryPolicy)

    def describe(self) -> dict[str, Any]:
        """The settings for a trace: everything but secrets (the key's variable name only)."""
        return asdict(self) | {"base_url": public_url(self.base_url)}


@dataclass
class ChatReply:
    """One answer: its text, why it stopped, what it cost."""

    text: str
    finish_reason: str | None
    prompt_tokens: int = 0
    completion_tokens: int = 0
    seconds: float = 0.0
    retries: int = 0
    failures: list[str] = field(default_factory=list)  # what each retried attempt met (scrubbed)

    @property
    def truncated(self) -> bool:
        return self.finish_reason == "length"

    @property
    def total_tokens(self) -> int:
        return self.prompt_tokens + self.completion_tokens


class ChatClient:
    """Chat completions for one role against one endpoint.

    Example:
        >>> c = ChatClient(ClientSettings(model="m", base_url="http://127.0.0.1:9/v1"))
        >>> c.settings.model
        'm'
    """

    def __init__(self, settings: ClientSettings) -> None:
        self.settings = settings
        self._rng = random.Random(settings.seed)
        self._dropped: set[str] = set()  # parameters this server rejected (400): not sent again
        self._max_tokens_name = "max_tokens"

    def _key(self) -> str:
        return os.environ.get(self.settings.api_key_env) or _NO_KEY

    def _scrub(self, text: str) -> str:
        key = os.environ.get(self.settings.api_key_env)
        return text.replace(key, "***") if key else text

    def _client(self) -> Any:
        from openai import OpenAI

        return OpenAI(
            api_key=self._key(),
            base_url=self.settings.base_url,
            max_retries=0,
            timeout=self.settings.retry.timeout,
        )

    def complete(
        self, messages: Sequence[dict[str, str]], response_format: dict[str, Any] | None = None
    ) -> ChatReply:
        """One answer to ``messages``, retried as the policy allows.

        ``response_format`` (a JSON schema) is sent while the server accepts it; a 400 that
        names it (or ``seed``, ``temperature``, ``max_tokens``) makes this client adapt for good
        and retry at once (see :meth:`_adapt`); each adaptation is listed in ``failures``.

        Raises:
            ClientError: retries spent, or a client error (4xx) that no adaptation fixes.
        """
        import openai

        policy = self.settings.retry
        client = self._client()
        failures: list[str] = []
        start = time.perf_counter()
        attempt = 0
        while True:
            retry_after: float | None = None
            kwargs: dict[str, Any] = {"model": self.settings.model, "messages": list(messages)}
            if "temperature" not in self._dropped:
                kwargs["temperature"] = self.settings.temperature
            kwargs[self._max_tokens_name] = self.settings.max_tokens
            if self.settings.seed is not None and "seed" not in self._dropped:
                kwargs["seed"] = self.settings.seed
            if response_format is not None and "response_format" not in self._dropped:
                kwargs["response_format"] = response_format
            try:
                response = client.chat.completions.create(**kwargs)
                reply = _reply_of(response)
                if reply.text.strip() or reply.truncated:
                    reply.seconds, reply.retries, reply.failures = (
                        time.perf_counter() - start,
                        attempt,
                        failures,
                    )
                    return reply
                failure = "empty answer"
                if attempt >= policy.max_retries:  # still nothing: hand the empty answer on, flagged
                    reply.seconds, reply.retries, reply.failures = (
                        time.perf_counter() - start,
                        attempt,
                        failures,
                    )
                    reply.failures.append(failure)
                    return reply
            except openai.BadRequestError as exc:
                adapted = self._adapt(kwargs, str(exc).lower())
                if adapted:
                    failures.append(adapted)
                    continue
                raise ClientError(self._fail(f"HTTP 400 (bad request): {exc}")) from None
            except openai.RateLimitError as exc:
                failure, retry_after = f"HTTP 429 (rate limited): {exc}", _retry_after(exc)
            except openai.InternalServerError as exc:
                failure = f"HTTP {exc.status_code} (server error): {exc}"
            except openai.APITimeoutError:
                failure = f"timeout after {policy.timeout:g} s"
            except openai.APIConnectionError as exc:
                failure = f"connection failed: {exc.__cause__ or exc}"
            except openai.APIStatusError as exc:
                if exc.status_code in (408, 409) or exc.status_code >= 500:
                    failure = f"HTTP {exc.status_code}: {exc}"
                else:
                    raise ClientError(self._fail(f"HTTP {exc.status_code}: {exc}")) from None
            failure = self._scrub(failure)
            failures.append(failure)
            if attempt >= policy.max_retries:
                raise ClientError(self._fail(f"gave up after {attempt + 1} tries; last: {failure}"))
            wait = policy.delay(attempt, retry_after, self._rng)
            log.warning(
                "%s at %s: %s; retrying in %.2f s",
                self.settings.model,
                public_url(self.settings.base_url),
                failure,
                wait,
            )
            time.sleep(wait)
            attempt += 1

    def _adapt(self, kwargs: dict[str, Any], error: str) -> str | None:
        """After a 400 naming a parameter this server does not take: stop sending it (once per parameter).

        ``response_format`` (no JSON-schema support), ``seed``, ``temperature`` (some reasoning models)
        are dropped; ``max_tokens`` becomes ``max_completion_tokens`` (newer hosted models).
        """
        if "max_tokens" in kwargs and "max_tokens" in error and self._max_tokens_name == "max_tokens":
            self._max_tokens_name = "max_completion_tokens"
            return "server rejected max_tokens: sent max_completion_tokens instead"
        for name in ("response_format", "seed", "temperature"):
            if name in kwargs and (name in error or (name == "response_format" and "json_schema" in error)):
                self._dropped.add(name)
                return f"server rejected {name}: sent without it"
        return None

    def _fail(self, text: str) -> str:
        return self._scrub(
            f"{self.settings.model} at {public_url(self.settings.base_url)}: {text} "
            f"(check the server, the model name and ${self.settings.api_key_env})"
        )


def public_url(url: str) -> str:
    """``url`` without user info and query (where some hosted APIs take a key): safe to write down."""
    parts = urlsplit(url)
    host = parts.hostname or ""
    if parts.port:
        host += f":{parts.port}"
    return urlunsplit((parts.scheme, host, parts.path, "", ""))


def _reply_of(response: Any) -> ChatReply:
    """The text, finish reason and token counts of a chat-completions response, whatever is missing."""
    choices = getattr(response, "choices", None) or []
    text, finish = "", None
    if choices:
        message = choices[0].message
        text = (getattr(message, "content", None) or "") if message is not None else ""
        finish = choices[0].finish_reason
    usage = getattr(response, "usage", None)
    prompt = int(getattr(usage, "prompt_tokens", 0) or 0) if usage else 0
    completion = int(getattr(usage, "completion_tokens", 0) or 0) if usage else 0
    return ChatReply(text, finish, prompt, completion)


def _retry_after(exc: Any) -> float | None:
    """Seconds from a ``Retry-After`` header (delta-seconds form), or None."""
    try:
        value = exc.response.headers.get("retry-after")
        return float(value) if value is not None else None
    except (AttributeError, TypeError, ValueError):
        return None
