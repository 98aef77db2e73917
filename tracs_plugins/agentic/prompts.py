"""The coder's and the judge's prompts, built from the one vocabulary table.

The atom list is generated from :mod:`tracs_plugins.vocabulary`, so the prompts, the Resin
checker and the StaR Map can never disagree about which atoms exist. The dialect section
describes what this project's Resin front end accepts (docs/resin.md).
"""

from __future__ import annotations

import hashlib

from tracs_plugins import vocabulary as voc

__all__ = [
    "JUDGE_SCHEMA",
    "coder_system_prompt",
    "digest",
    "first_coder_message",
    "judge_messages",
    "judge_repair_message",
    "judge_system_prompt",
    "revision_message",
]

_FEATURE_TEXT = {
    "drivable_area": "the road surface (union of all lanes)",
    "vehicle_lane": "lanes open to all traffic",
    "bus_lane": "lanes reserved for buses",
    "bike_lane": "lanes reserved for cyclists",
    "vehicle_lane_centerline": "centre lines of vehicle lanes",
    "bus_lane_centerline": "centre lines of bus lanes",
    "bike_lane_centerline": "centre lines of bike lanes",
    "focal_lane": "centre line of the focal agent's own lane (distance > 100 if unknown)",
    "solid_line": "solid lane markings (not to be crossed)",
    "dashed_line": "dashed lane markings (may be crossed)",
    "intersection": "intersection areas",
    "crossing": "pedestrian crossings (crosswalks)",
}


def _vocabulary_section() -> str:
    lines = ["Feature types X (map):"]
    lines += [f"  - {f}: {_FEATURE_TEXT.get(f, f)}" for f in voc.MAP_FEATURES]
    lines.append(
        "Feature types X (other traffic participants at the same time step): " + ", ".join(voc.AGENT_FEATURES)
    )
    lines.append(
        "Relations, for every feature type X (write the feature type literally, e.g. over(bike_lane)):"
    )
    for name, kind in voc.RELATIONS.items():
        entry = voc.lookup(voc.atom_key(name, voc.FEATURE_TYPES[0]))
        what = entry.description if entry else name
        form = "a number in metres, compare it with < <= > >=" if kind.is_numeric else "true or false"
        lines.append(f"  - {name}(X): {what} ({form})")
    lines.append("The focal agent's state (numbers, compare them with < <= > >=):")
    lines += [f"  - {name}: in {unit}" for name, (_, unit) in voc.KINEMATICS.items()]
    lines.append("The focal agent's class (true or false): " + ", ".join(voc.CONTEXT_ATOMS))
    return "\n".join(lines)


_DIALECT = """\
Resin, as this verifier accepts it:
  - Every statement ends with a full stop. Comments start with # and run to the end of the line.
  - A rule: `head if literal and literal and ... .` A literal is an atom, `not atom`, or a comparison
    `atom OP number` with OP one of < <= > >= (e.g. `speed <= 30`). Numbers are plain decimals.
  - There is no `or`: write one rule per alternative with the same head.
  - An implication "if A then B" is "not A or B": two rules, `ok if not A.` and `ok if B.`
    "if A and C then B" becomes three rules: `ok if not A.`, `ok if not C.`, `ok if B.`
  - Negation is negation as failure; no atom may depend on its own negation.
  - Helper atoms are lower-case names you define by rules; every atom you use must be a
    vocabulary atom or defined by one of your rules.
  - The atoms above are bound automatically: do NOT write source(...) lines for them.
  - Optional: facts `special(bike_lane).` and upper-case variables make rules first-order,
    e.g. `on_special if special(X) and over(X).`; every variable must occur in a positive literal.
  - Optional: a probabilistic rule `head <- P(0.8) if body.` derives head with probability 0.8.
  - Not available: arithmetic, comparing two atoms, == or !=, nested terms, aggregates, constraints.
  - The result is the atom `landscape`: it must be true exactly when the behaviour complies.
    End the program with the rules for `landscape` and the line `landscape -> target("/landscape").`"""

_EXAMPLE = """\
Example regulation: "Keep off bus lanes. Near a crossing (closer than 10 m), do not exceed 20 km/h."
Example answer:
# bus lanes are off limits
off_bus_lane if not over(bus_lane).
# implication: near a crossing -> slow
slow_near_crossing if distance(crossing) >= 10.
slow_near_crossing if speed <= 20.
landscape if off_bus_lane and slow_near_crossing.
landscape -> target("/landscape")."""


