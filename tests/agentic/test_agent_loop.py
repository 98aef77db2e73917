"""The coder / judge / verifier loop against a real chat-completions server on loopback."""

from __future__ import annotations

import json
from pathlib import Path

from agent_support import FAKE_KEY, assert_no_key
from chat_server import answer, verdict
from programs import CORRECT, INVERTED, REGULATION, SYNTAX_ERROR, TAUTOLOGY, UNKNOWN_ATOM

from tracs_plugins.agentic.loop import trim_history, write_rules
from tracs_plugins.agentic.trace import load_trace
from tracs_plugins.rules.cli import check_file


def test_loop_converges_in_four_iterations_and_the_trace_records_each_step(
    server, clients, tmp_path: Path
) -> None:
    server.script("coder", [answer(SYNTAX_ERROR), answer(UNKNOWN_ATOM), answer(INVERTED), answer(CORRECT)])
    server.script(
        "judge",
        [
            verdict(True),
            verdict(True),
            verdict(False, "INVERTED: the road rule is reversed"),
            verdict(True, "faithful"),
        ],
    )
    coder, judge = clients()
    trace_path = tmp_path / "ped.trace.json"
    run = write_rules(REGULATION, coder, judge, max_iterations=10, name="ped", trace_path=trace_path, seed=7)

    assert run.accepted and run.program == CORRECT
    assert [it["accepted"] for it in run.iterations] == [False, False, False, True]
    trace = load_trace(trace_path)
    assert (
        trace["status"] == "finished"
        and trace["accepted_iteration"] == 4
        and trace["final_program"] == CORRECT
    )
    its = trace["iterations"]
    # 1: syntax error, located with the offending text and a hint
    d1 = [d for d in its[0]["verifier"]["diagnostics"] if d["severity"] == "error"]
    assert not its[0]["verifier"]["compiled"] and d1[0]["code"] == "syntax"
    assert (d1[0]["line"], d1[0]["column"], d1[0]["text"]) == (2, 1, "slow") and d1[0]["hint"]
    assert its[0]["probe"] is None
    # 2: unknown atom, with a did-you-mean hint
    d2 = [d for d in its[1]["verifier"]["diagnostics"] if d["severity"] == "error"]
    assert [d["code"] for d in d2] == ["undefined-atom"] and d2[0]["text"] == "distance(crosswalk)"
    assert (d2[0]["line"], d2[0]["column"]) == (5, 12) and "crossing" in d2[0]["hint"]
    # 3: compiles and probes fine, the judge fails it
    assert its[2]["verifier"]["compiled"] and its[2]["probe"]["ok"] and not its[2]["judge"]["verdict"]
    # 4: everything passes
    assert its[3]["verifier"]["compiled"] and its[3]["probe"]["ok"] and its[3]["judge"]["verdict"]
    assert all(it["coder"]["prompt_tokens"] == 100 and it["judge"]["completion_tokens"] == 20 for it in its)
    assert trace["totals"]["tokens"] == 4 * 2 * 120 and trace["totals"]["iterations"] == 4
    assert (
        trace["settings"]["coder"]["temperature"] == 0.3 and trace["settings"]["judge"]["temperature"] == 0.0
    )
    assert trace["settings"]["prompts"]["coder_system"].startswith("sha256:")

    # what the coder saw: the feedback of the previous iteration, verbatim diagnostics included
    coder_requests = [r["body"] for r in server.requests if r["role"] == "coder"]
    assert len(coder_requests) == 4 and server.count("judge") == 4
    second = coder_requests[1]["messages"]
    assert second[-1]["role"] == "user" and "line 2, column 1" in second[-1]["content"]
    assert "distance(crosswalk)" in coder_requests[2]["messages"][-1]["content"]
    assert "INVERTED" in coder_requests[3]["messages"][-1]["content"]
    assert all(b["temperature"] == 0.3 and b["seed"] == 7 for b in coder_requests)
    # the judge is stateless: system + one user message with the regulation and the candidate
    for r in (r["body"] for r in server.requests if r["role"] == "judge"):
        assert len(r["messages"]) == 2 and REGULATION in r["messages"][1]["content"]
        assert r["temperature"] == 0.0 and r["response_format"]["type"] == "json_schema"
    assert server.requests[0]["authorization"] == f"Bearer {FAKE_KEY}"  # the key was used ...
    assert_no_key(tmp_path)  # ... and written nowhere

    out = tmp_path / "ped.resin"
    out.write_text(run.program)
    diagnostics, summary = check_file(str(out))  # what `tracs rules check` runs
    assert summary is not None and not any(d.is_error for d in diagnostics)


