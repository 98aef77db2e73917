"""Recursive-descent parser: Resin text -> :class:`~tracs_plugins.resin.syntax.Program`.

Grammar (statements end with ``.``; ``#`` starts a comment)::

    statement  := atom "."                                   fact
                | atom "if" body "."                         rule
                | atom "<-" "P" "(" number ")" ["if" body] "."   probabilistic clause
                | atom "<-" "source" "(" STRING "," KIND ")" "."
                | "{" atom ("," atom)* "}" "<-" "source" "(" STRING "," "Categorical" ")" "."
                | atom "->" "target" "(" STRING ")" "."
    body       := item ("and" item)*
    item       := ["not"] atom [OP (number | atom)]  |  number OP atom
    OP         := "<" | "<=" | ">" | ">=" | "==" | "!="
    atom       := name ["(" term ("," term)* ")"]
    term       := constant | Variable | integer | STRING

On an error the parser records it, skips to the next ``.`` and continues, so one
run reports every syntax error of the text.
"""

from __future__ import annotations

import difflib
import math
from pathlib import Path

from tracs_plugins.vocabulary import SourceKind

from .errors import Diagnostic, DiagnosticSink, ResinSyntaxError
from .lexer import Token, tokenize
from .syntax import Atom, BodyItem, Clause, Comparison, Literal, Program, SourceDecl, Span, TargetDecl, Term

__all__ = ["parse_program", "parse_with_diagnostics", "KEYWORDS"]

KEYWORDS = frozenset({"if", "and", "not"})
_FLIP = {"<": ">", "<=": ">=", ">": "<", ">=": "<=", "==": "==", "!=": "!="}
_KINDS = {k.value: k for k in SourceKind}
_ERROR_HINTS = {
    ":-": "Resin writes rules as 'head if body.'",
    "=": "comparisons are <, <=, >, >=, == and !=",
}


class _Abort(Exception):
    """Raised inside a statement after its error was recorded: skip to the next '.'."""


