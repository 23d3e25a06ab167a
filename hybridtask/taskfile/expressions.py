"""The task files' expression language, compiled to CasADi SX through a whitelisted AST.

Numbers, symbols, ``pi``, ``+ - * / ^ **``, unary ``+ -``, parentheses and the functions of
:data:`FUNCTIONS`; optionally one top-level ``<=`` or ``>=``. The text is ASCII only, so no
identifier is silently NFKC-normalised by Python (``ｓｉｎ`` is not ``sin``). Nothing is ever
evaluated in Python: numbers become CasADi constants, which CasADi folds as they are built;
a constant part that folds to NaN or inf (``9^9^9``, ``1/0``) is refused where it is written,
before a later fold can hide it (``9^9^9 - 9^9^9`` would fold to 0).
"""

from __future__ import annotations

import ast
import math
import unicodedata
from collections.abc import Callable, Mapping

import casadi

from hybridtask.errors import ExpressionError, Location, TaskFileError, UnknownNameError
from hybridtask.taskfile.spec import Expr

__all__ = [
    "FUNCTIONS",
    "MAX_DEPTH",
    "MAX_LENGTH",
    "MAX_NODES",
    "RESERVED_NAMES",
    "argument_names",
    "as_expr",
    "evaluate_constant",
    "expression_names",
    "non_ascii_problem",
    "parse_expression",
]

MAX_LENGTH = 2000
MAX_NODES = 2000
MAX_DEPTH = 100

_Fn = Callable[..., casadi.SX]

#: name -> (arity, CasADi function)
FUNCTIONS: Mapping[str, tuple[int, _Fn]] = {
    "abs": (1, casadi.fabs),
    "acos": (1, casadi.acos),
    "asin": (1, casadi.asin),
    "atan": (1, casadi.atan),
    "atan2": (2, casadi.atan2),
    "cos": (1, casadi.cos),
    "exp": (1, casadi.exp),
    "log": (1, casadi.log),
    "max": (2, casadi.fmax),
    "min": (2, casadi.fmin),
    "sin": (1, casadi.sin),
    "sqrt": (1, casadi.sqrt),
    "tan": (1, casadi.tan),
}
_CONSTANTS = {"pi": math.pi}
#: names a user may not define (functions and constants)
RESERVED_NAMES = frozenset(FUNCTIONS) | frozenset(_CONSTANTS)

_BINARY: Mapping[type[ast.operator], Callable[[casadi.SX, casadi.SX], casadi.SX]] = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: lambda a, b: a**b,
}
_OPERATOR_TEXT = {
    ast.Mod: "%",
    ast.FloorDiv: "//",
    ast.MatMult: "@",
    ast.BitAnd: "&",
    ast.BitOr: "|",
    ast.BitXor: "^",
    ast.LShift: "<<",
    ast.RShift: ">>",
    ast.Not: "not",
    ast.Invert: "~",
    ast.Lt: "<",
    ast.Gt: ">",
    ast.Eq: "==",
    ast.NotEq: "!=",
    ast.Is: "is",
    ast.IsNot: "is not",
    ast.In: "in",
    ast.NotIn: "not in",
    ast.LtE: "<=",
    ast.GtE: ">=",
    ast.And: "and",
    ast.Or: "or",
}
_CONSTRUCTS = {
    ast.Attribute: "attribute access",
    ast.Subscript: "subscript",
    ast.Lambda: "lambda",
    ast.Starred: "starred argument",
    ast.NamedExpr: "assignment expression ':='",
    ast.IfExp: "conditional expression",
    ast.Dict: "dict",
    ast.Set: "set",
    ast.List: "list",
    ast.Tuple: "tuple",
    ast.ListComp: "comprehension",
    ast.SetComp: "comprehension",
    ast.DictComp: "comprehension",
    ast.GeneratorExp: "comprehension",
    ast.Await: "await",
    ast.Yield: "yield",
    ast.YieldFrom: "yield",
    ast.JoinedStr: "f-string",
    ast.FormattedValue: "f-string",
    ast.Slice: "slice",
}


def as_expr(value: object, location: Location) -> Expr:
    """An :class:`Expr` from a YAML value: a string as is, a number as ``str(number)``."""
    if isinstance(value, bool) or not isinstance(value, str | int | float):
        raise TaskFileError(location, f"expected a number or an expression, got {value!r}")
    return Expr(value if isinstance(value, str) else str(value), location)


