"""Constants and checks shared by the agentic tests."""

from __future__ import annotations

from pathlib import Path

from tracs_plugins.agentic.client import RetryPolicy

#: A recognisable fake key: no file the tests write may contain it.
FAKE_KEY = "sk-tracs-test-DO-NOT-LEAK-4242"
KEY_ENV = "TRACS_TEST_LLM_KEY"
#: Tiny delays by configuration (never by patching time).
FAST = RetryPolicy(max_retries=3, base_delay=0.001, max_delay=0.05, timeout=5.0)


def assert_no_key(folder: Path) -> None:
    """The fake key appears in no file under ``folder``."""
    for path in folder.rglob("*"):
        if path.is_file():
            assert FAKE_KEY.encode() not in path.read_bytes(), f"the API key leaked into {path}"
