"""The expression language: values, precedence, rejections with columns, bounds."""

from __future__ import annotations

import ast
import math

import casadi
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from hybridtask.errors import ExpressionError, Location, TaskFileError, UnknownNameError
from hybridtask.taskfile.expressions import (
    MAX_LENGTH,
    as_expr,
    evaluate_constant,
    parse_expression,
)
from hybridtask.taskfile.spec import Expr

HERE = Location("t.yaml", 7, 20, "environment.pose.position[1]")
X, Y = casadi.SX.sym("x"), casadi.SX.sym("y")
SYMBOLS = {"x": X, "y": Y, "s_D": casadi.SX.sym("s_D"), "s_D_dot": casadi.SX.sym("s_D_dot")}


def value(text: str, **env: float) -> float:
    """Compile ``text`` and evaluate it at x, y (default 0)."""
    sx = parse_expression(Expr(text, HERE), SYMBOLS, allow_comparison=True)
    f = casadi.Function("f", [X, Y], [sx])
    return float(f(env.get("x", 0.0), env.get("y", 0.0)))


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("1 + 2*3", 7.0),
        ("2*3^2", 18.0),
        ("-2^2", -4.0),
        ("2^3^2", 512.0),
        ("2**3**2", 512.0),
        ("(1 + 2)^2", 9.0),
        ("x + y^2", 1.0 + 9.0),
        ("0.5*x*y^2", 0.5 * 1 * 9),
        ("+x - -y", 4.0),
        ("2^-1", 0.5),
        ("10/4", 2.5),
        ("pi", math.pi),
        ("sin(pi/2)", 1.0),
        ("cos(0)", 1.0),
        ("tan(0)", 0.0),
        ("asin(1)", math.pi / 2),
        ("acos(1)", 0.0),
        ("atan(1)", math.pi / 4),
        ("atan2(1, -1)", 3 * math.pi / 4),
        ("sqrt(16)", 4.0),
        ("exp(0)", 1.0),
        ("log(1)", 0.0),
        ("abs(-3)", 3.0),
        ("min(x, y)", 1.0),
        ("max(x, y)", 3.0),
        ("1e-3", 1e-3),
        (".5", 0.5),
        ("x\n+ 1", 2.0),
    ],
)
def test_values(text: str, expected: float) -> None:
    assert value(text, x=1.0, y=3.0) == pytest.approx(expected, rel=1e-14, abs=1e-15)


def test_comparison_margins() -> None:
    assert value("x <= 3", x=1.0) == pytest.approx(2.0)
    assert value("x >= 3", x=1.0) == pytest.approx(-2.0)
    assert value("sqrt(x^2 + y^2) <= 2*x", x=3.0, y=4.0) == pytest.approx(1.0)
    with pytest.raises(ExpressionError, match="only allowed at the top"):
        parse_expression(Expr("x <= 1", HERE), SYMBOLS)


def test_symbols_are_used() -> None:
    sx = parse_expression(Expr("0.5*x*s_D_dot^2", HERE), SYMBOLS)
    assert casadi.depends_on(sx, SYMBOLS["s_D_dot"])
    assert not casadi.depends_on(sx, SYMBOLS["s_D"])


def test_power_tower_is_refused_whole_without_evaluating_it() -> None:
    with pytest.raises(ExpressionError, match=r"'9\^9\^9\^9\^9\^9' evaluates to inf") as info:
        parse_expression(Expr("x + 9^9^9^9^9^9", HERE), SYMBOLS)
    assert info.value.location == HERE.shifted(4)  # the largest part that is inf


@pytest.mark.parametrize(
    ("text", "column", "part"),
    [
        ("9^9^9-9^9^9", 0, "'9^9^9' evaluates to inf"),  # would fold to 0
        ("x + 0*(9^9^9)", 7, "'9^9^9' evaluates to inf"),  # would fold to 0
        ("x - 2^1024 + 2^1024", 4, "'2^1024' evaluates to inf"),
        ("s_D/0", 0, "'s_D/0' evaluates to inf"),  # CasADi folds it to inf
        ("y + sqrt(-1)", 4, "'sqrt(-1)' evaluates to nan"),
        ("max(log(0), x)", 4, "'log(0)' evaluates to -inf"),
        ("-(9^9^9)", 0, "'-(9^9^9)' evaluates to -inf"),
        ("x <= exp(1000)", 5, "'exp(1000)' evaluates to inf"),
        ("x + 1e400", 4, "number is too large"),
    ],
)
def test_non_finite_constant_parts_are_refused(text: str, column: int, part: str) -> None:
    with pytest.raises(ExpressionError) as info:
        parse_expression(Expr(text, HERE), SYMBOLS, allow_comparison=True)
    assert part in info.value.reason
    assert info.value.location == HERE.shifted(column)