class _Compiler:
    """Walks a whitelisted AST and builds the CasADi expression."""

    def __init__(
        self, expr: Expr, text: str, positions: list[int], symbols: Mapping[str, casadi.SX]
    ) -> None:
        self.expr = expr
        self.text = text  # the text that was parsed (``^`` replaced by ``**``)
        self.positions = positions  # parsed character index -> original character index
        self.symbols = symbols
        self.lines = text.split("\n")

    def column(self, node: ast.AST | None, *, end: bool = False) -> int:
        """0-based column in the original text of a node's start (or end)."""
        if node is None:
            return 0
        lineno = getattr(node, "end_lineno" if end else "lineno", 1) or 1
        offset = getattr(node, "end_col_offset" if end else "col_offset", 0) or 0
        return self.original(lineno, offset)

    def original(self, lineno: int, byte_offset: int) -> int:
        """Original character index of (1-based line, UTF-8 byte offset) in the parsed text."""
        lineno = max(1, min(lineno, len(self.lines)))
        line = self.lines[lineno - 1]
        return self.original_chars(lineno, len(line.encode()[:byte_offset].decode(errors="ignore")))

    def original_chars(self, lineno: int, chars: int) -> int:
        """Original character index of (1-based line, character offset) in the parsed text."""
        lineno = max(1, min(lineno, len(self.lines)))
        index = sum(len(item) + 1 for item in self.lines[: lineno - 1]) + chars
        index = max(0, min(index, len(self.positions) - 1))
        return self.positions[index]

    def fail(self, node: ast.AST | None, reason: str, *, end: bool = False) -> ExpressionError:
        return ExpressionError(self.expr.at(self.column(node, end=end)), reason)

    def forbidden(self, node: ast.AST) -> ExpressionError:
        if isinstance(node, ast.Attribute | ast.Subscript):
            return self.fail(node.value, f"{_CONSTRUCTS[type(node)]} is not allowed", end=True)
        if isinstance(node, ast.Constant):
            kind = {bool: "boolean", str: "string", bytes: "bytes", complex: "complex number"}
            what = kind.get(type(node.value), repr(node.value))
            return self.fail(node, f"{what} constant is not allowed (only real numbers)")
        what = _CONSTRUCTS.get(type(node), type(node).__name__)
        return self.fail(node, f"{what} is not allowed in an expression")

    def folded(
        self, node: ast.AST, result: casadi.SX, operands: list[tuple[ast.AST, casadi.SX]]
    ) -> casadi.SX:
        """``result`` of ``node``, unless an operand is a NaN/inf constant that it hides.

        A non-finite constant ``node`` is left for its parent to report (the largest
        non-finite constant part is the one named), so ``9^9^9^9`` is blamed whole.
        """
        if not _non_finite(result):
            for operand, value in operands:
                if _non_finite(value):
                    raise self.not_finite(operand, value)
        return result

    def not_finite(self, node: ast.AST, value: casadi.SX) -> ExpressionError:
        start, end = self.column(node), self.column(node, end=True)
        part = self.expr.text[start:end].strip() or self.expr.text
        return ExpressionError(
            self.expr.at(start),
            f"'{part}' evaluates to {float(value)}; a constant part of an expression must be "
            "finite (within ±1.8e308, no division by zero, no root or log of a negative)",
        )

    def convert(self, node: ast.AST, depth: int = 0) -> casadi.SX:
        if depth > MAX_DEPTH:
            raise self.fail(node, f"expression is nested deeper than {MAX_DEPTH} levels")
        if isinstance(node, ast.Constant):
            return self.constant(node)
        if isinstance(node, ast.Name):
            return self.name(node)
        if isinstance(node, ast.BinOp):
            return self.binary(node, depth)
        if isinstance(node, ast.UnaryOp):
            operand = self.convert(node.operand, depth + 1)
            if isinstance(node.op, ast.USub):
                return self.folded(node, -operand, [(node.operand, operand)])
            if isinstance(node.op, ast.UAdd):
                return operand
            raise self.fail(node, f"operator '{_OPERATOR_TEXT[type(node.op)]}' is not allowed")
        if isinstance(node, ast.Call):
            return self.call(node, depth)
        if isinstance(node, ast.Compare):
            raise self.fail(node, "a comparison is only allowed at the top of a constraint")
        if isinstance(node, ast.BoolOp):
            raise self.fail(node, f"operator '{_OPERATOR_TEXT[type(node.op)]}' is not allowed")
        raise self.forbidden(node)

    def binary(self, node: ast.BinOp, depth: int) -> casadi.SX:
        """A chain ``a op b op c ...``: its left spine is folded without recursion."""
        spine: list[ast.BinOp] = []
        current: ast.expr = node
        while isinstance(current, ast.BinOp):
            spine.append(current)
            current = current.left
        result = self.convert(current, depth + 1)
        left: ast.AST = current
        for item in reversed(spine):
            op = _BINARY.get(type(item.op))
            if op is None:
                index = self.column(item.left, end=True)
                while index < len(self.expr.text) and self.expr.text[index] in " )":
                    index += 1
                raise ExpressionError(
                    self.expr.at(index),
                    f"operator '{_OPERATOR_TEXT[type(item.op)]}' is not allowed (use + - * / ^)",
                )
            right = self.convert(item.right, depth + 1)
            result = self.folded(item, op(result, right), [(left, result), (item.right, right)])
            left = item
        return result

    def constant(self, node: ast.Constant) -> casadi.SX:
        value = node.value
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.forbidden(node)
        try:
            number = float(value)
        except OverflowError as e:
            raise self.fail(node, "number is too large") from e
        if not math.isfinite(number):  # a float literal beyond the range, e.g. 1e400
            raise self.fail(node, f"number is too large (it is {number} as a float)")
        return casadi.SX(number)

    def name(self, node: ast.Name) -> casadi.SX:
        if node.id in self.symbols:
            return self.symbols[node.id]
        if node.id in _CONSTANTS:
            return casadi.SX(_CONSTANTS[node.id])
        if node.id in FUNCTIONS:
            raise self.fail(node, f"function '{node.id}' must be called, e.g. {node.id}(x)")
        available = [*self.symbols, *_CONSTANTS, *FUNCTIONS]
        raise UnknownNameError(self.expr.at(self.column(node)), "name", node.id, available)

    def call(self, node: ast.Call, depth: int) -> casadi.SX:
        if not isinstance(node.func, ast.Name):
            if isinstance(node.func, ast.Attribute | ast.Subscript | ast.Lambda):
                raise self.forbidden(node.func)
            raise self.fail(
                node.func, "only the functions " + ", ".join(FUNCTIONS) + " can be called"
            )
        name = node.func.id
        if name not in FUNCTIONS:
            raise UnknownNameError(
                self.expr.at(self.column(node.func)), "function", name, FUNCTIONS
            )
        if node.keywords:
            raise self.fail(node.keywords[0], f"keyword arguments are not allowed in {name}()")
        for arg in node.args:
            if isinstance(arg, ast.Starred):
                raise self.forbidden(arg)
        arity, function = FUNCTIONS[name]
        if len(node.args) != arity:
            plural = "s" if arity > 1 else ""
            raise self.fail(
                node.func, f"{name}() takes {arity} argument{plural}, got {len(node.args)}"
            )
        args = [self.convert(arg, depth + 1) for arg in node.args]
        return self.folded(node, function(*args), list(zip(node.args, args, strict=True)))

    def comparison(self, node: ast.Compare) -> casadi.SX:
        if len(node.ops) != 1:
            raise self.fail(node.comparators[1], "only one comparison is allowed")
        op = node.ops[0]
        if not isinstance(op, ast.LtE | ast.GtE):
            raise self.fail(
                node.comparators[0],
                f"comparison '{_OPERATOR_TEXT[type(op)]}' is not allowed (use <= or >=)",
            )
        lhs, rhs = self.convert(node.left, 1), self.convert(node.comparators[0], 1)
        margin = rhs - lhs if isinstance(op, ast.LtE) else lhs - rhs
        return self.folded(node, margin, [(node.left, lhs), (node.comparators[0], rhs)])