class _Parser:
    def __init__(self, text: str, path: str | None) -> None:
        self.tokens = tokenize(text)
        self.pos = 0
        self.path = path
        self.sink = DiagnosticSink(path)
        self.failed_heads: set[str] = set()  # names at the start of statements that failed to parse

    # -- token helpers -------------------------------------------------------------
    @property
    def tok(self) -> Token:
        return self.tokens[self.pos]

    def advance(self) -> Token:
        tok = self.tokens[self.pos]
        if tok.kind != "EOF":
            self.pos += 1
        return tok

    def span(self, tok: Token | None = None) -> Span:
        tok = tok or self.tok
        return Span(tok.line, tok.column, self.path)

    def fail(self, message: str, tok: Token | None = None, hint: str | None = None) -> _Abort:
        tok = tok or self.tok
        if tok.kind == "ERROR":
            message, hint = self._error_token_message(tok)
        self.sink.error(message, tok.line, tok.column, hint, code="syntax")
        return _Abort()

    def _error_token_message(self, tok: Token) -> tuple[str, str | None]:
        if tok.text in _ERROR_HINTS:
            return f"unexpected '{tok.text}'", _ERROR_HINTS[tok.text]
        if tok.text.startswith('"'):
            return "unterminated string", 'close the topic with a double quote, e.g. "/star_map/over/crossing"'
        if tok.text.startswith("_"):
            return f"names may not start with '_': '{tok.text}'", "start atom names with a lowercase letter"
        if tok.text == "%":
            return "unexpected '%'", "comments start with '#'"
        return f"unexpected character {tok.text!r}", None

    def describe(self, tok: Token) -> str:
        return "end of input" if tok.kind == "EOF" else repr(tok.text)

    def expect(self, kind: str, what: str, hint: str | None = None) -> Token:
        if self.tok.kind != kind:
            raise self.fail(f"expected {what} but found {self.describe(self.tok)}", hint=hint)
        return self.advance()

    def at_word(self, word: str) -> bool:
        return self.tok.kind == "IDENT" and self.tok.text == word

    # -- grammar -------------------------------------------------------------------
    def program(self) -> list:
        statements = []
        while self.tok.kind != "EOF":
            start = self.pos
            try:
                statements.append(self.statement())
            except _Abort:
                if self.tokens[start].kind == "IDENT":
                    self.failed_heads.add(self.tokens[start].text)
                self.recover(start)
        return statements

    def recover(self, start: int) -> None:
        if self.pos == start:
            self.advance()
        while self.tok.kind not in ("DOT", "EOF"):
            self.advance()
        if self.tok.kind == "DOT":
            self.advance()

    def end_statement(self) -> None:
        if self.tok.kind == "DOT":
            self.advance()
            return
        hint = "end every statement with '.'"
        if self.tok.kind == "COMMA":
            hint = "join body literals with 'and'"
        elif self.at_word("or"):
            hint = "there is no 'or': write one clause per alternative with the same head"
        raise self.fail(f"expected '.' but found {self.describe(self.tok)}", hint=hint)

    def statement(self):
        if self.tok.kind == "LBRACE":
            return self.categorical()
        head = self.atom("a rule head")
        tok = self.tok
        if tok.kind == "DOT":
            self.advance()
            return Clause(head, (), head.span)
        if self.at_word("if"):
            self.advance()
            body = self.body()
            self.end_statement()
            return Clause(head, body, head.span)
        if tok.kind == "LARROW":
            self.advance()
            return self.after_larrow(head)
        if tok.kind == "RARROW":
            self.advance()
            return self.target(head)
        if tok.kind == "OP":
            raise self.fail(f"a comparison cannot be a rule head: '{head.key} {tok.text} ...'",
                            hint="comparisons belong in the body: 'name if " + head.key + f" {tok.text} ...'")
        raise self.fail(f"expected '.', 'if', '<-' or '->' after '{head.key}' but found {self.describe(tok)}")

    def after_larrow(self, head: Atom) -> Clause | SourceDecl:
        tok = self.tok
        if tok.kind == "VARIABLE" and tok.text == "P":
            self.advance()
            self.expect("LPAREN", "'(' after P", "write P(0.8)")
            ptok = self.tok
            p = self.number("a probability")
            if not 0.0 <= p <= 1.0:
                self.sink.error(f"probability {p:g} is outside [0, 1]", ptok.line, ptok.column,
                                "write P(p) with 0 <= p <= 1", code="probability-range")
            self.expect("RPAREN", "')'")
            body: tuple[BodyItem, ...] = ()
            if self.at_word("if"):
                self.advance()
                body = self.body()
            self.end_statement()
            return Clause(head, body, head.span, probability=p)
        if self.at_word("source"):
            self.advance()
            self.expect("LPAREN", "'(' after source")
            topic_tok = self.expect("STRING", "a quoted topic", 'write source("/star_map/over/crossing", Probability)')
            self.expect("COMMA", "',' between topic and source type")
            kind_tok = self.tok
            if kind_tok.kind not in ("IDENT", "VARIABLE"):
                raise self.fail(f"expected a source type but found {self.describe(kind_tok)}",
                                hint="types are " + ", ".join(_KINDS))
            self.advance()
            kind = _KINDS.get(kind_tok.text)
            if kind is None:
                close = difflib.get_close_matches(kind_tok.text.capitalize(), list(_KINDS), n=1, cutoff=0.5)
                hint = (f"did you mean {close[0]}? " if close else "") + "types are " + ", ".join(_KINDS)
                self.sink.error(f"unknown source type '{kind_tok.text}'", kind_tok.line, kind_tok.column,
                                hint, code="unknown-source-type")
                kind = SourceKind.PROBABILITY
            elif kind is SourceKind.CATEGORICAL:
                self.sink.error(f"'{head.key}' alone cannot be a Categorical source", kind_tok.line,
                                kind_tok.column, f'list its categories: {{{head.key}, other}} <- source("{topic_tok.text}", '
                                "Categorical).", code="categorical-form")
                kind = SourceKind.PROBABILITY
            self.expect("RPAREN", "')'")
            self.end_statement()
            return SourceDecl(head, topic_tok.text, kind, head.span, self.span(topic_tok))
        hint = "write 'atom <- source(\"/topic\", Kind).' or 'atom <- P(0.8) if body.'"
        if tok.kind in ("NUMBER", "MINUS"):
            hint = f"for a comparison with a negative number write '{head.key} < -{tok.text.lstrip('-')}' (space after '<')"
        raise self.fail(f"expected 'source(...)' or 'P(...)' after '<-' but found {self.describe(tok)}", hint=hint)

    def categorical(self) -> SourceDecl:
        start = self.advance()
        atoms = [self.atom("a category atom")]
        while self.tok.kind == "COMMA":
            self.advance()
            atoms.append(self.atom("a category atom"))
        self.expect("RBRACE", "'}' or ',' between categories")
        self.expect("LARROW", "'<-' after the categories", 'write {sunny, rainy} <- source("/weather", Categorical).')
        if not self.at_word("source"):
            raise self.fail(f"expected 'source(...)' after '<-' but found {self.describe(self.tok)}",
                            hint='write {sunny, rainy} <- source("/weather", Categorical).')
        self.advance()
        self.expect("LPAREN", "'(' after source")
        topic_tok = self.expect("STRING", "a quoted topic", 'write source("/weather", Categorical)')
        self.expect("COMMA", "',' between topic and source type")
        kind_tok = self.tok
        if not (kind_tok.kind in ("IDENT", "VARIABLE") and kind_tok.text == "Categorical"):
            raise self.fail(f"a set of categories is a Categorical source, found {self.describe(kind_tok)}",
                            hint='write {sunny, rainy} <- source("/weather", Categorical).')
        self.advance()
        self.expect("RPAREN", "')'")
        self.end_statement()
        span = self.span(start)
        return SourceDecl(atoms[0], topic_tok.text, SourceKind.CATEGORICAL, span, self.span(topic_tok),
                          tuple(atoms))

    def target(self, head: Atom) -> TargetDecl:
        if not self.at_word("target"):
            raise self.fail(f"expected 'target(...)' after '->' but found {self.describe(self.tok)}",
                            hint='write \'landscape -> target("/landscape").\'')
        self.advance()
        self.expect("LPAREN", "'(' after target")
        topic_tok = self.expect("STRING", "a quoted topic", 'write target("/landscape")')
        self.expect("RPAREN", "')'")
        self.end_statement()
        return TargetDecl(head, topic_tok.text, head.span, self.span(topic_tok))

    def body(self) -> tuple[BodyItem, ...]:
        items = [self.item()]
        while self.at_word("and"):
            self.advance()
            items.append(self.item())
        return tuple(items)

    def item(self) -> BodyItem:
        start = self.tok
        if self.tok.kind in ("NUMBER", "MINUS", "PLUS"):
            value = self.number("a number")
            op_tok = self.expect("OP", "a comparison operator (<, <=, >, >=, ==, !=)")
            atom = self.atom("an atom")
            return Comparison(atom, _FLIP[op_tok.text], value, self.span(start))
        negated = False
        if self.at_word("not"):
            self.advance()
            negated = True
        atom = self.atom("an atom")
        if self.tok.kind == "OP":
            op = self.advance().text
            if self.tok.kind == "IDENT":
                other = self.atom("an atom after '" + op + "'")
                return Comparison(atom, op, 0.0, self.span(start), negated, other)
            value = self.number("a number or an atom after '" + op + "'")
            return Comparison(atom, op, value, self.span(start), negated)
        return Literal(atom, negated, self.span(start))

    def number(self, what: str) -> float:
        sign = 1.0
        if self.tok.kind in ("MINUS", "PLUS"):
            sign = -1.0 if self.advance().kind == "MINUS" else 1.0
        tok = self.expect("NUMBER", what)
        value = sign * float(tok.text)
        if not math.isfinite(value):
            raise self.fail(f"number {tok.text} is too large", tok)
        return value

    def atom(self, what: str) -> Atom:
        tok = self.tok
        if tok.kind == "VARIABLE":
            raise self.fail(f"expected {what} but found variable '{tok.text}'",
                            hint="atom names start with a lowercase letter; capitalised words are variables")
        if tok.kind != "IDENT":
            hint = None
            if tok.kind == "DOT":
                hint = "a statement is missing its atom, or a number like '5.' ends a statement too early"
            raise self.fail(f"expected {what} but found {self.describe(tok)}", hint=hint)
        if tok.text in KEYWORDS:
            raise self.fail(f"expected {what} but found keyword '{tok.text}'")
        self.advance()
        args: list[Term] = []
        if self.tok.kind == "LPAREN":
            self.advance()
            args.append(self.term())
            while self.tok.kind == "COMMA":
                self.advance()
                args.append(self.term())
            self.expect("RPAREN", "')' or ',' in the arguments of '" + tok.text + "'")
        return Atom(tok.text, tuple(args), self.span(tok))

    def term(self) -> Term:
        tok = self.tok
        if tok.kind == "IDENT" and tok.text not in KEYWORDS:
            self.advance()
            return Term(tok.text)
        if tok.kind == "VARIABLE":
            self.advance()
            return Term(tok.text, is_variable=True)
        if tok.kind == "STRING":
            self.advance()
            return Term(f'"{tok.text}"')
        if tok.kind in ("NUMBER", "MINUS"):
            negative = self.advance().kind == "MINUS"
            if negative:
                tok = self.expect("NUMBER", "an integer")
            if not tok.text.isdigit():
                raise self.fail(f"atom arguments must be constants, integers or variables, not {tok.text!r}", tok)
            return Term(("-" if negative else "") + str(int(tok.text)))
        raise self.fail(f"expected an argument (constant, integer, string or variable) but found {self.describe(tok)}",
                        hint="nested terms like f(g(x)) are not supported")


def parse_with_diagnostics(text: str, path: str | Path | None = None
                           ) -> tuple[Program, list[Diagnostic], set[str]]:
    """The statements that parsed, every syntax error, and the names starting failed statements
    (tools use them to drop follow-on 'undefined atom' errors)."""
    path_text = None if path is None else str(path)
    parser = _Parser(text, path_text)
    statements = parser.program()
    return Program(tuple(statements), path_text, text), list(parser.sink.items), parser.failed_heads


def parse_program(text: str, path: str | Path | None = None) -> Program:
    """Parse Resin ``text``; raise :class:`ResinSyntaxError` listing every syntax error.

    Example:
        >>> prog = parse_program('ok if speed <= 5.\\nok -> target("/ok").')
        >>> [type(s).__name__ for s in prog.statements]
        ['Clause', 'TargetDecl']
    """
    path_text = None if path is None else str(path)
    parser = _Parser(text, path_text)
    statements = parser.program()
    if parser.sink.errors:
        raise ResinSyntaxError(parser.sink.items)
    return Program(tuple(statements), path_text, text)
