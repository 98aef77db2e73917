"""The front object: text -> :class:`CompiledProgram` (parse, check, ground, compile) -> evaluate.

Example:
    >>> import numpy as np
    >>> from tracs_plugins.sources import Normal
    >>> prog = compile_program('''
    ... near if distance(crossing) < 5.
    ... landscape if not over(drivable_area).
    ... landscape if near.
    ... landscape -> target("/landscape").''')
    >>> sorted(prog.required_atoms)
    ['distance(crossing)', 'over(drivable_area)']
    >>> p = prog.evaluate({"over(drivable_area)": np.array([0.7]),
    ...                    "distance(crossing)": Normal(np.array([6.0]), np.array([2.0]))})
    >>> round(float(p[0]), 6)
    0.515976
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from tracs_plugins import vocabulary as voc
from tracs_plugins.resources import locate_rules
from tracs_plugins.vocabulary import SourceKind

from .checker import DEFAULT_TARGET, DEFAULT_TOPIC, CheckedProgram, analyse
from .compiler import CompiledDiagram, compile_ground
from .errors import Diagnostic, ResinError, ResinEvaluationError, ResinGroundingError
from .evaluator import DEFAULT_CHUNK, Evaluator
from .grounder import GroundingLimits, ground_program
from .parameters import clause_parameters
from .parser import parse_program
from .syntax import Atom, Clause, Literal, Program, Span, TargetDecl, Term

__all__ = ["CompiledProgram", "compile_program", "load_rules", "combine_programs"]


@dataclass
class CompiledProgram:
    """A compiled Resin program: its targets, the atoms it needs, and a batched evaluator.

    Attributes:
        targets: target atom keys in declaration order (the first is the default).
        topics: target key -> topic.
        required_atoms: atom key -> source kind for every atom any target depends on
            (vocabulary, declared sources and context atoms such as ``is_bus``).
        diagnostics: the checker's warnings.
        checked: the bound program (AST + bindings), for tools.
        diagram: the compiled decision diagrams, for tools and tests.
    """

    targets: list[str]
    topics: dict[str, str]
    required_atoms: dict[str, SourceKind]
    diagnostics: list[Diagnostic]
    checked: CheckedProgram = field(repr=False)
    diagram: CompiledDiagram = field(repr=False)
    path: str | None = None
    _evaluator: Evaluator = field(init=False, repr=False)
    limits: GroundingLimits = field(default_factory=GroundingLimits, repr=False)

    def __post_init__(self) -> None:
        self._evaluator = Evaluator(self.diagram, self.limits, self.path)

    def target_atoms(self, target: str | None = None) -> dict[str, SourceKind]:
        """The atoms one target needs (a subset of :attr:`required_atoms`)."""
        return dict(self._evaluator.required[self._target(target)])

    def _target(self, target: str | None) -> str:
        if target is None:
            return self.targets[0]
        if target in self.diagram.roots:
            return target
        by_topic = {topic: key for key, topic in self.topics.items()}
        if target in by_topic:
            return by_topic[target]
        raise ResinEvaluationError(Diagnostic(f"unknown target '{target}'", path=self.path, code="unknown-target",
                                              hint="targets are " + ", ".join(self.targets)))

    def evaluate(self, sources: Mapping[str, Any], target: str | None = None, *, validate: bool = True,
                 chunk_size: int = DEFAULT_CHUNK, threads: int | None = None,
                 parameters: Mapping[str, Any] | None = None) -> Any:
        """P(target) for every point of the source arrays.

        Args:
            sources: atom key -> values, all broadcastable to one shape: arrays of
                probabilities (Probability/Boolean), ``Normal(mean, std)`` (Density), arrays of
                numbers (Number). NumPy in -> NumPy out; torch in -> torch out on the same
                device, differentiable through probabilities and Normal parameters. Extra keys
                are ignored.
            target: target key or topic; default: the first declared target.
            validate: check value ranges (probabilities in [0, 1], std >= 0, no NaN).
            chunk_size: NumPy points per chunk (cache-sized blocks).
            threads: NumPy worker threads (default: available cores).
            parameters: clause parameter name (see :attr:`parameters`) -> probability to use
                instead of the written ``P(p)``: a number, array or tensor (a tensor with
                ``requires_grad`` gives gradients w.r.t. it). Names left out keep their written
                value. ``None`` (default) evaluates the circuits with the written constants.

        Raises:
            ResinEvaluationError: missing atoms (all listed), wrong forms, bad shapes or values.
        """
        if parameters is None:
            return self._evaluator.evaluate(self._target(target), sources, validate, chunk_size, threads)
        params = clause_parameters(self.checked.program)
        unknown = sorted(set(parameters) - set(params))
        if unknown:
            raise ResinEvaluationError(Diagnostic(
                f"unknown clause parameter(s): {', '.join(unknown)}", path=self.path, code="unknown-parameter",
                hint="CompiledProgram.parameters lists them: " + (", ".join(params) or "none (no P(...) clauses)")))
        evaluator = self._evaluator.with_parameters({p.clause: name for name, p in params.items()})
        values = dict(sources) | {name: parameters.get(name, p.probability) for name, p in params.items()}
        return evaluator.evaluate(self._target(target), values, validate, chunk_size, threads)

    @property
    def parameters(self) -> dict[str, float]:
        """Clause parameter name (``head#i``, as pyresin's parameter groups) -> written probability."""
        return {name: p.probability for name, p in clause_parameters(self.checked.program).items()}

    def evaluate_flat(self, sources: Mapping[str, Any], n: int, target: str | None = None) -> Any:
        """``[n]`` P(target) from flat, already checked float64 arrays of ``n`` points.

        The unchecked fast path for small per-frame batches (see
        :class:`~tracs_plugins.stream.ComplianceStream`): no range, shape or form checks, one
        thread, same numbers as :meth:`evaluate`. Give every required atom (scalars broadcast).
        """
        return self._evaluator.evaluate_flat(self._target(target), sources, n)

    def probability(self, values: Mapping[str, Any], target: str | None = None) -> float:
        """P(target) for one point given scalars (and ``Normal(mean, std)`` for Density atoms)."""
        import numpy as np

        return float(np.asarray(self.evaluate(values, target)).reshape(-1)[0])

    def circuit_size(self, target: str | None = None) -> int:
        """Arithmetic operations of the unspecialised circuit of one target."""
        return self._evaluator.plan(self._target(target), (-1,)).size


def _compile_checked(checked: CheckedProgram, limits: GroundingLimits) -> CompiledProgram:
    ground = ground_program(checked, limits)
    try:
        diagram = compile_ground(checked, ground, limits)
    except ResinGroundingError as exc:  # the diagram manager does not know the file: add it
        raise ResinGroundingError([replace(d, path=d.path or checked.program.path) for d in exc.diagnostics]) from exc
    targets = [key for key, _ in checked.targets]
    return CompiledProgram(targets, dict(checked.targets), diagram.required_atoms(),
                           [d for d in checked.diagnostics if not d.is_error], checked, diagram,
                           checked.program.path, limits)


def compile_program(text_or_program: str | Program, path: str | Path | None = None,
                    limits: GroundingLimits | None = None) -> CompiledProgram:
    """Parse (if given text), check, ground with clingo and compile a Resin program.

    Raises:
        ResinSyntaxError, ResinCheckError, ResinGroundingError: with every diagnostic,
        each located ``path:line:col``.
    """
    program = text_or_program if isinstance(text_or_program, Program) else parse_program(text_or_program, path)
    return _compile_checked(analyse(program), limits or GroundingLimits())


def combine_programs(programs: Sequence[Program], target: str = DEFAULT_TARGET,
                     topic: str = DEFAULT_TOPIC) -> Program:
    """One program whose ``target`` is the conjunction of every target of ``programs``.

    Derived atoms are renamed per program (``_p<i>_<name>``, a prefix user programs cannot
    write), so helper names never collide; sources and vocabulary atoms are shared,
    so ``speed`` in two files is the same random variable. Locations still point into
    the original files.
    """
    statements: list = []
    conjuncts: list[Literal] = []
    for i, program in enumerate(programs):
        checked = analyse(program)
        # 'is_<class>.' facts state the agent class of the whole conjunction: not renamed apart
        derived = {c.head.signature for c in program.clauses
                   if not (c.head.key in voc.CONTEXT_ATOMS and not c.body and c.probability is None)}
        prefix = f"_p{i}_"

        def rename(atom: Atom, derived=derived, prefix=prefix) -> Atom:
            return replace(atom, name=prefix + atom.name) if atom.signature in derived else atom

        for st in program.statements:
            if isinstance(st, Clause):
                body = tuple(replace(item, atom=rename(item.atom)) for item in st.body)
                statements.append(replace(st, head=rename(st.head), body=body))
            elif isinstance(st, TargetDecl):
                continue
            else:
                statements.append(st)
        for key, _ in checked.targets:
            decl = next((t for t in program.targets if t.atom.key == key), None)
            span = decl.span if decl else Span(1, 1, program.path)
            atom = parse_atom_key(key, span)
            conjuncts.append(Literal(rename(atom), False, span))
    span = Span(1, 1, "<combined>")
    head = Atom(target, (), span)
    statements.append(Clause(head, tuple(conjuncts), span))
    statements.append(TargetDecl(head, topic, span, span))
    return Program(tuple(statements), "<combined>", "")


def parse_atom_key(key: str, span: Span) -> Atom:
    """An :class:`Atom` from its canonical key text (``name`` or ``name(a,b)``)."""
    if "(" not in key:
        return Atom(key, (), span)
    name, rest = key.split("(", 1)
    args = tuple(Term(a, a[:1].isupper()) for a in rest[:-1].split(","))
    return Atom(name, args, span)


def load_rules(paths: str | Path | Sequence[str | Path], limits: GroundingLimits | None = None) -> CompiledProgram:
    """Compile one rules file, or several combined by the conjunction of their targets.

    Raises:
        ResinError: a missing file (with its path), or any syntax/check/grounding error.
    """
    items = [paths] if isinstance(paths, str | Path) else list(paths)
    if not items:
        raise ResinError(Diagnostic("no rules files given", code="no-files",
                                    hint="pass a .resin path, or the name of a shipped program such as `all`"))
    programs = []
    for item in items:
        path = locate_rules(item)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ResinError(Diagnostic(f"cannot read rules file: {exc.strerror if isinstance(exc, OSError) else exc}",
                                        path=str(path), code="io",
                                        hint="check the path, or name a shipped program: `tracs rules list`")) from exc
        programs.append(parse_program(text, str(path)))
    if len(programs) == 1:
        return compile_program(programs[0], limits=limits)
    return compile_program(combine_programs(programs), limits=limits)