def coder_system_prompt() -> str:
    """The coder's system prompt: task, vocabulary, dialect, an example, the output contract."""
    return "\n\n".join(
        [
            "You translate traffic regulations written in plain language into programs in Resin, a "
            "probabilistic first-order logic language. The program decides, for one state of one road user "
            "(the focal agent) at one time step, whether that state complies with the regulation.",
            "Vocabulary (the only atoms that carry data):\n" + _vocabulary_section(),
            _DIALECT,
            "Rules that apply to one class of road user must not constrain the others: guard them, e.g. "
            "`cyclist_ok if not is_cyclist.` plus the rules that hold for cyclists.",
            _EXAMPLE,
            "Answer with the Resin program only: no explanation, no Markdown fences. Use comments inside the "
            "program to say which sentence of the regulation a rule encodes.",
        ]
    )


_JUDGE_TASK = """\
You review Resin programs that encode traffic regulations. You get a regulation in plain
language and a candidate program; decide whether the program means what the regulation says.
Another tool checks syntax; you check meaning."""

_JUDGE_CRITERIA = """\
Reject (verdict false) when the program:
  - inverts an implication (e.g. encodes 'if slow then near a crossing' for
    'near a crossing, be slow');
  - contradicts the regulation (wrong threshold direction, wrong class, a missing guard so that
    a rule for one class constrains all others, a sentence of the regulation left out);
  - uses atoms outside the vocabulary or misspells a feature type (e.g. over(bikelane),
    distance(person));
  - is an empty tautology or a contradiction (e.g. `landscape if a.` plus `landscape if not a.`).

Accept (verdict true) reasonable approximations a careful human would accept: the vocabulary
cannot express everything (intent, signals, signs); strict versus non-strict comparisons, small
extra helper atoms and a sensible choice of relation (over versus intersects) are fine. Prefer
accepting a rough but correct program to asking for another round."""

_JUDGE_FORMAT = """\
Answer with one JSON object and nothing else: {"verdict": true or false, "critique": "..."}.
The critique names the rule that is wrong and how to fix it; when accepting, say briefly why."""


def judge_system_prompt() -> str:
    """The judge's system prompt: what to check, what to let pass, the verdict's JSON form."""
    vocabulary = "Vocabulary the program may use:\n" + _vocabulary_section()
    return "\n\n".join([_JUDGE_TASK, vocabulary, _DIALECT, _JUDGE_CRITERIA, _JUDGE_FORMAT])


#: The judge's answer as a JSON schema (sent as response_format where the server supports it).
JUDGE_SCHEMA: dict = {
    "type": "json_schema",
    "json_schema": {
        "name": "verdict",
        "strict": True,
        "schema": {
            "type": "object",
            "properties": {"verdict": {"type": "boolean"}, "critique": {"type": "string"}},
            "required": ["verdict", "critique"],
            "additionalProperties": False,
        },
    },
}


def first_coder_message(regulation: str) -> str:
    return f"Regulation:\n{regulation.strip()}\n\nWrite the Resin program."


def revision_message(parts: list[tuple[str, str]], truncated: bool = False) -> str:
    """The feedback of one rejected iteration: (section title, text) pairs, failing sections only."""
    lines = ["Your program was rejected. Revise it and answer with the complete corrected program only."]
    if truncated:
        lines.append("Your answer was cut off (the token limit was reached): write a shorter program.")
    for title, text in parts:
        lines.append(f"\n{title}:\n{text.strip()}")
    return "\n".join(lines)


def judge_messages(regulation: str, program: str) -> list[dict[str, str]]:
    """The judge's whole conversation: it is stateless and sees only the regulation and the candidate."""
    return [
        {"role": "system", "content": judge_system_prompt()},
        {
            "role": "user",
            "content": f"Regulation:\n{regulation.strip()}\n\nCandidate program:\n{program.strip()}",
        },
    ]


def judge_repair_message(error: str) -> str:
    return (
        f"Your answer could not be read as the required JSON ({error}). Reply with exactly one JSON object "
        '{"verdict": true or false, "critique": "..."} and nothing else.'
    )


def digest(text: str) -> str:
    """A short SHA-256 of a prompt, so traces say which prompt version produced them."""
    return "sha256:" + hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]