def _non_finite(value: casadi.SX) -> bool:
    """True for a CasADi constant that is NaN or ±inf."""
    return bool(value.is_constant()) and not math.isfinite(float(value))


def _is_name_character(char: str) -> bool:
    return ("_" + char).isidentifier()


def non_ascii_problem(text: str) -> tuple[int, str] | None:
    """(0-based index, reason) of the first non-ASCII character of ``text``, else None.

    Python folds identifiers by NFKC, so ``ｓｉｎ`` (fullwidth) or ``𝐫`` (mathematical bold)
    would silently be ``sin`` and ``r``: names are ASCII only, and so is every expression.
    """
    index = next((i for i, char in enumerate(text) if not char.isascii()), None)
    if index is None:
        return None
    char = text[index]
    code = f"U+{ord(char):04X} {unicodedata.name(char, 'unnamed character')}"
    if not _is_name_character(char):
        return index, f"character '{char}' ({code}) is not allowed: expressions are ASCII"
    start, end = index, index + 1
    while start > 0 and _is_name_character(text[start - 1]):
        start -= 1
    while end < len(text) and _is_name_character(text[end]):
        end += 1
    name = text[start:end]
    folded = unicodedata.normalize("NFKC", name)
    if folded.isascii() and folded.isidentifier():
        return index, f"identifiers must be ASCII; '{name}' looks like '{folded}'"
    if name == char:
        return index, f"identifiers must be ASCII; '{char}' ({code}) is not"
    return index, f"identifiers must be ASCII; '{name}' has '{char}' ({code})"


