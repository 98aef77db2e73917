"""The parts on their own: prompts from the vocabulary, answer unwrapping, verifier, probe, regulations."""

from __future__ import annotations

from pathlib import Path

import pytest

from tracs_plugins import vocabulary as voc
from tracs_plugins.agentic.client import RetryPolicy
from tracs_plugins.agentic.probe import mentioned_groups, probe
from tracs_plugins.agentic.prompts import coder_system_prompt, judge_system_prompt
from tracs_plugins.agentic.text import JudgeParseError, extract_program, parse_verdict
from tracs_plugins.agentic.verifier import format_diagnostics, verify
from tracs_plugins.resin import compile_program, load_rules

REGULATIONS = Path(__file__).resolve().parents[2] / "configs" / "regulations"
#: the paper's seven components -> the shipped hand-written program of the same meaning
COMPONENTS = {
    "pedestrians": "pedestrians",
    "cyclists": "cyclists",
    "motorcyclists": "motorcyclists",
    "buses": "buses",
    "lane_exclusivity": "lanes",
    "following_distance": "vehicles",
    "minimum_distance": "safety_distances",
}
GENERAL = ("speed_limits", "stop_lines_and_crossings", "lane_keeping", "solid_line_crossings")


def test_prompts_list_every_vocabulary_atom() -> None:
    for prompt in (coder_system_prompt(), judge_system_prompt()):
        for name in (*voc.FEATURE_TYPES, *voc.RELATIONS, *voc.KINEMATICS, *voc.CONTEXT_ATOMS):
            assert name in prompt, name
        assert 'landscape -> target("/landscape")' in prompt
    assert '"verdict"' in judge_system_prompt()


def test_answers_are_unwrapped() -> None:
    assert extract_program("<think>a.\nb.</think>\nx if y.") == "x if y.\n"
    assert extract_program("<think>never closed, cut off") == ""
    assert extract_program("Sure:\n```prolog\nx if y.\n```\nbye") == "x if y.\n"
    assert extract_program("```\nx if y.") == "x if y.\n"  # an unclosed fence
    assert parse_verdict('Verdict: {"verdict": "false", "critique": "c"} hope this helps') == (False, "c")
    assert parse_verdict('<think>{"verdict": true}</think>{"verdict": false, "critique": ""}') == (False, "")
    with pytest.raises(JudgeParseError, match="no JSON object"):
        parse_verdict("PASS")
    with pytest.raises(JudgeParseError, match="'verdict' must be"):
        parse_verdict('{"verdict": "maybe"}')


def test_verifier_reports_located_diagnostics_with_text_and_hint() -> None:
    r = verify("ok if speed < 5 or over(crossing).\nlandscape if ok.\n")
    assert not r.compiled
    (d,) = [d for d in r.diagnostics if d["severity"] == "error"]
    assert (d["line"], d["column"], d["text"], d["code"]) == (1, 17, "or", "syntax") and "no 'or'" in d[
        "hint"
    ]
    assert "    ok if speed < 5 or over(crossing).\n                    ^^" in format_diagnostics(
        r.diagnostics
    )
    made_up = verify(
        'foo <- source("/x", Probability).\nlandscape if foo.\nlandscape -> target("/landscape").\n'
    )
    assert not made_up.compiled and made_up.diagnostics[0]["code"] == "not-in-vocabulary"
    assert verify("").diagnostics[0]["code"] == "empty-program"
    ok = verify(Path(load_rules("pedestrians").path).read_text())
    assert ok.compiled and ok.program is not None and "is_pedestrian" in ok.summary


def test_probe_flags_constant_targets() -> None:
    taut = probe(compile_program("landscape if speed <= 5.\nlandscape if speed > 5.\n"), "be slow")
    assert not taut.ok and "tautology" in taut.findings[0]
    never = probe(compile_program("landscape if over(crossing) and not over(crossing).\n"), "x")
    assert not never.ok and "contradiction" in never.findings[0]
    assert probe(compile_program("landscape if speed <= 5.\n"), "at most 5 km/h").ok


@pytest.mark.parametrize("component", sorted(COMPONENTS))
def test_regulations_are_expressible_and_the_shipped_programs_pass_the_probe(component: str) -> None:
    text = (REGULATIONS / f"{component}.txt").read_text()
    result = probe(load_rules(COMPONENTS[component]), text)
    if component == "following_distance":
        # The paper's vehicle rule: `distance(vehicle) > 5` implies `>= 2`, so its no-acceleration
        # clause never matters (docs/resin.md): the probe finds the program ignores the acceleration.
        assert not result.ok and "acceleration" in result.findings[0]
    else:
        assert result.ok, result.findings
    assert mentioned_groups(text), "the regulation names nothing the vocabulary knows"


def test_general_regulations_exist_and_name_vocabulary_things() -> None:
    for name in GENERAL:
        groups = mentioned_groups((REGULATIONS / f"{name}.txt").read_text())
        assert groups, name


def test_retry_policy_is_bounded_and_honours_retry_after() -> None:
    import random

    p = RetryPolicy(max_retries=9, base_delay=1.0, max_delay=8.0)
    rng = random.Random(0)
    delays = [p.delay(i, None, rng) for i in range(8)]
    assert all(0.5 * min(8.0, 2**i) <= d <= min(8.0, 2**i) for i, d in enumerate(delays))
    assert p.delay(0, 3.0, rng) == 3.0 and p.delay(0, 100.0, rng) == 8.0
    with pytest.raises(ValueError, match="Expected"):
        RetryPolicy(timeout=0)


@pytest.mark.parametrize("text, named, not_named", [
    ("Cyclists must not ride faster than 20 km/h within 10 m of a pedestrian crossing.",
     {"crossing", "cyclist", "speed"}, {"pedestrian"}),
    ("Pedestrians must use the pedestrian crossing.", {"crossing", "pedestrian"}, set()),
    ("Buses must use the bus lane where one exists.", {"bus lane", "bus"}, set()),
    ("No car may drive in a bus lane or a bike lane.", {"bus lane", "bike lane"}, {"bus", "cyclist"}),
    ("Vehicles must stay on the drivable area and never cross a solid line at an intersection.",
     {"drivable area", "solid line", "intersection"}, set()),
])
def test_multi_word_names_are_read_before_their_words(text, named, not_named) -> None:
    groups = mentioned_groups(text)
    assert named <= set(groups), groups
    assert not (not_named & set(groups)), groups
    assert groups.get("crossing", {"distance(crossing)"}) >= {"distance(crossing)"}


def test_a_correct_program_for_a_held_out_regulation_passes_the_probe() -> None:
    """The regulation that made the loop reject a right program: 'pedestrian crossing' is no pedestrian."""
    text = "Cyclists must not ride faster than 20 km/h within 10 m of a pedestrian crossing."
    program = compile_program(
        'distance(crossing) <- source("/star_map/distance/crossing", Density).\n'
        'speed <- source("/sensors/speed", Number).\n'
        "ok if not is_cyclist.\nok if distance(crossing) >= 10.\nok if speed <= 20.\n"
        'ok -> target("/landscape").\n')
    result = probe(program, text)
    assert result.ok, result.findings
