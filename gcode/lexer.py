"""Reading one line of RS-274/NGC: words, comments, parameter settings, O-words.

Values are evaluated as they are read (expressions, parameters, functions), against the
parameters as they were before the line: settings on a line take effect after it, as in
LinuxCNC.  Spaces and tabs are insignificant outside comments (also inside named
parameters: ``#<_foo bar>`` is ``#<_foobar>``); case is insignificant.  Columns refer to the
original text.  Error wording follows LinuxCNC where it has one.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Callable, Optional

from protocol.config import PROFILE_HELP, profile_error
from gcode.codes import PARAMETERS
from gcode.errors import GCodeCode, GCodeError, unsupported

MAX_PARAMETER = PARAMETERS - 1  # LinuxCNC: RS274NGC_MAX_PARAMETERS = 5602
EQUAL_TOLERANCE = 0.0001  # LinuxCNC's TOLERANCE_EQUAL for EQ/NE
MAX_DIGITS = 40  # characters of a number as written: more is not a number a program means
MAX_NESTING = 100  # brackets, signs and functions nested in one value (bounded recursion)
MAX_WORD = 1e9  # |value| of a word (mm, mm/min, rpm, s, turns): beyond is an error
_NUMBER = re.compile(r"\d*\.?\d*")
PLAIN_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)"  # a number as written, without blanks
_SIMPLE = re.compile(rf"[ \t]*(?:[a-np-z][ \t]*{PLAIN_NUMBER}[ \t]*)*")
_SIMPLE_WORD = re.compile(rf"([a-np-z])[ \t]*({PLAIN_NUMBER})")
_OWORD = re.compile(r"[ \t]*(?:/[ \t]*)?(?:n[ \t]*\d+[ \t]*)?o[ \t]*(<[^>]*>|\d+)[ \t]*([a-z \t]*)")
INTEGER_TOLERANCE = 0.0001  # LinuxCNC's read_integer_value: this near an integer is one


def whole_number(value: float) -> int | None:
    """The integer ``value`` stands for, as LinuxCNC's read_integer_value takes it
    (within ``INTEGER_TOLERANCE``), or None: "Non integer value for integer"."""
    near = round(value)
    return int(near) if abs(value - near) <= INTEGER_TOLERANCE else None


# in LinuxCNC's order: a keyword is recognised by prefix ("callsub" is "call")
KEYWORDS = ("sub", "endsub", "call", "do", "while", "repeat", "if", "elseif", "else", "endif",
            "break", "continue", "endwhile", "endrepeat", "return")
_FUNCS = {"abs", "acos", "asin", "atan", "cos", "exp", "fix", "fup", "ln", "round", "sin",
          "sqrt", "tan", "exists"}
_BINARY = [("**", 4), ("*", 3), ("/", 3), ("mod", 3), ("+", 2), ("-", 2), ("eq", 1),
           ("ne", 1), ("gt", 1), ("ge", 1), ("lt", 1), ("le", 1), ("and", 0), ("or", 0),
           ("xor", 0)]


@dataclass
class Word:
    letter: str
    value: float
    column: int


@dataclass
class OWord:
    label: str  # "<name>" or the number as text
    keyword: str
    args: list[float]
    column: int


@dataclass
class LineItems:
    words: list[Word] = field(default_factory=list)
    comments: list[tuple[str, str]] = field(default_factory=list)  # (msg|debug|print, text)
    settings: list[tuple[int | str, float]] = field(default_factory=list)
    oword: Optional[OWord] = None
    block_delete: bool = False
    line_number: Optional[float] = None


class ParamReader:
    """What the lexer needs of the parameters: read one, and whether a named one exists."""

    get: Callable[[int | str], float]
    exists: Callable[[str], bool]


def oword_of(line: str) -> tuple[str, str] | None:
    """(label, keyword) of an O-word line, read without evaluating anything (for skipping)."""
    m = _OWORD.match(line.lower())
    if not m:
        return None
    keyword = keyword_of(m.group(2).replace(" ", "").replace("\t", ""))  # ("end sub")
    return (m.group(1).replace(" ", "").replace("\t", ""), keyword) if keyword else None


def keyword_of(letters: str) -> str | None:
    for kw in KEYWORDS:
        if letters.startswith(kw):
            return kw
    return None


def _number(txt: str, column: int) -> float:
    """A number as written, bounded in length (a 5,000-digit one is an error, not inf)."""
    if len(txt.lstrip("+-")) > MAX_DIGITS:
        raise GCodeError(GCodeCode.SYNTAX,
                         f"number of {len(txt)} characters (at most {MAX_DIGITS})",
                         column=column)
    return float(txt)


def _word(letter: str, value: float, column: int) -> Word:
    if not math.isfinite(value) or abs(value) > MAX_WORD:
        raise GCodeError(GCodeCode.RANGE, f"{letter.upper()}{value:g} is out of range (|value| at "
                         f"most {MAX_WORD:g})", column=column)
    return Word(letter, value, column)


def read_line(text: str, params: ParamReader) -> LineItems:
    low = text.lower()
    items = LineItems()
    semi = low.find(";")
    if "(" not in low and "#" not in low and "[" not in low:
        body = low if semi < 0 else low[:semi]
        if _SIMPLE.fullmatch(body):
            items.words = [_word(m.group(1), _number(m.group(2), m.start(2) + 1),
                                 m.start() + 1) for m in _SIMPLE_WORD.finditer(body)]
            if items.words and items.words[0].letter == "n":
                items.line_number = items.words.pop(0).value
            if any(w.letter == "n" for w in items.words):
                w = next(w for w in items.words if w.letter == "n")
                raise GCodeError(GCodeCode.SYNTAX, "N word not at start of line", column=w.column)
            return items
    return _Reader(text, low, params).line(items)


def _squeeze(text: str, low: str) -> tuple[str, str, list[int]]:
    """Drop blanks outside comments (``x 1 0 . 5`` is ``x10.5``); keep a column map."""
    keep, cols, depth = [], [], False
    for i, ch in enumerate(low):
        if ch == "(":
            depth = True
        elif ch == ")":
            depth = False
        elif ch == ";" and not depth:
            break
        if depth or ch not in " \t\r" or ch == ")":
            keep.append(i)
    cols = keep + [len(low)]
    return "".join(text[i] for i in keep), "".join(low[i] for i in keep), cols


class _Reader:
    def __init__(self, text: str, low: str, params: ParamReader) -> None:
        self.text, self.s, self.cols = _squeeze(text, low)
        self.p = params
        self.i, self.n = 0, len(self.s)
        self.depth = 0  # real_value nesting

    # ---- helpers ----------------------------------------------------------------------
    def error(self, code: str, message: str, at: int | None = None) -> GCodeError:
        return GCodeError(code, message, column=self.column(self.i if at is None else at))

    def column(self, i: int) -> int:
        """1-based column in the original line of index ``i`` of the squeezed line."""
        return self.cols[min(i, len(self.cols) - 1)] + 1

    def ws(self) -> None:
        s, n = self.s, self.n
        while self.i < n and s[self.i] in " \t\r":
            self.i += 1

    def peek(self) -> str:
        self.ws()
        return self.s[self.i] if self.i < self.n else ""

    def expect(self, ch: str, message: str) -> None:
        if self.peek() != ch:
            raise self.error(GCodeCode.SYNTAX, message)
        self.i += 1

    # ---- a line -------------------------------------------------------------------------
    def line(self, items: LineItems) -> LineItems:
        if self.peek() == "/":
            items.block_delete = True
            self.i += 1
        if self.peek() == "n":
            self.i += 1
            items.line_number = self.number()
        if self.peek() == "o":
            items.oword = self.oword()
        while True:
            c = self.peek()
            if not c or c == ";":
                break
            if c == "(":
                self.comment(items)
            elif c == "#":
                at = self.i
                self.i += 1
                target = self.parameter_key()
                self.expect("=", "Equal sign missing in parameter setting")
                items.settings.append((target, self.real_value()))
            elif c in "@^":
                raise unsupported("polar coordinates (@, ^)", self.column(self.i))
            elif "a" <= c <= "z":
                at = self.i
                if c in "no":
                    raise self.error(GCodeCode.SYNTAX, f"{c.upper()} word not at start of line")
                self.i += 1
                items.words.append(_word(c, self.real_value(), self.column(at)))
            else:
                raise self.error(GCodeCode.SYNTAX, f"Bad character '{self.text[self.i]}' used")
        return items

    def comment(self, items: LineItems) -> None:
        start = self.i + 1
        close = self.s.find(")", start)
        nested = self.s.find("(", start)
        if close < 0:
            raise self.error(GCodeCode.SYNTAX, "Unclosed comment found")
        if 0 <= nested < close:
            raise self.error(GCodeCode.SYNTAX, "Nested comment found", nested)
        self.i = close + 1
        body = self.text[start:close].strip()
        head, _, rest = body.partition(",")
        kind = head.strip().lower()
        if _ and kind in ("msg", "debug", "print", "profile", "abort"):
            text = rest.strip()
            if kind in ("debug", "print", "abort"):
                text = self.substitute(text)
            if kind == "profile" and profile_error(text.lower()):
                raise GCodeError(GCodeCode.WORD, f"Unknown profile '{text}' ({PROFILE_HELP})",
                                 column=self.column(start - 1))
            items.comments.append((kind, text.lower() if kind == "profile" else text))

    def substitute(self, text: str) -> str:
        """#n and #<name> in DEBUG, PRINT and ABORT comments become their values, with
        six decimals — or as a ``%d``, ``%f`` (4 decimals) or ``%.Nf`` just before a
        parameter says, for it and the ones after it (LinuxCNC's formats)."""
        fmt = ".6f"

        def value(m: re.Match) -> str:
            nonlocal fmt
            if m.group(1) is not None:  # a format: from here on
                spec = m.group(1)
                fmt = "d" if spec == "d" else ".4f" if spec == "f" else f".{spec[1:-1]}f"
                return ""
            key = m.group(2) or int(m.group(3))
            if isinstance(key, str):
                key = key[1:-1].replace(" ", "").lower()
                if not self.p.exists(key):
                    return "######"
            v = self.p.get(key)
            return f"{round(v):d}" if fmt == "d" else f"{v:{fmt}}"
        return re.sub(r"%(d|f|\.\d{1,2}f)(?=#)|#(<[^>]*>)|#(\d+)", value, text)

    def oword(self) -> OWord:
        at = self.i
        self.i += 1
        self.ws()
        if self.peek() == "<":
            label = "<" + self.named() + ">"
        elif self.peek() in "[#":  # o[#2*10], o#<n>: the number from a value
            number = whole_number(self.real_value())
            if number is None:
                raise self.error(GCodeCode.SYNTAX, "Non integer value for integer", at)
            label = str(number)
        else:
            label = str(int(self.number()))
        self.ws()
        j = self.i
        while j < self.n and self.s[j].isalpha():
            j += 1
        keyword = keyword_of(self.s[self.i:j])
        if keyword is None and j == self.i and label.isdigit() and (
                j >= self.n or self.s[j] in " \t\r(;"):
            keyword = "program"  # Fanuc: a bare O1000 names the (sub)program that follows
        if keyword is None:
            raise self.error(GCodeCode.SYNTAX, "Unknown command in O line")
        self.i = j
        args: list[float] = []
        while self.peek() in ("[", "("):
            if self.peek() == "(":  # a comment between the arguments is one
                self.comment(LineItems())
                continue
            args.append(self.expression())
        if keyword in ("if", "elseif", "while", "repeat") and len(args) != 1:
            raise self.error(GCodeCode.SYNTAX, f"Left bracket missing after '{keyword}'")
        return OWord(label, keyword, args, self.column(at))

    # ---- values ---------------------------------------------------------------------------
    def number(self) -> float:
        self.ws()
        m = _NUMBER.match(self.s, self.i)
        txt = m.group(0)
        if not txt or txt == ".":
            raise self.error(GCodeCode.SYNTAX, f"bad number format (conversion failed) parsing "
                             f"'{txt}'")
        self.i = m.end()
        return _number(txt, self.column(m.start()))

    def named(self) -> str:
        """At '<': the name up to '>', without blanks, lower case."""
        close = self.s.find(">", self.i)
        if close < 0:
            raise self.error(GCodeCode.PARAMETER, "Named parameter not terminated")
        name = self.s[self.i + 1:close].replace(" ", "").replace("\t", "")
        self.i = close + 1
        return name

    def parameter_key(self) -> int | str:
        """After '#': a name, or an index from a real value (which may itself be #...)."""
        if self.peek() == "<":
            return self.named()
        at = self.i
        index = self.real_value()
        k = round(index)
        if abs(index - k) > EQUAL_TOLERANCE:
            raise self.error(GCodeCode.PARAMETER, "Parameter number must be an integer", at)
        if not 1 <= k <= MAX_PARAMETER:
            raise self.error(GCodeCode.PARAMETER, "Parameter number out of range", at)
        return k

    def real_value(self) -> float:
        self.depth += 1
        try:
            if self.depth > MAX_NESTING:
                raise self.error(GCodeCode.SYNTAX, f"a value nested more than {MAX_NESTING} deep "
                                 "(brackets, signs, functions)")
            return self._real_value()
        finally:
            self.depth -= 1

    def _real_value(self) -> float:
        c = self.peek()
        if c == "[":
            return self.expression()
        if c == "#":
            self.i += 1
            at = self.i
            key = self.parameter_key()
            try:
                return self.p.get(key)
            except GCodeError as exc:
                raise exc.located("", 0, self.column(at))
        if c == "-" or c == "+":
            self.i += 1
            v = self.real_value()
            return -v if c == "-" else v
        if "a" <= c <= "z":
            return self.function()
        return self.number()

    def function(self) -> float:
        j = self.i
        while j < self.n and self.s[j].isalpha():
            j += 1
        name = self.s[self.i:j]
        if name not in _FUNCS:
            raise self.error(GCodeCode.SYNTAX, f"Unknown word starting with {self.s[self.i]}")
        at = self.i
        self.i = j
        if name == "exists":
            return self.exists()
        if self.peek() != "[":
            raise self.error(GCodeCode.SYNTAX, "Left bracket missing after unary operation name")
        x = self.expression()
        if name == "atan":
            self.expect("/", "Slash missing after first ATAN argument")
            if self.peek() != "[":
                raise self.error(GCodeCode.SYNTAX, "Left bracket missing after slash with ATAN")
            return math.degrees(math.atan2(x, self.expression()))
        return _unary(name, x, self.column(at) - 1)

    def exists(self) -> float:
        self.expect("[", "Left bracket missing after unary operation name")
        self.expect("#", "Expected # reading parameter")
        if self.peek() == "<":
            name = self.named()
            found = self.p.exists(name)
        else:
            at = self.i
            index = self.real_value()  # (a number out of range exists nowhere: 0)
            if abs(index - round(index)) > EQUAL_TOLERANCE:
                raise self.error(GCodeCode.PARAMETER, "Parameter number must be an integer",
                                 at)
            found = 1 <= round(index) <= MAX_PARAMETER
        self.expect("]", "Expected ] reading bracketed parameter")
        return 1.0 if found else 0.0

    def expression(self) -> float:
        """At '[': a bracketed expression, binary operators by precedence, left to right."""
        self.i += 1
        values = [self.real_value()]
        ops: list[tuple[str, int, int]] = []
        while True:
            c = self.peek()
            if c == "]":
                self.i += 1
                break
            if not c:
                raise self.error(GCodeCode.SYNTAX, "Unclosed expression")
            at = self.i
            op = self.operator()
            while ops and ops[-1][1] >= op[1]:
                self._apply(values, ops.pop())
            ops.append((op[0], op[1], at))
            values.append(self.real_value())
        while ops:
            self._apply(values, ops.pop())
        return values[0]

    def operator(self) -> tuple[str, int]:
        for name, prec in _BINARY:
            if self.s.startswith(name, self.i):
                self.i += len(name)
                return name, prec
        raise self.error(GCodeCode.SYNTAX, "Unknown operation")

    def _apply(self, values: list[float], op: tuple[str, int, int]) -> None:
        b, a = values.pop(), values.pop()
        values.append(_binary(op[0], a, b, self.column(op[2])))


def _unary(name: str, x: float, at: int) -> float:
    def err(msg: str) -> GCodeError:
        return GCodeError(GCodeCode.EXPRESSION, msg, column=at + 1)
    if name == "abs":
        return abs(x)
    if name in ("acos", "asin"):
        if not -1.0 <= x <= 1.0:
            raise err(f"Argument to {name} out of range")
        return math.degrees(math.acos(x) if name == "acos" else math.asin(x))
    if name == "cos":
        return math.cos(math.radians(x))
    if name == "sin":
        return math.sin(math.radians(x))
    if name == "tan":
        return math.tan(math.radians(x))
    if name == "atan":
        return math.degrees(math.atan(x))
    if name == "exp":
        try:
            return math.exp(x)
        except OverflowError:
            raise err("Argument to exp out of range") from None
    if name == "ln":
        if x <= 0:
            raise err("Zero or negative argument to ln")
        return math.log(x)
    if name == "sqrt":
        if x < 0:
            raise err("Negative argument to sqrt")
        return math.sqrt(x)
    if name == "fix":
        return float(math.floor(x))
    if name == "fup":
        return float(math.ceil(x))
    return float(math.floor(abs(x) + 0.5)) * (1.0 if x >= 0 else -1.0)  # round


def _binary(op: str, a: float, b: float, column: int) -> float:
    def err(msg: str) -> GCodeError:
        return GCodeError(GCodeCode.EXPRESSION, msg, column=column)
    if op == "+":
        r = a + b
    elif op == "-":
        r = a - b
    elif op == "*":
        r = a * b
    elif op == "/":
        if b == 0.0:
            raise err("Attempt to divide by zero")
        r = a / b
    elif op == "mod":
        if b == 0.0:
            raise err("Attempt to divide by zero")
        r = math.fmod(a, b)
        if r < 0:
            r += abs(b)
    elif op == "**":
        if a < 0 and b != math.floor(b):
            raise err("Attempt to raise negative to non-integer power")
        if a == 0 and b < 0:
            raise err("Attempt to divide by zero")
        try:
            r = math.pow(a, b)
        except OverflowError:
            raise err("Result of ** out of range") from None
    elif op == "eq":
        r = float(abs(a - b) < EQUAL_TOLERANCE)
    elif op == "ne":
        r = float(abs(a - b) >= EQUAL_TOLERANCE)
    elif op == "gt":
        r = float(a > b)
    elif op == "ge":
        r = float(a >= b)
    elif op == "lt":
        r = float(a < b)
    elif op == "le":
        r = float(a <= b)
    elif op == "and":
        r = float(a != 0.0 and b != 0.0)
    elif op == "or":
        r = float(a != 0.0 or b != 0.0)
    else:  # xor
        r = float((a != 0.0) != (b != 0.0))
    if not math.isfinite(r):
        raise err(f"Result of {op.upper()} is not a finite number")
    return r
