"""Tokens of the Resin dialect, with 1-based line and column for every token.

The lexer never raises on odd input: unknown characters become ``ERROR`` tokens so
the parser can report them with a location and keep going.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["Token", "tokenize"]

_NUMBER = re.compile(r"[0-9]+(\.[0-9]+)?([eE][+-]?[0-9]+)?")
_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")

_TWO_CHAR = {"<-": "LARROW", "->": "RARROW", "<=": "OP", ">=": "OP", ":-": "ERROR", "==": "OP",
             "!=": "OP"}
_ONE_CHAR = {"(": "LPAREN", ")": "RPAREN", ",": "COMMA", ".": "DOT", "<": "OP", ">": "OP",
             "-": "MINUS", "+": "PLUS", "{": "LBRACE", "}": "RBRACE"}


@dataclass(frozen=True)
class Token:
    """``kind`` is one of IDENT, VARIABLE, NUMBER, STRING, OP, LARROW, RARROW, LPAREN,
    RPAREN, LBRACE, RBRACE, COMMA, DOT, MINUS, PLUS, ERROR, EOF."""

    kind: str
    text: str
    line: int
    column: int


def tokenize(text: str) -> list[Token]:
    """Split ``text`` into tokens; comments (``#`` to end of line) and whitespace are dropped."""
    tokens: list[Token] = []
    i, line, col, n = 0, 1, 1, len(text)
    while i < n:
        ch = text[i]
        if ch == "\n":
            i, line, col = i + 1, line + 1, 1
            continue
        if ch.isspace():
            i, col = i + 1, col + 1
            continue
        if ch == "#":
            end = text.find("\n", i)
            end = n if end < 0 else end
            col += end - i
            i = end
            continue
        two = text[i:i + 2]
        if two in _TWO_CHAR:
            tokens.append(Token(_TWO_CHAR[two], two, line, col))
            i, col = i + 2, col + 2
            continue
        if "0" <= ch <= "9":
            m = _NUMBER.match(text, i)
            assert m is not None
            tokens.append(Token("NUMBER", m.group(), line, col))
            col += m.end() - i
            i = m.end()
            continue
        if ch.isascii() and (ch.isalpha() or ch == "_"):
            m = _WORD.match(text, i)
            assert m is not None
            word = m.group()
            kind = "VARIABLE" if word[0].isupper() else "IDENT"
            if word[0] == "_":
                kind = "ERROR"
            tokens.append(Token(kind, word, line, col))
            col += m.end() - i
            i = m.end()
            continue
        if ch == '"':
            j = i + 1
            while j < n and text[j] not in '"\n':
                j += 2 if text[j] == "\\" and j + 1 < n and text[j + 1] != "\n" else 1
            if j < n and text[j] == '"':
                tokens.append(Token("STRING", text[i + 1:j], line, col))
                col += j + 1 - i
                i = j + 1
            else:
                tokens.append(Token("ERROR", text[i:j], line, col))
                col += j - i
                i = j
            continue
        if ch in _ONE_CHAR:
            tokens.append(Token(_ONE_CHAR[ch], ch, line, col))
            i, col = i + 1, col + 1
            continue
        tokens.append(Token("ERROR", ch, line, col))
        i, col = i + 1, col + 1
    tokens.append(Token("EOF", "", line, col))
    return tokens
