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


LANG_OPS = ["<", "<=", ">", ">=", "==", "!="]
CATEGORIES = ["c0", "c1", "c2"]


@st.composite
def language_programs(draw) -> str:
    """Random stratified programs over the wider language: variables ranging over declared
    sources (``X`` bound by ``sel(X)`` facts), ==/!=, categorical sources, atom-vs-atom
    comparisons (Numbers freely; one Density pair whose atoms appear nowhere else)."""
    lines = ['dist(a) <- source("/dist/a", Density).', 'dist(b) <- source("/dist/b", Density).',
             'num(a) <- source("/num/a", Number).', 'num(b) <- source("/num/b", Number).',
             'flag(a) <- source("/flag/a", Probability).', 'flag(b) <- source("/flag/b", Probability).',
             '{c0, c1, c2} <- source("/cat", Categorical).',
             'px <- source("/px", Density).', 'py <- source("/py", Density).']
    constants = draw(st.sets(st.sampled_from(["a", "b"]), min_size=1))
    if draw(st.integers(0, 9)) == 0:  # a constant no source declares: refused where a rule reaches it
        constants.add("z")
    lines += [f"sel({c})." for c in sorted(constants)]
    groups = [[f"g{g}_{i}" for i in range(draw(st.integers(1, 2)))] for g in range(draw(st.integers(1, 3)))]

    def literal(level: int) -> tuple[str, bool]:
        choice = draw(st.sampled_from(["flag", "dist", "num", "pair", "pair", "cat", "dpair", "derived", "derived"]))
        neg = "not " if draw(st.booleans()) else ""
        arg = draw(st.sampled_from(["X", "a", "b"]))
        if choice == "flag":
            return f"{neg}flag({arg})", arg == "X"
        if choice in ("dist", "num"):
            op, t = draw(st.sampled_from(LANG_OPS)), draw(st.sampled_from(THRESHOLDS))
            return f"{neg}{choice}({arg}) {op} {t:g}", arg == "X"
        if choice == "pair":
            other = draw(st.sampled_from(["num(a)", "num(b)", "3"]))
            return f"{neg}num({arg}) {draw(st.sampled_from(LANG_OPS))} {other}", arg == "X"
        if choice == "dpair":
            return f"{neg}px {draw(st.sampled_from(['<', '>', '<=', '>=']))} py", False
        if choice == "cat":
            return f"{neg}{draw(st.sampled_from(CATEGORIES))}", False
        lower = [a for g in groups[:level] for a in g]
        if neg and lower:
            return "not " + draw(st.sampled_from(lower)), False
        return draw(st.sampled_from([a for g in groups[:level + 1] for a in g])), False

    for level, group in enumerate(groups):
        for atom in group:
            for _ in range(draw(st.integers(1, 3))):
                items = [literal(level) for _ in range(draw(st.integers(1, 3)))]
                body = [text for text, _ in items]
                if any(uses for _, uses in items):
                    body.insert(0, "sel(X)")
                body_text = " and ".join(body)
                if draw(st.integers(0, 4)) == 0:
                    lines.append(f"{atom} <- P({draw(st.sampled_from([0.25, 0.5, 0.9]))}) if {body_text}.")
                else:
                    lines.append(f"{atom} if {body_text}.")
    lines.append(f'{groups[-1][-1]} -> target("/t").')
    return "\n".join(lines) + "\n"


@st.composite
def language_values(draw) -> dict:
    """Values for :func:`language_programs`: every density family, point masses, ties, categories."""
    from tracs_plugins.sources import Exponential, LogNormal, Uniform

    number = st.one_of(st.sampled_from(THRESHOLDS), st.sampled_from(THRESHOLDS), st.floats(-1.0, 5.0))

    def density():
        family = draw(st.sampled_from(["normal", "lognormal", "exponential", "uniform"]))
        if family == "normal":
            return Normal(draw(number), draw(st.one_of(st.just(0.0), st.floats(0.05, 3.0))))
        if family == "lognormal":
            return LogNormal(draw(st.floats(-1.0, 1.5)), draw(st.one_of(st.just(0.0), st.floats(0.05, 1.0))))
        if family == "exponential":
            return Exponential(draw(st.floats(0.05, 3.0)))
        low = draw(number)
        return Uniform(low, low + draw(st.one_of(st.just(0.0), st.floats(0.1, 4.0))))

    values: dict = {"dist(a)": density(), "dist(b)": density(), "num(a)": draw(number), "num(b)": draw(number),
                    "flag(a)": draw(st.floats(0.0, 1.0)), "flag(b)": draw(st.floats(0.0, 1.0))}
    for key in ("px", "py"):
        values[key] = Normal(draw(number), draw(st.one_of(st.just(0.0), st.floats(0.05, 3.0))))
    weights = [draw(st.floats(0.0, 1.0)) for _ in CATEGORIES]
    total = sum(weights)
    if total == 0:
        weights, total = [1.0, 0.0, 0.0], 1.0
    values.update({c: w / total for c, w in zip(CATEGORIES, weights, strict=True)})
    return values
