"""Fixtures of the agentic tests: a scripted chat-completions server on loopback and clients for it."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from agent_support import FAKE_KEY, FAST, KEY_ENV  # noqa: E402
from chat_server import ChatServer  # noqa: E402

from tracs_plugins.agentic.client import ChatClient, ClientSettings, RetryPolicy  # noqa: E402


@pytest.fixture
def server() -> Iterator[ChatServer]:
    with ChatServer() as s:
        yield s


@pytest.fixture
def fake_key(monkeypatch: pytest.MonkeyPatch) -> str:
    monkeypatch.setenv(KEY_ENV, FAKE_KEY)
    return FAKE_KEY


@pytest.fixture
def clients(server: ChatServer, fake_key: str) -> Callable[..., tuple[ChatClient, ChatClient]]:
    def make(
        retry: RetryPolicy = FAST, seed: int | None = 7, max_tokens: int = 512
    ) -> tuple[ChatClient, ChatClient]:
        coder = ClientSettings("coder-model", server.url, 0.3, max_tokens, seed, KEY_ENV, retry)
        judge = ClientSettings("judge-model", server.url, 0.0, max_tokens, seed, KEY_ENV, retry)
        return ChatClient(coder), ChatClient(judge)

    return make
