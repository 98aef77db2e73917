"""Hypothesis strategies: random stratified Resin programs and random point values."""

from __future__ import annotations

from hypothesis import strategies as st

from tracs_plugins.sources import Normal

BOOLEANS = ["b0", "b1", "b2", "b3"]
THRESHOLDS = [1.0, 2.0, 3.0]
OPS = ["<", "<=", ">", ">="]


@st.composite
def programs(draw) -> str:
    """A random program, stratified by construction: atoms come in groups; a rule may use
    any atom of its own or a lower group positively (so positive loops occur) and only
    atoms of lower groups negatively."""
    n_groups = draw(st.integers(1, 3))
    groups = [[f"h{g}_{i}" for i in range(draw(st.integers(1, 2)))] for g in range(n_groups)]
    lines = [f'{b} <- source("/b/{b}", Probability).' for b in BOOLEANS]
    lines.append('d0 <- source("/d/0", Density).')
    lines.append('n0 <- source("/n/0", Number).')

    def literal(level: int) -> str:
        choice = draw(st.sampled_from(["bool", "bool", "cmp", "ctx", "derived", "derived"]))
        negated = draw(st.booleans())
        if choice == "cmp":
            atom = draw(st.sampled_from(["d0", "n0"]))
            text = f"{atom} {draw(st.sampled_from(OPS))} {draw(st.sampled_from(THRESHOLDS)):g}"
            return f"not {text}" if negated and draw(st.booleans()) else text
        if choice == "ctx":
            return ("not " if negated else "") + "is_bus"
        if choice == "derived":
            lower = [a for g in groups[:level] for a in g]
            if negated and lower:
                return "not " + draw(st.sampled_from(lower))
            same = [a for g in groups[:level + 1] for a in g]
            return draw(st.sampled_from(same))
        return ("not " if negated else "") + draw(st.sampled_from(BOOLEANS))

    for level, group in enumerate(groups):
        for atom in group:
            for _ in range(draw(st.integers(1, 3))):
                body = " and ".join(literal(level) for _ in range(draw(st.integers(1, 3))))
                if draw(st.integers(0, 4)) == 0:
                    p = draw(st.sampled_from([0.0, 0.25, 0.5, 0.9, 1.0]))
                    lines.append(f"{atom} <- P({p}) if {body}.")
                else:
                    lines.append(f"{atom} if {body}.")
    target = groups[-1][-1]
    lines.append(f'{target} -> target("/t").')
    return "\n".join(lines) + "\n"


@st.composite
def point_values(draw) -> dict:
    """Values for every source of :func:`programs`, with the edge cases (0, 1, ties, std 0)."""
    prob = st.one_of(st.sampled_from([0.0, 1.0, 0.5]), st.floats(0.0, 1.0))
    values = {b: draw(prob) for b in BOOLEANS}
    number = st.one_of(st.sampled_from(THRESHOLDS), st.floats(-1.0, 5.0))
    values["d0"] = Normal(draw(number), draw(st.one_of(st.just(0.0), st.floats(0.05, 3.0))))
    values["n0"] = draw(number)
    values["is_bus"] = draw(st.one_of(st.sampled_from([0.0, 1.0]), st.floats(0.0, 1.0)))
    return values
