"""The semantic probe: does the compiled program behave like a rule at all?

A program can compile and please a judge and still be degenerate: its target is 1 for
every input (a tautology: it allows everything) or 0 (a contradiction), or it ignores
something the regulation names ("pedestrians", "bike lane", "km/h"). The probe evaluates
the compiled program, vectorised, on a few thousand random source values of the kinds the
evaluator takes (probabilities, Normal(mean, std), numbers, one-hot agent classes; numbers
drawn around every threshold written in the program) and reports such findings as
diagnostics for the coder. It goes beyond the paper, whose loop has no such check.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tracs_plugins import vocabulary as voc
from tracs_plugins.resin.program import CompiledProgram
from tracs_plugins.sources import Normal
from tracs_plugins.vocabulary import SourceKind

__all__ = ["ProbeResult", "mentioned_groups", "probe"]

#: Natural ranges of the numeric atoms (thresholds in the program widen them).
_RANGES = {
    "distance": (0.0, 60.0),
    "speed": (0.0, 130.0),
    "acceleration": (-30.0, 30.0),
    "yaw_rate": (0.0, 1.5),
}
_NUMBER = re.compile(r"(?<![A-Za-z_])-?\d+(?:\.\d+)?")


@dataclass
class ProbeResult:
    """Findings of the probe (empty when the target behaves like a rule).

    Attributes:
        ok: no degenerate target, no ignored mention.
        findings: one sentence per problem, as the coder reads it.
        degenerate: a target is constant (tautology, contradiction, or independent of the
            state); ignored mentions alone are not (the loop reports those as a warning when
            the judge passed and the program compiled: the probe reads words, the judge reads
            the rule).
        samples: points evaluated.
        target_range: per target, (min, max) of P(target) over the samples.
        seconds: wall time.
    """

    ok: bool
    findings: list[str]
    samples: int
    target_range: dict[str, tuple[float, float]] = field(default_factory=dict)
    seconds: float = 0.0
    degenerate: bool = False

    def to_json(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "findings": self.findings,
            "samples": self.samples,
            "target_range": {k: list(v) for k, v in self.target_range.items()},
            "seconds": self.seconds,
            "degenerate": self.degenerate,
        }


#: Multi-word names of map features, read before any single word (longest first), so that
#: "pedestrian crossing" is the crossing, never the pedestrian class, and "bus lane" the lane.
_COMPOUNDS: dict[str, str] = {
    r"pedestrian crossings?": "crossing", r"zebra crossings?": "crossing", r"crosswalks?": "crossing",
    r"(?:bike|bicycle|cycle|cycling) lanes?": "bike_lane", r"bus lanes?": "bus_lane",
    r"drivable areas?": "drivable_area", r"solid (?:lines?|markings?)": "solid_line",
    r"dashed (?:lines?|markings?)": "dashed_line", r"intersections?": "intersection",
    r"junctions?": "intersection",
}


def _phrases(feature: str) -> list[str]:
    base = feature.replace("_", " ")
    if feature == "crossing":
        return ["crossing", "zebra"]
    if feature == "drivable_area":
        return []  # only as the compound "drivable area"
    if feature in ("focal_lane", "vehicle", "vehicle_lane") or feature.endswith("centerline"):
        return []  # "vehicle" and "lane" are too generic to demand a dependency
    if feature in ("bus_lane", "bike_lane", "solid_line", "dashed_line", "intersection"):
        return []  # compounds only
    if feature == "cyclist":
        return ["cyclist", "bicycl"]
    if feature == "bus":
        return [r"bus(es)?\b"]
    return [base]


def _group(feature: str) -> set[str]:
    atoms = {voc.atom_key(rel, feature) for rel in voc.RELATIONS}
    if f"is_{feature}" in voc.CONTEXT_ATOMS:
        atoms.add(f"is_{feature}")
    return atoms


def mentioned_groups(regulation: str) -> dict[str, set[str]]:
    """What the regulation names -> the atoms of which the target should depend on at least one.

    The vocabulary's multi-word names are read first and taken out of the text (longest first:
    "pedestrian crossing", "bike lane", "bus lane", "drivable area", "solid line", ...), then the
    single words, so a word inside a feature's name is never read as a class. Conservative on
    purpose (generic words such as "vehicle" or "lane" demand nothing): a false finding would
    make the loop reject a correct program.
    """
    text = regulation.lower()
    groups: dict[str, set[str]] = {}
    for pattern in sorted(_COMPOUNDS, key=len, reverse=True):
        feature = _COMPOUNDS[pattern]
        if re.search(r"\b" + pattern + r"\b", text):
            groups[feature.replace("_", " ")] = _group(feature)
            text = re.sub(r"\b" + pattern + r"\b", " ", text)
    for feature in voc.FEATURE_TYPES:
        for phrase in _phrases(feature):
            if re.search(r"\b" + phrase, text):
                groups[feature.replace("_", " ")] = _group(feature)
                break
    if re.search(r"\bspeed|km/h(?!\s*(per second|/\s*s))|\bmph\b|faster|slower|exceed", text):
        groups["speed"] = {"speed"}
    if re.search(r"accelerat|\bbrak", text):
        groups["acceleration"] = {"acceleration"}
    if re.search(r"yaw|sharp(ly)? turn|turn(s|ing)? (too )?sharp", text):
        groups["turning (yaw rate)"] = {"yaw_rate"}
    return groups


def _samples(program: CompiledProgram, n: int, rng: np.random.Generator) -> dict[str, Any]:
    thresholds = [float(x) for x in _NUMBER.findall(program.checked.program.text or "")]
    values: dict[str, Any] = {}
    classes = rng.integers(0, len(voc.AGENT_CLASSES), n)
    for key, kind in program.required_atoms.items():
        entry = voc.lookup(key)
        name = entry.name if entry else key
        if key in voc.CONTEXT_ATOMS:
            values[key] = (classes == voc.AGENT_CLASSES.index(voc.CONTEXT_ATOMS[key])).astype(float)
        elif kind in (SourceKind.PROBABILITY, SourceKind.BOOLEAN):
            u = rng.random(n)
            values[key] = np.where(u < 0.25, 0.0, np.where(u > 0.75, 1.0, rng.random(n)))
        else:
            lo, hi = _RANGES.get(name, (-100.0, 100.0))
            near = rng.choice(np.asarray(thresholds)) if thresholds else None
            wide = rng.uniform(min([lo, *thresholds]) - 5, max([hi, *thresholds]) + 5, n)
            x = np.where(rng.random(n) < 0.5, near + rng.normal(0, 2, n), wide) if near is not None else wide
            if kind is SourceKind.DENSITY:
                x = Normal(x, np.where(rng.random(n) < 0.5, 0.0, rng.uniform(0.0, 3.0, n)))
            values[key] = x
    return values


def _resample(key: str, kind: SourceKind, values: dict[str, Any], rng: np.random.Generator) -> Any:
    """Other values of one atom (a shuffled copy keeps its distribution)."""
    v = values[key]
    order = rng.permutation(len(v.mean) if isinstance(v, Normal) else len(v))
    return Normal(v.mean[order], v.std[order]) if isinstance(v, Normal) else v[order]


def probe(
    program: CompiledProgram, regulation: str, samples: int = 4096, seed: int = 0, tolerance: float = 1e-9
) -> ProbeResult:
    """Evaluate every target on ``samples`` random points; report constant targets and ignored mentions."""
    start = time.perf_counter()
    rng = np.random.default_rng(seed)
    values = _samples(program, samples, rng)
    findings: list[str] = []
    ranges: dict[str, tuple[float, float]] = {}
    dependent: set[str] = set()
    for target in program.targets:
        p = np.asarray(program.evaluate(values, target), dtype=float).reshape(-1)
        p = np.broadcast_to(p, (samples,)) if p.size == 1 else p
        ranges[target] = (float(p.min()), float(p.max()))
        if p.max() - p.min() <= tolerance:
            what = (
                "a tautology: it allows every behaviour"
                if p.min() >= 1 - tolerance
                else "a contradiction: it allows no behaviour"
                if p.max() <= tolerance
                else "constant: it does not depend on the state at all"
            )
            findings.append(
                f"P({target}) is {p.min():.6g} for all {samples} random inputs, so the program is "
                f"{what}. Check the implications: 'if A then B' is `ok if not A.` plus `ok if B.`"
            )
            continue
        for key, kind in program.target_atoms(target).items():
            other = dict(values)
            other[key] = _resample(key, kind, values, rng)
            q = np.asarray(program.evaluate(other, target), dtype=float).reshape(-1)
            if np.max(np.abs(q - p)) > tolerance:
                dependent.add(key)
    degenerate = bool(findings)
    if not findings:
        for phrase, atoms in mentioned_groups(regulation).items():
            if not atoms & dependent:
                shown = ", ".join(sorted(atoms, key=lambda a: (not a.startswith("is_"), a))[:4]) + (
                    ", ..." if len(atoms) > 4 else ""
                )
                findings.append(
                    f"the regulation mentions '{phrase}' but the result does not depend on any "
                    f"atom for it ({shown}): a rule for it is missing or has no effect"
                )
    return ProbeResult(not findings, findings, samples, ranges, time.perf_counter() - start, degenerate)