def test_probe_rejects_a_tautology_the_judge_passed(server, clients, tmp_path: Path) -> None:
    server.script("coder", [answer(TAUTOLOGY), answer(CORRECT)])
    server.script("judge", [verdict(True), verdict(True)])
    coder, judge = clients()
    run = write_rules(REGULATION, coder, judge, trace_path=tmp_path / "t.trace.json")
    assert run.accepted and len(run.iterations) == 2
    first = run.iterations[0]
    assert first["verifier"]["compiled"] and first["judge"]["verdict"] and not first["accepted"]
    assert not first["probe"]["ok"] and "tautology" in first["probe"]["findings"][0]
    assert first["probe"]["target_range"]["landscape"] == [1.0, 1.0]
    sent = [r for r in server.requests if r["role"] == "coder"][1]["body"]["messages"][-1]["content"]
    assert "Semantic probe" in sent and "tautology" in sent


def test_budget_spent_gives_a_finished_unaccepted_run(server, clients, tmp_path: Path) -> None:
    server.script("coder", [answer(SYNTAX_ERROR)] * 3)
    server.script("judge", [verdict(False, "no")] * 3)
    coder, judge = clients()
    run = write_rules(REGULATION, coder, judge, max_iterations=3, trace_path=tmp_path / "t.trace.json")
    assert not run.accepted and run.program is None and len(run.iterations) == 3
    trace = json.loads((tmp_path / "t.trace.json").read_text())
    assert trace["status"] == "finished" and not trace["accepted"] and trace["final_program"] == SYNTAX_ERROR


def test_coder_history_is_trimmed_to_system_first_prompt_and_last_cycles(server, clients) -> None:
    server.script("coder", [answer(SYNTAX_ERROR)] * 5 + [answer(CORRECT)])
    server.script("judge", [verdict(False, f"critique {i}") for i in range(5)] + [verdict(True)])
    coder, judge = clients()
    run = write_rules(REGULATION, coder, judge, history_cycles=2)
    assert run.accepted and len(run.iterations) == 6
    sent = [r["body"]["messages"] for r in server.requests if r["role"] == "coder"]
    assert [len(m) for m in sent] == [2, 4, 6, 6, 6, 6]
    last = sent[-1]
    assert last[0]["role"] == "system" and REGULATION in last[1]["content"]
    assert "critique 4" in last[-1]["content"] and "critique 3" in last[-3]["content"]
    assert not any("critique 2" in m["content"] for m in last)
    assert run.iterations[-1]["coder"]["messages_trimmed"] == 6


def test_trim_history_keeps_head_and_tail() -> None:
    msgs = [{"role": "system", "content": "s"}, {"role": "user", "content": "u"}] + [
        {"role": r, "content": str(i)} for i in range(6) for r in ("assistant", "user")
    ]
    assert trim_history(msgs, 1) == msgs[:2] + msgs[-2:]
    assert trim_history(msgs, 0) == msgs[:2]
    assert trim_history(msgs, 99) == msgs


SPEED_ONLY = """\
slow if not is_pedestrian.
slow if speed <= 5.
landscape if slow.
landscape -> target("/landscape").
"""


def test_an_ignored_mention_the_judge_passed_is_a_warning_not_a_revision(server, clients, tmp_path: Path) -> None:
    server.script("coder", [answer(SPEED_ONLY)])
    server.script("judge", [verdict(True)])
    coder, judge = clients()
    run = write_rules(REGULATION, coder, judge, trace_path=tmp_path / "t.trace.json")
    assert run.accepted and len(run.iterations) == 1 and run.program == SPEED_ONLY
    first = run.iterations[0]
    assert not first["probe"]["ok"] and not first["probe"]["degenerate"]
    assert first["warnings"] and any("drivable area" in w for w in first["warnings"])
    assert load_trace(tmp_path / "t.trace.json")["warnings"] == first["warnings"]


def test_when_the_budget_is_spent_the_best_candidate_is_recorded(server, clients, tmp_path: Path) -> None:
    server.script("coder", [answer(SYNTAX_ERROR), answer(INVERTED), answer(SYNTAX_ERROR)])
    server.script("judge", [verdict(False, "no")] * 3)
    coder, judge = clients()
    run = write_rules(REGULATION, coder, judge, max_iterations=3, trace_path=tmp_path / "t.trace.json")
    best = run.trace["best_candidate"]
    assert not run.accepted and best["iteration"] == 2 and best["program"] == INVERTED  # the one that compiled
    assert best["not_accepted_because"] == ["judge: no"]
