"""The one table of atoms that rules may use without declaring them.

The StaR Map (which atoms it computes), the Resin checker (which atoms exist and of
what kind they are) and the LLM prompts (which atoms the coder may use) all read this
module, so the three can never disagree about the vocabulary.

Atoms are written as text exactly as in Resin programs: ``over(drivable_area)``,
``distance(crossing)``, ``speed``, ``is_bus``. :func:`atom_key` builds that text.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

__all__ = [
    "AGENT_CLASSES",
    "AV2_OBJECT_TYPE_TO_CLASS",
    "AGENT_FEATURES",
    "MAP_FEATURES",
    "FEATURE_TYPES",
    "LINE_FEATURES",
    "RELATIONS",
    "KINEMATICS",
    "CONTEXT_ATOMS",
    "SourceKind",
    "VocabularyAtom",
    "atom_key",
    "default_topic",
    "lookup",
    "vocabulary",
]


class SourceKind(str, Enum):  # noqa: UP042 (StrEnum would change str() of members in messages)
    """How a source's values enter the distribution semantics."""

    PROBABILITY = "Probability"  # Bernoulli(p): a boolean atom true with probability p
    DENSITY = "Density"  # a distribution (Normal, LogNormal, ...): a numeric atom, comparisons via the CDF
    NUMBER = "Number"  # deterministic number: comparisons are 0/1
    BOOLEAN = "Boolean"  # deterministic truth value (0/1); fractional values act as Bernoulli
    CATEGORICAL = "Categorical"  # one of several category atoms, {a, b} <- source(...): exactly one is true

    @property
    def is_numeric(self) -> bool:
        return self in (SourceKind.DENSITY, SourceKind.NUMBER)


#: Focal-agent classes (modes of mobility) in the order used everywhere (one-hot, tables, metrics).
AGENT_CLASSES: tuple[str, ...] = ("vehicle", "bus", "cyclist", "motorcyclist", "pedestrian")

#: AV2 ``ObjectType`` values (their ``.value`` strings) mapped to the classes above.
AV2_OBJECT_TYPE_TO_CLASS: dict[str, str] = {
    "vehicle": "vehicle",
    "bus": "bus",
    "cyclist": "cyclist",
    "motorcyclist": "motorcyclist",
    "pedestrian": "pedestrian",
}

#: Static map feature types of the paper's vocabulary.
MAP_FEATURES: tuple[str, ...] = (
    "drivable_area",
    "vehicle_lane",
    "bus_lane",
    "bike_lane",
    "vehicle_lane_centerline",
    "bus_lane_centerline",
    "bike_lane_centerline",
    "focal_lane",
    "solid_line",
    "dashed_line",
    "intersection",
    "crossing",
)

#: Line-string features (``follows``/``opposes`` are defined on these; polygons use their boundary).
LINE_FEATURES: tuple[str, ...] = (
    "vehicle_lane_centerline",
    "bus_lane_centerline",
    "bike_lane_centerline",
    "focal_lane",
    "solid_line",
    "dashed_line",
)

#: Moving traffic participants: other agents of that class at the same future step.
AGENT_FEATURES: tuple[str, ...] = AGENT_CLASSES

FEATURE_TYPES: tuple[str, ...] = MAP_FEATURES + AGENT_FEATURES

#: Spatial relations of appendix A.1 (plus ``faces``) and the source kind their values take.
RELATIONS: dict[str, SourceKind] = {
    "over": SourceKind.PROBABILITY,
    "distance": SourceKind.DENSITY,
    "approaches": SourceKind.PROBABILITY,
    "enters": SourceKind.PROBABILITY,
    "exits": SourceKind.PROBABILITY,
    "intersects": SourceKind.PROBABILITY,
    "crosses": SourceKind.PROBABILITY,
    "follows": SourceKind.PROBABILITY,
    "opposes": SourceKind.PROBABILITY,
    "faces": SourceKind.PROBABILITY,
}

#: Kinematics of the state, from the candidate trajectory joined to the observed history.
KINEMATICS: dict[str, tuple[SourceKind, str]] = {
    "speed": (SourceKind.NUMBER, "km/h"),
    "acceleration": (SourceKind.NUMBER, "(km/h)/s"),
    "yaw_rate": (SourceKind.NUMBER, "rad/s (absolute)"),
}

#: Context atoms: the focal agent's class.
CONTEXT_ATOMS: dict[str, str] = {f"is_{c}": c for c in AGENT_CLASSES}


@dataclass(frozen=True)
class VocabularyAtom:
    """One atom that binds automatically, with the kind and topic it binds to."""

    key: str  # the atom as written in Resin, e.g. "distance(crossing)"
    name: str  # predicate name, e.g. "distance"
    argument: str | None  # feature type, e.g. "crossing"; None for 0-ary atoms
    kind: SourceKind
    topic: str
    description: str


def atom_key(name: str, argument: str | None = None) -> str:
    """The canonical text of an atom: ``name`` or ``name(argument)``."""
    return name if argument is None else f"{name}({argument})"


def default_topic(name: str, argument: str | None = None) -> str:
    """The topic a vocabulary atom binds to (the paper's listings use these topics)."""
    if name in RELATIONS:
        return f"/star_map/{name}/{argument}"
    if name in KINEMATICS:
        return f"/sensors/{name}"
    if name in CONTEXT_ATOMS:
        return f"/context/{name}"
    raise KeyError(f"`{atom_key(name, argument)}` is not a vocabulary atom")


_RELATION_TEXT = {
    "over": "the state lies over X",
    "distance": "distance to X in metres",
    "approaches": "the distance to X is decreasing",
    "enters": "currently entering X",
    "exits": "currently leaving X",
    "intersects": "the step's path overlaps or touches X",
    "crosses": "the step's path passes across X, not along it",
    "follows": "the motion follows the direction of line feature X",
    "opposes": "the motion opposes the direction of line feature X",
    "faces": "the agent is oriented towards X",
}


def _build() -> dict[str, VocabularyAtom]:
    table: dict[str, VocabularyAtom] = {}
    for relation, kind in RELATIONS.items():
        for feature in FEATURE_TYPES:
            key = atom_key(relation, feature)
            table[key] = VocabularyAtom(
                key, relation, feature, kind, default_topic(relation, feature), _RELATION_TEXT[relation]
            )
    for name, (kind, unit) in KINEMATICS.items():
        table[name] = VocabularyAtom(name, name, None, kind, default_topic(name), f"{name} in {unit}")
    for name, cls in CONTEXT_ATOMS.items():
        table[name] = VocabularyAtom(
            name, name, None, SourceKind.BOOLEAN, default_topic(name), f"the focal agent is a {cls}"
        )
    return table


_VOCABULARY: dict[str, VocabularyAtom] = _build()


def vocabulary() -> dict[str, VocabularyAtom]:
    """All vocabulary atoms by key (a copy: callers may not change the table)."""
    return dict(_VOCABULARY)


def lookup(key: str) -> VocabularyAtom | None:
    """The vocabulary atom written as ``key``, or None if it is not vocabulary."""
    return _VOCABULARY.get(key)
