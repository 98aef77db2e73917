"""What real servers do, on the same loopback server: each fault survived, nothing lost, no key written."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from agent_support import FAKE_KEY, KEY_ENV, assert_no_key
from chat_server import answer, verdict
from programs import CORRECT, REGULATION

from tracs_plugins.agentic.client import ChatClient, ClientError, ClientSettings, RetryPolicy
from tracs_plugins.agentic.loop import write_rules
from tracs_plugins.agentic.trace import load_trace


def _run(server, clients, tmp_path: Path, coder_actions, judge_actions, **client_kw):
    server.script("coder", coder_actions)
    server.script("judge", judge_actions)
    coder, judge = clients(**client_kw)
    path = tmp_path / "run.trace.json"
    run = write_rules(REGULATION, coder, judge, max_iterations=4, trace_path=path)
    assert_no_key(tmp_path)
    return run, load_trace(path)


def test_timeout_and_connection_reset_are_retried(server, clients, tmp_path: Path) -> None:
    policy = RetryPolicy(max_retries=3, base_delay=0.001, max_delay=0.01, timeout=0.3)
    run, trace = _run(
        server,
        clients,
        tmp_path,
        [{"sleep": 1.0, "content": CORRECT}, {"reset": True}, answer(CORRECT)],
        [{"reset": True}, verdict(True)],
        retry=policy,
    )
    assert run.accepted and len(run.iterations) == 1
    coder = trace["iterations"][0]["coder"]
    assert coder["retries"] == 2 and coder["failures"][0].startswith("timeout")
    assert coder["failures"][1].startswith("connection failed")
    judge = trace["iterations"][0]["judge"]
    assert judge["retries"] == 1 and judge["failures"][0].startswith("connection failed")


def test_429_with_and_without_retry_after_and_500(server, clients, tmp_path: Path) -> None:
    policy = RetryPolicy(max_retries=4, base_delay=0.001, max_delay=1.0, timeout=5.0)
    start = time.perf_counter()
    run, trace = _run(
        server,
        clients,
        tmp_path,
        [
            {"status": 429, "headers": {"Retry-After": "0.2"}},
            {"status": 429},
            {"status": 500},
            {"status": 503},
            answer(CORRECT),
        ],
        [verdict(True)],
        retry=policy,
    )
    assert time.perf_counter() - start >= 0.2  # Retry-After honoured (the backoff alone is ~ms)
    assert run.accepted
    failures = trace["iterations"][0]["coder"]["failures"]
    assert [f.split(" (")[0] for f in failures] == ["HTTP 429", "HTTP 429", "HTTP 500", "HTTP 503"]


def test_retries_spent_end_the_run_with_an_error_and_keep_the_trace(server, clients, tmp_path: Path) -> None:
    run, trace = _run(server, clients, tmp_path, [answer("landscape if speed <= 5.")], [{"status": 500}] * 4)
    assert not run.accepted and trace["status"] == "error" and trace["error"].startswith("judge:")
    assert "gave up after 4 tries" in trace["error"] and len(trace["iterations"]) == 1
    assert trace["iterations"][0]["program"].startswith("landscape if speed")  # nothing lost


def test_truncated_answer_is_recorded_not_judged_and_fed_back(server, clients, tmp_path: Path) -> None:
    run, trace = _run(
        server,
        clients,
        tmp_path,
        [answer(CORRECT[:60], finish_reason="length"), answer(CORRECT)],
        [verdict(True)],
    )
    assert run.accepted and len(run.iterations) == 2
    first = trace["iterations"][0]
    assert first["coder"]["finish_reason"] == "length" and first["program"].strip() == CORRECT[:60].strip()
    assert first["judge"]["skipped"] and not first["judge"]["verdict"]
    assert "cut off" in first["feedback"] and server.count("judge") == 1


def test_empty_answer_is_retried_then_reported(server, clients, tmp_path: Path) -> None:
    run, trace = _run(server, clients, tmp_path, [answer(""), answer(CORRECT)], [verdict(True)])
    assert run.accepted and trace["iterations"][0]["coder"]["failures"] == ["empty answer"]


def test_reasoning_traces_and_fences_are_removed(server, clients, tmp_path: Path) -> None:
    coder = (
        f"<think>The user wants rules.\nlandscape if x.</think>\nHere it is:\n```resin\n{CORRECT}```\nDone."
    )
    judge = '<think>let me see {"verdict": false}</think>```json\n{"verdict": true, "critique": "ok"}\n```'
    run, trace = _run(server, clients, tmp_path, [answer(coder)], [answer(judge)])
    assert run.accepted and run.program == CORRECT
    assert trace["iterations"][0]["coder"]["answer"] == coder  # the raw answer is kept


def test_non_json_verdict_is_repaired_with_one_request(server, clients, tmp_path: Path) -> None:
    run, trace = _run(
        server, clients, tmp_path, [answer(CORRECT)], [answer("Looks good to me!"), verdict(True, "repaired")]
    )
    assert run.accepted and len(run.iterations) == 1
    first = trace["iterations"][0]["judge"]
    assert first["repaired"] and first["parsed"] and first["verdict"] and first["critique"] == "repaired"
    assert trace["accepted_iteration"] == 1 and server.count("judge") == 2
    repair = [r for r in server.requests if r["role"] == "judge"][1]["body"]["messages"]
    assert (
        repair[-2] == {"role": "assistant", "content": "Looks good to me!"}
        and "JSON" in repair[-1]["content"]
    )


def test_unreadable_verdict_twice_is_a_fail_and_the_loop_goes_on(server, clients, tmp_path: Path) -> None:
    run, trace = _run(
        server,
        clients,
        tmp_path,
        [answer(CORRECT), answer(CORRECT)],
        [answer("still prose"), answer('{"critique": "no verdict"}'), verdict(True)],
    )
    first = trace["iterations"][0]["judge"]
    assert not first["verdict"] and not first["parsed"] and first["critique"].startswith("FAIL")
    assert "no JSON object" in first["critique"] and "'verdict'" in first["critique"]
    assert first["raw"] == ["still prose", '{"critique": "no verdict"}']
    assert run.accepted and len(run.iterations) == 2


def test_server_without_json_schema_support_gets_plain_requests(server, clients, tmp_path: Path) -> None:
    rejected = {"status": 400, "body": {"error": {"message": "response_format json_schema is not supported"}}}
    run, _ = _run(server, clients, tmp_path, [answer(CORRECT)], [rejected, verdict(True)])
    assert run.accepted
    bodies = [r["body"] for r in server.requests if r["role"] == "judge"]
    assert "response_format" in bodies[0] and "response_format" not in bodies[1]


def test_key_never_in_an_error_message(server, fake_key: str) -> None:
    server.script("coder", [{"status": 401, "body": {"error": {"message": f"invalid key {FAKE_KEY}"}}}])
    client = ChatClient(ClientSettings("m", server.url, api_key_env=KEY_ENV))
    with pytest.raises(ClientError) as info:
        client.complete([{"role": "system", "content": "You translate"}, {"role": "user", "content": "x"}])
    assert FAKE_KEY not in str(info.value) and "HTTP 401" in str(info.value) and KEY_ENV in str(info.value)
    assert FAKE_KEY not in repr(client.settings.describe())


def test_endpoint_credentials_are_not_written_down() -> None:
    s = ClientSettings("m", "https://user:sk-secret@api.example.com:8443/v1?key=sk-secret")
    assert s.describe()["base_url"] == "https://api.example.com:8443/v1" and "sk-secret" not in repr(
        s.describe()
    )


def test_parameters_a_server_rejects_are_adapted_once(server, clients, tmp_path: Path) -> None:
    def bad(param: str) -> dict:
        return {"status": 400, "body": {"error": {"message": f"Unsupported parameter: '{param}'"}}}

    run, trace = _run(
        server,
        clients,
        tmp_path,
        [bad("max_tokens"), bad("temperature"), answer(CORRECT)],
        [bad("seed"), verdict(True)],
    )
    assert run.accepted
    coder = [r["body"] for r in server.requests if r["role"] == "coder"]
    assert (
        "max_completion_tokens" in coder[-1]
        and "max_tokens" not in coder[-1]
        and "temperature" not in coder[-1]
    )
    judge = [r["body"] for r in server.requests if r["role"] == "judge"]
    assert "seed" in judge[0] and "seed" not in judge[1]
    assert trace["iterations"][0]["coder"]["failures"] == [
        "server rejected max_tokens: sent max_completion_tokens instead",
        "server rejected temperature: sent without it",
    ]


def test_show_prints_error_and_skipped_iterations(server, clients, tmp_path: Path) -> None:
    import io

    from rich.console import Console

    from tracs_plugins.agentic.show import render_trace

    _run(
        server,
        clients,
        tmp_path,
        [answer(CORRECT[:40], finish_reason="length"), answer(CORRECT)],
        [{"status": 500}] * 4,
    )
    buf = io.StringIO()
    render_trace(tmp_path / "run.trace.json", Console(file=buf, width=120))
    text = buf.getvalue()
    assert "ERROR" in text and "(skipped)" in text and "gave up after 4 tries" in text and "length" in text
