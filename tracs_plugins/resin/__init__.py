"""Resin: parse, check, ground (clingo), compile and evaluate probabilistic rule programs.

Stages, one module each: ``lexer``/``parser`` (text -> :class:`Program`), ``checker``
(bindings, types, stratification), ``grounder`` (clingo), ``compiler`` (decision
diagrams), ``circuit`` (arithmetic tapes), ``evaluator`` + backends (NumPy, torch).
Importing this package does not import torch.
"""

from .checker import check_program
from .errors import (
    Diagnostic,
    ResinCheckError,
    ResinError,
    ResinEvaluationError,
    ResinGroundingError,
    ResinSyntaxError,
)
from .grounder import GroundingLimits
from .parser import parse_program
from .program import CompiledProgram, combine_programs, compile_program, load_rules
from .syntax import Program

__all__ = [
    "CompiledProgram",
    "Diagnostic",
    "GroundingLimits",
    "Program",
    "ResinCheckError",
    "ResinError",
    "ResinEvaluationError",
    "ResinGroundingError",
    "ResinSyntaxError",
    "check_program",
    "combine_programs",
    "compile_program",
    "load_rules",
    "parse_program",
]
