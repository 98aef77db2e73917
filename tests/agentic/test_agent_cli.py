"""`tracs agent write | benchmark | show | annotate`: real processes against the loopback server."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from agent_support import FAKE_KEY, KEY_ENV, assert_no_key
from chat_server import ChatServer, answer, verdict
from programs import CORRECT, REGULATION, SYNTAX_ERROR

from tracs_plugins.agentic.annotate import annotate
from tracs_plugins.agentic.trace import annotations_path, load_annotations, load_trace
from tracs_plugins.cli import main as tracs

FAST = [
    "--backoff",
    "0.001",
    "--max-backoff",
    "0.01",
    "--timeout",
    "5",
    "--api-key-env",
    KEY_ENV,
    "--probe-samples",
    "1024",
]


def _pass_all(delay: float = 0.0):
    def reply(role: str, body: dict) -> dict:
        action = verdict(True) if role == "judge" else answer(CORRECT)
        return action | ({"sleep": delay} if delay else {})

    return reply


def test_write_then_show(server, fake_key: str, tmp_path: Path, capsys) -> None:
    reg = tmp_path / "ped.txt"
    reg.write_text(REGULATION)
    server.script("coder", [answer(SYNTAX_ERROR), answer(CORRECT)])
    server.script("judge", [verdict(False, "missing full stop"), verdict(True)])
    out = tmp_path / "ped.resin"
    code = tracs(
        [
            "agent",
            "write",
            str(reg),
            "--coder-model",
            "c",
            "--judge-model",
            "j",
            "--base-url",
            server.url,
            "-o",
            str(out),
            "--seed",
            "3",
            *FAST,
        ]
    )
    assert code == 0 and out.read_text() == CORRECT
    assert "accepted at iteration 2/10" in capsys.readouterr().out
    trace = tmp_path / "ped.trace.json"
    assert load_trace(trace)["settings"]["judge"]["model"] == "j"
    assert tracs(["rules", "check", str(out)]) == 0
    assert tracs(["agent", "show", str(trace)]) == 0
    shown = capsys.readouterr().out
    assert "iteration 2 - accepted" in shown and "missing full stop" in shown and "ACCEPTED" in shown
    assert_no_key(tmp_path)


def test_write_that_never_converges_writes_no_program(server, fake_key: str, tmp_path: Path, capsys) -> None:
    reg = tmp_path / "ped.txt"
    reg.write_text(REGULATION)
    server.script("coder", [answer(SYNTAX_ERROR)] * 2)
    server.script("judge", [verdict(False)] * 2)
    out = tmp_path / "ped.resin"
    code = tracs(
        [
            "agent",
            "write",
            str(reg),
            "--coder-model",
            "c",
            "--base-url",
            server.url,
            "-o",
            str(out),
            "--max-iterations",
            "2",
            *FAST,
        ]
    )
    err = capsys.readouterr().err
    assert code == 1 and not out.exists() and "no candidate accepted in 2 iterations" in err
    candidate = tmp_path / "ped.candidate.resin"
    assert f"the best candidate (iteration 2) is kept at {candidate}" in err
    text = candidate.read_text()
    assert "# not accepted: does not compile" in text and SYNTAX_ERROR.strip() in text


def test_benchmark_killed_midway_resumes_without_redoing_finished_runs(fake_key: str, tmp_path: Path) -> None:
    regs = tmp_path / "regs"
    regs.mkdir()
    for name in ("a_ped", "b_ped"):
        (regs / f"{name}.txt").write_text(REGULATION)
    out = tmp_path / "bench"
    with ChatServer(default=_pass_all(delay=0.3)) as server:
        argv = [
            "agent",
            "benchmark",
            "--regulations",
            str(regs),
            "--models",
            "m1",
            "--seeds",
            "1",
            "2",
            "--out",
            str(out),
            "--base-url",
            server.url,
            *FAST,
        ]
        env = dict(os.environ, **{KEY_ENV: FAKE_KEY})
        proc = subprocess.Popen(
            [sys.executable, "-m", "tracs_plugins.cli", *argv],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        first = out / "m1" / "a_ped.seed1.trace.json"
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if first.is_file() and load_trace(first)["status"] == "finished":
                break
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        finished = {
            p: p.stat().st_mtime_ns
            for p in out.rglob("*.trace.json")
            if load_trace(p)["status"] == "finished"
        }
        assert first in finished and len(finished) < 4  # killed midway
        before = server.count()
        assert tracs(argv) == 0
        again = server.count() - before
        # every run takes 2 requests (coder, judge): only the unfinished runs were asked again
        assert again == 2 * (4 - len(finished))
        assert all(p.stat().st_mtime_ns == m for p, m in finished.items())  # finished traces untouched
        traces = sorted(out.rglob("*.trace.json"))
        assert len(traces) == 4 and all(load_trace(p)["status"] == "finished" for p in traces)
        assert len(list(out.rglob("*.resin"))) == 4
        before = server.count()
        assert tracs(argv) == 0 and server.count() == before  # a third run does nothing
    assert tracs(["agent", "table", str(out)]) == 0
    assert "| m1 | 4 | 2 | 1.000 (4/4) | 1.000 (4/4) |" in (out / "table2.md").read_text()
    assert_no_key(tmp_path)


def test_annotate_reads_answers_from_stdin_and_resumes(server, clients, tmp_path: Path) -> None:
    from tracs_plugins.agentic.loop import write_rules

    server.script("coder", [answer(SYNTAX_ERROR), answer(CORRECT)])
    server.script("judge", [verdict(False), verdict(True)])
    coder, judge = clients()
    path = tmp_path / "traces" / "ped.seed1.trace.json"
    write_rules(REGULATION, coder, judge, trace_path=path)
    shown = io.StringIO()
    assert annotate(tmp_path / "traces", io.StringIO("maybe\nn\n"), shown) == 1  # input ends after one answer
    assert "please answer y, n or skip" in shown.getvalue() and load_annotations(path) == {1: False}
    assert annotate(tmp_path / "traces", io.StringIO("y\n"), io.StringIO()) == 1  # only iteration 2 is asked
    assert load_annotations(path) == {1: False, 2: True}
    assert json.loads(annotations_path(path).read_text())["iterations"] == {"1": False, "2": True}
    assert annotate(tmp_path / "traces", io.StringIO("skip\nskip\n"), io.StringIO(), redo=True) == 2
    assert load_annotations(path) == {1: None, 2: None}


def test_annotate_command_reads_stdin(server, clients, tmp_path: Path, monkeypatch, capsys) -> None:
    from tracs_plugins.agentic.loop import write_rules

    server.script("coder", [answer(CORRECT)])
    server.script("judge", [verdict(True)])
    coder, judge = clients()
    path = tmp_path / "ped.seed1.trace.json"
    write_rules(REGULATION, coder, judge, trace_path=path)
    monkeypatch.setattr(sys, "stdin", io.StringIO("y\n"))
    assert tracs(["agent", "annotate", str(tmp_path)]) == 0
    assert "1 answer(s) stored" in capsys.readouterr().out and load_annotations(path) == {1: True}


def test_coder_and_judge_on_different_endpoints(fake_key: str, tmp_path: Path) -> None:
    reg = tmp_path / "ped.txt"
    reg.write_text(REGULATION)
    with ChatServer() as coder_server, ChatServer() as judge_server:
        coder_server.script("coder", [answer(CORRECT)])
        judge_server.script("judge", [verdict(True)])
        assert (
            tracs(
                [
                    "agent",
                    "write",
                    str(reg),
                    "--coder-model",
                    "c",
                    "--judge-model",
                    "j",
                    "--base-url",
                    coder_server.url,
                    "--judge-base-url",
                    judge_server.url,
                    "-o",
                    str(tmp_path / "o.resin"),
                    *FAST,
                ]
            )
            == 0
        )
        assert (coder_server.count(), judge_server.count()) == (1, 1)
        assert judge_server.requests[0]["body"]["model"] == "j"


def test_a_failing_run_does_not_stop_the_batch(fake_key: str, tmp_path: Path, capsys) -> None:
    regs = tmp_path / "regs"
    regs.mkdir()
    (regs / "ped.txt").write_text(REGULATION)

    def reply(role: str, body: dict) -> dict:
        if body["model"] == "broken":
            return {"status": 500}
        return _pass_all()(role, body)

    with ChatServer(default=reply) as server:
        argv = [
            "agent",
            "benchmark",
            "--regulations",
            str(regs),
            "--models",
            "broken",
            "good",
            "--seeds",
            "1",
            "--out",
            str(tmp_path / "out"),
            "--base-url",
            server.url,
            "--retries",
            "1",
            *FAST,
        ]
        assert tracs(argv) == 0
    assert "2 run(s) done, 0 skipped (finished before), 1 accepted, 1 broke off" in capsys.readouterr().out
    broken = load_trace(tmp_path / "out" / "broken" / "ped.seed1.trace.json")
    assert broken["status"] == "error" and "HTTP 500" in broken["error"]
    assert load_trace(tmp_path / "out" / "good" / "ped.seed1.trace.json")["accepted"]


def test_a_program_lost_between_trace_and_resin_is_restored_on_resume(fake_key: str, tmp_path: Path) -> None:
    """A kill after the finished trace but before the ``.resin`` loses nothing: the re-run writes it."""
    regs = tmp_path / "regs"
    regs.mkdir()
    (regs / "a_ped.txt").write_text(REGULATION)
    out = tmp_path / "bench"
    with ChatServer(default=_pass_all()) as server:
        argv = ["agent", "benchmark", "--regulations", str(regs), "--models", "m1", "--seeds", "1",
                "--out", str(out), "--base-url", server.url, *FAST]
        assert tracs(argv) == 0
        program = out / "m1" / "a_ped.seed1.resin"
        text = program.read_text()
        program.unlink()  # as if killed right after the trace was written
        before = server.count()
        assert tracs(argv) == 0 and server.count() == before  # nothing asked again
        assert program.read_text() == text