def test_parameters_substituted_as_constants_must_not_overflow() -> None:
    symbols = {**SYMBOLS, "g": casadi.SX(1e300)}
    with pytest.raises(ExpressionError, match="'g\\*g' evaluates to inf") as info:
        parse_expression(Expr("x + g*g", HERE), symbols)
    assert info.value.location == HERE.shifted(4)
    assert value("1e300*1e8/1e10") == pytest.approx(1e298)  # finite at every step


def test_huge_literal_is_rejected() -> None:
    with pytest.raises(ExpressionError, match="too large"):
        parse_expression(Expr("1" + "0" * 400, HERE), {})


def _fails(text: str, *, comparison: bool = False) -> TaskFileError:
    with pytest.raises(ExpressionError) as info:
        parse_expression(Expr(text, HERE), SYMBOLS, allow_comparison=comparison)
    error = info.value
    assert error.location is not None
    assert str(error).startswith(f"t.yaml:7:{error.location.column}: environment.pose.")
    return error


@pytest.mark.parametrize(
    ("text", "column", "words"),
    [
        ("__import__('os').system('x')", 16, "attribute"),
        ("().__class__", 2, "attribute"),
        ("lambda: 1", 0, "lambda"),
        ("s_D.real", 3, "attribute"),
        ("x[0]", 1, "subscript"),
        ('"a"', 0, "string"),
        ("1 + 'a'", 4, "string"),
        ("sin(1, 2)", 0, "takes 1 argument, got 2"),
        ("atan2(1)", 0, "takes 2 arguments, got 1"),
        ("sin(x=1)", 4, "keyword"),
        ("min(*x)", 4, "starred"),
        ("[x, y]", 0, "list"),
        ("(x, y)", 0, "tuple"),
        ("x if y else 1", 0, "conditional"),
        ("(y := 2)", 1, "assignment"),
        ("[i for i in x]", 0, "comprehension"),
        ("f'{x}'", 0, "f-string"),
        ("True", 0, "boolean"),
        ("1j", 0, "complex"),
        ("x % 2", 2, "'%'"),
        ("x // 2", 2, "'//'"),
        ("x & y", 2, "'&'"),
        ("not x", 0, "'not'"),
        ("~x", 0, "'~'"),
        ("x and y", 0, "'and'"),
        ("sin", 0, "must be called"),
        ("x +", 3, "unexpected end"),
        ("x y", 2, "invalid syntax"),
        ("x^^2", 2, "invalid syntax"),
        ("", 0, "empty"),
    ],
)
def test_forbidden_constructs(text: str, column: int, words: str) -> None:
    error = _fails(text)
    assert words in error.reason
    assert error.location == HERE.shifted(column)


def test_comparison_rules() -> None:
    assert _fails("x < 1", comparison=True).location == HERE.shifted(4)
    assert "only one comparison" in _fails("0 <= x <= 1", comparison=True).reason
    assert "(use <= or >=)" in _fails("x == 1", comparison=True).reason


def test_unknown_name_lists_available() -> None:
    with pytest.raises(UnknownNameError) as info:
        parse_expression(Expr("x + foo", HERE), SYMBOLS)
    error = info.value
    assert error.name == "foo" and error.kind == "name"
    assert error.location == HERE.shifted(4)
    assert {"x", "y", "s_D", "pi", "sin", "atan2"} <= set(error.available)
    assert list(error.available) == sorted(error.available)


def test_unknown_function() -> None:
    with pytest.raises(UnknownNameError) as info:
        parse_expression(Expr("2*foo(1)", HERE), SYMBOLS)
    assert info.value.kind == "function" and info.value.location == HERE.shifted(2)
    assert "sqrt" in info.value.available


def test_columns_account_for_caret() -> None:
    error = _fails("x^2^2 + y % 3")
    assert error.location == HERE.shifted(10)