def _translate(text: str) -> tuple[str, list[int]]:
    """Replace ``^`` by ``**``; return the new text and new index -> original index."""
    out: list[str] = []
    positions: list[int] = []
    for index, char in enumerate(text):
        replacement = "**" if char == "^" else (" " if char in "\r\n\t" else char)
        out.append(replacement)
        positions.extend([index] * len(replacement))
    positions.append(len(text))
    return "".join(out), positions


def parse_expression(
    expr: Expr, symbols: Mapping[str, casadi.SX], *, allow_comparison: bool = False
) -> casadi.SX:
    """Compile ``expr`` to CasADi over ``symbols`` (name -> SX).

    With ``allow_comparison``, ``lhs <= rhs`` gives the margin ``rhs - lhs`` and
    ``lhs >= rhs`` gives ``lhs - rhs`` (a margin >= 0 means satisfied).
    """
    text = expr.text
    if len(text) > MAX_LENGTH:
        raise ExpressionError(
            expr.at(MAX_LENGTH), f"expression is longer than {MAX_LENGTH} characters"
        )
    if not text.strip():
        raise ExpressionError(expr.location, "empty expression")
    problem = non_ascii_problem(text)
    if problem is not None:
        raise ExpressionError(expr.at(problem[0]), problem[1])
    parsed, positions = _translate(text)
    compiler = _Compiler(expr, parsed, positions, symbols)
    try:
        tree = ast.parse(parsed, mode="eval")
    except SyntaxError as e:
        if not e.offset or e.offset > len(parsed):  # at the end of the text
            index, reason = len(text), "unexpected end of expression"
        else:
            index, reason = compiler.original_chars(e.lineno or 1, e.offset - 1), e.msg
        raise ExpressionError(expr.at(index), f"invalid expression: {reason}") from e
    except (RecursionError, MemoryError, ValueError) as e:
        raise ExpressionError(expr.location, "expression is too complex") from e
    count = sum(1 for node in ast.walk(tree) if isinstance(node, ast.expr))
    if count > MAX_NODES:
        raise ExpressionError(expr.location, f"expression has more than {MAX_NODES} terms")
    try:
        return _compile_body(compiler, tree.body, allow_comparison)
    except RecursionError as e:
        raise ExpressionError(expr.location, "expression is nested too deeply") from e


def _compile_body(compiler: _Compiler, body: ast.expr, allow_comparison: bool) -> casadi.SX:
    if isinstance(body, ast.Compare) and allow_comparison:
        result = compiler.comparison(body)
    else:
        result = compiler.convert(body)
    if _non_finite(result):
        raise compiler.not_finite(body, result)
    return result


def evaluate_constant(expr: Expr, parameters: Mapping[str, float]) -> float:
    """Value of an expression of ``parameters`` only (a waypoint, an initial value)."""
    symbols = {name: casadi.SX(float(value)) for name, value in parameters.items()}
    result = parse_expression(expr, symbols)
    try:
        return float(casadi.evalf(result))  # finite: parse_expression refuses NaN and inf
    except RuntimeError as e:
        raise ExpressionError(expr.location, "expression is not constant") from e


def expression_names(expr: Expr) -> frozenset[str]:
    """The names an expression uses (of an expression that :func:`parse_expression` took)."""
    tree = ast.parse(_translate(expr.text)[0], mode="eval")
    return frozenset(node.id for node in ast.walk(tree) if isinstance(node, ast.Name))


def argument_names(expr: Expr, functions: frozenset[str]) -> frozenset[str]:
    """The names used in the arguments of calls of ``functions`` (``sin(r*s)``: r, s)."""
    tree = ast.parse(_translate(expr.text)[0], mode="eval")
    return frozenset(
        inner.id
        for node in ast.walk(tree)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
        and node.func.id in functions
        for arg in node.args
        for inner in ast.walk(arg)
        if isinstance(inner, ast.Name)
    )