@pytest.mark.parametrize(
    ("text", "column", "reason"),
    [
        ("ｓｉｎ(x)", 0, "identifiers must be ASCII; 'ｓｉｎ' looks like 'sin'"),
        ("2*𝐫", 2, "identifiers must be ASCII; '𝐫' looks like 'r'"),
        ("x + s_Ｄ_dot", 6, "identifiers must be ASCII; 's_Ｄ_dot' looks like 's_D_dot'"),
        ("x + ä + β", 4, "identifiers must be ASCII; 'ä' (U+00E4 LATIN SMALL LETTER A WITH"),
        ("xé", 1, "'xé' has 'é' (U+00E9"),
        ("s_D²", 3, "character '²' (U+00B2 SUPERSCRIPT TWO) is not allowed"),
        ("x\u00a0+ 1", 1, "NO-BREAK SPACE"),
    ],
)
def test_non_ascii_is_refused_where_it_is(text: str, column: int, reason: str) -> None:
    error = _fails(text)
    assert reason in error.reason
    assert error.location == HERE.shifted(column)


def test_length_and_size_bounds() -> None:
    parse_expression(Expr("+".join(["x"] * 900), HERE), SYMBOLS)  # long flat sums are fine
    with pytest.raises(ExpressionError, match="longer than"):
        parse_expression(Expr("x" + "+x" * MAX_LENGTH, HERE), SYMBOLS)
    with pytest.raises(ExpressionError, match="nested"):
        parse_expression(Expr("-" * 500 + "x", HERE), SYMBOLS)
    with pytest.raises(ExpressionError):
        parse_expression(Expr("(" * 300 + "x" + ")" * 300, HERE), SYMBOLS)


def test_evaluate_constant() -> None:
    assert evaluate_constant(Expr("2*r + pi", HERE), {"r": 0.5}) == pytest.approx(1 + math.pi)
    assert evaluate_constant(as_expr(6.2832, HERE), {}) == 6.2832
    assert evaluate_constant(as_expr(3, HERE), {}) == 3.0
    with pytest.raises(UnknownNameError) as info:
        evaluate_constant(Expr("s_D + r", HERE), {"r": 0.5})
    assert info.value.name == "s_D" and "r" in info.value.available
    for text in ("1/0", "log(0)", "sqrt(-1)", "9^9^9"):
        with pytest.raises(ExpressionError, match="evaluates to") as error:
            evaluate_constant(Expr(text, HERE), {})
        assert error.value.location == HERE


def test_as_expr() -> None:
    assert as_expr(1e-3, HERE).text == "0.001"
    assert as_expr(2, HERE) == Expr("2", HERE)
    with pytest.raises(TaskFileError, match="expected a number or an expression"):
        as_expr(True, HERE)
    with pytest.raises(TaskFileError):
        as_expr([1], HERE)


# -- property: arithmetic over numbers agrees with Python's own float arithmetic -------------

_numbers = st.floats(min_value=0.0, max_value=1e6, allow_nan=False).map(repr) | st.integers(
    0, 1000
).map(lambda n: f"{n}.0")
_ops = st.sampled_from(["+", "-", "*", "/", "^", "**"])


def _combine(children: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    binary = st.tuples(children, _ops, children, st.booleans()).map(
        lambda t: f"({t[0]} {t[1]} {t[2]})" if t[3] else f"{t[0]} {t[1]} {t[2]}"
    )
    unary = st.tuples(st.sampled_from(["-", "+"]), children).map(lambda t: f"{t[0]}({t[1]})")
    return binary | unary


def _python(node: ast.expr) -> float | None:
    """CPython's value of a generated, numbers-only expression (never user input); None where
    it raises or is not a finite float."""
    try:
        value = eval(compile(ast.Expression(node), "<generated>", "eval"), {"__builtins__": {}})
    except (ZeroDivisionError, OverflowError):
        return None
    return value if isinstance(value, float) and math.isfinite(value) else None


@settings(max_examples=300, deadline=None)
@given(st.recursive(_numbers, _combine, max_leaves=12))
def test_arithmetic_matches_python(text: str) -> None:
    """The oracle is CPython itself. A task's expression refuses a non-finite constant part
    even where the whole is finite (0 / (1 / 1e-309)), so those texts are not compared."""
    tree = ast.parse(text.replace("^", "**"), mode="eval")
    expected = _python(tree.body)
    assume(expected is not None)
    assume(all(_python(node) is not None for node in ast.walk(tree.body)
               if isinstance(node, ast.expr)))
    got = float(casadi.evalf(parse_expression(Expr(text, HERE), {})))
    assert got == pytest.approx(expected, rel=1e-9, abs=1e-12)
