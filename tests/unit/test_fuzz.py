"""Property-based fuzzing of the spec loader: YAML reading, the schema, the expression parser.

Properties (each over many generated inputs):

* ``yaml_text``      arbitrary text, and text over YAML's special characters, as a spec file;
* ``spec_mutation``  the bundled specs with random key deletions, renames and value
                     replacements (random YAML scalars, lists, mappings, strings), dumped to
                     YAML, plus character-level edits of the spec text;
* ``schema_shape``   random plain data in the shape of a spec, validated without YAML;
* ``expr_tokens``    expression text joined from the language's tokens and its near misses;
* ``expr_python``    Python-like snippets (attributes, calls, lambdas, comprehensions, ...)
                     and arbitrary text, as expressions.

The only exception allowed to escape is ``SpecError``. While the code under test runs,
``eval``, ``exec``, ``compile`` (except ``ast.parse``'s ``PyCF_ONLY_AST``), ``sympify`` (of a
string), ``parse_expr`` and ``lambdify`` are replaced by guards that record the call and raise:
no fuzzed text may ever be executed.

The number of examples per property is ``CHAINSYM_FUZZ_EXAMPLES`` (default 150 in the
default suite). The ``slow`` variants (``make fuzz``: ``CHAINSYM_FUZZ_EXAMPLES=10000 pytest
-m slow -k fuzz``) run at least that many per property; the number of examples actually run
is printed in the terminal summary (``chainsym fuzz: ...``).
"""

from __future__ import annotations

import ast
import builtins
import contextlib
import copy
import math
import os
import sys
import warnings
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
import sympy
import sympy.parsing.sympy_parser
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from chainsym.errors import SpecError
from chainsym.specfile import load_spec, load_spec_text, parse_expr_safe
from chainsym.model.symbols import sym
from chainsym.specfile.schema import build_spec
from chainsym.specfile.yamlsafe import Located
import chainsym.derivation.dynamics  # noqa: F401  (imported lazily by the loader: import it now)

ROOT = Path(__file__).resolve().parents[2]
SPEC_TEXTS = {p.stem: p.read_text() for p in sorted((ROOT / "specs").glob("*.yaml"))}
SPEC_DATA = {name: yaml.safe_load(text) for name, text in SPEC_TEXTS.items()}
# Warm up: modules the loader imports lazily (codecs, numpy.random, ...) are imported now,
# not under the guards (importing runs module code through exec, namedtuple through eval).
b"".decode("utf-8-sig")
for _path in sorted((ROOT / "specs").glob("*.yaml")):
    load_spec(_path)

DEFAULT_EXAMPLES = int(os.environ.get("CHAINSYM_FUZZ_EXAMPLES", "150"))
SLOW_EXAMPLES = max(10_000, int(os.environ.get("CHAINSYM_FUZZ_EXAMPLES", "10000")))

#: examples run per property in this process (printed in the terminal summary)
COUNTS: Counter = Counter()


# ---- no code execution ----------------------------------------------------------------------
class CodeExecuted(BaseException):
    """Raised by the guards; a BaseException so that no ``except Exception`` can hide it."""


_SYMPIFY_MODULE = sys.modules["sympy.core.sympify"]
_LAMBDIFY_MODULE = sys.modules["sympy.utilities.lambdify"]


@contextlib.contextmanager
def no_code_execution():
    """Replace every way to run text as code by a guard; fail if any was reached."""
    calls: list[str] = []
    real_compile = builtins.compile
    real_sympify = _SYMPIFY_MODULE.sympify

    def refuse(name: str):
        def guard(*args, **kwargs):
            calls.append(f"{name}{tuple(args)!r:.200}")
            raise CodeExecuted(name)
        return guard

    def compile_guard(source, filename, mode, flags=0, *args, **kwargs):
        if flags & ast.PyCF_ONLY_AST:           # ast.parse: builds a tree, runs nothing
            return real_compile(source, filename, mode, flags, *args, **kwargs)
        calls.append(f"compile(mode={mode!r}, {source!r:.200})")
        raise CodeExecuted("compile")

    real_exec = builtins.exec

    def exec_guard(code, *args, **kwargs):
        # importlib runs a module's code object with exec: allow exactly that (a code object
        # compiled from a file on disk, before the guards), refuse everything else
        if isinstance(code, type(compile_guard.__code__)) and code.co_name == "<module>" \
                and os.path.isfile(code.co_filename):
            return real_exec(code, *args, **kwargs)
        calls.append(f"exec({code!r:.200})")
        raise CodeExecuted("exec")

    def sympify_guard(a, *args, **kwargs):
        if isinstance(a, (str, bytes)) or any(isinstance(v, (str, bytes)) for v in args):
            calls.append(f"sympify({a!r:.200})")
            raise CodeExecuted("sympify")
        return real_sympify(a, *args, **kwargs)

    patches = [
        (builtins, "eval", refuse("eval")),
        (builtins, "exec", exec_guard),
        (builtins, "compile", compile_guard),
        (sympy, "sympify", sympify_guard),
        (_SYMPIFY_MODULE, "sympify", sympify_guard),
        (sympy, "parse_expr", refuse("parse_expr")),
        (sympy.parsing.sympy_parser, "parse_expr", refuse("parse_expr")),
        (sympy, "lambdify", refuse("lambdify")),
        (_LAMBDIFY_MODULE, "lambdify", refuse("lambdify")),
    ]
    saved = [(obj, name, getattr(obj, name)) for obj, name, _ in patches]
    for obj, name, new in patches:
        setattr(obj, name, new)
    try:
        yield calls
    finally:
        for obj, name, old in saved:
            setattr(obj, name, old)
    assert not calls, f"text reached a code-executing function: {calls}"


def only_spec_errors(fn, *args):
    """Run ``fn(*args)`` under the guards; return its value or the SpecError it raised."""
    with no_code_execution(), warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            out = fn(*args)
        except SpecError as exc:
            text = str(exc)
            assert text and "\n" not in text, repr(text)
            assert exc.exit_status == 2
            out = exc
    # a warning would be a second line on stderr next to the one-line error
    assert not caught, [f"{w.category.__name__}: {w.message}" for w in caught]
    return out


def test_guards_catch_execution():
    """The guards themselves work (and ast.parse still does)."""
    with pytest.raises(CodeExecuted):
        with no_code_execution():
            eval("1")  # noqa: S307
    with pytest.raises(CodeExecuted):
        with no_code_execution():
            sympy.sympify("x + 1")
    with pytest.raises(CodeExecuted):
        with no_code_execution():
            sympy.parsing.sympy_parser.parse_expr("x")
    with no_code_execution():
        ast.parse("x + 1", mode="eval")
        assert sympy.sympify(1) == 1
    # and the bundled specs load under them
    for path in sorted((ROOT / "specs").glob("*.yaml")):
        with no_code_execution():
            load_spec(path)


# ---- value strategies -------------------------------------------------------------------------
NAMES = ["x", "y", "t", "theta", "X", "Y", "u1", "u2", "m", "I", "R", "L", "P", "x1", "x2",
         "x3", "x4", "v1", "v2", "pi", "E", "I", "oo", "zoo", "nan", "S", "Symbol", "os",
         "sys", "open", "eval", "exec", "compile", "getattr", "globals", "print", "input",
         "__import__", "__builtins__", "__class__", "__dict__", "_", "_x", "ε", "θ", "None",
         "True", "False", "lambda", "import"]
FUNCS = ["sin", "cos", "tan", "exp", "log", "sqrt", "Abs", "sign", "tanh", "atan2", "atan",
         "asin", "floor", "Max", "Piecewise", "integrate", "diff", "N", "evalf", "eval"]
NUMBERS = ["0", "1", "2", "10", "3.5", ".5", "5.", "1e3", "1e-3", "1e80", "1e81", "1e400",
           "1e-400", "0x1f", "0o17", "0b101", "1_000", "1j", "99999999999999999999999999999"
           "9999999999999999999999999999999999999999999999999999999999999999999999999999",
           "64", "65", "0.5", "-1", "1/3"]
OPERATORS = ["+", "-", "*", "/", "**", "//", "%", "@", "^", "&", "|", "~", "<<", ">>", "<",
             ">", "<=", "==", "!=", "=", ":=", "and", "or", "not", "if", "else", "for", "in",
             "is", "lambda", ":"]
PUNCT = ["(", ")", "(", ")", "[", "]", "{", "}", ",", ".", ";", "'", '"', "`", "#", "\\",
         "!", "$", "?", "\n", "\t", "...", "*", "**"]
TOKENS = NAMES + FUNCS + NUMBERS + OPERATORS + PUNCT

EXPR_STRINGS = st.sampled_from([
    "0.2*sin(t)", "u1*cos(theta)", "1/R", "-L/R", "m", "I", "m**2", "x3*u2", "1/0", "log(0)",
    "sqrt(-1)", "(-1)**0.5", "exp(1000)", "10**10**10", "2**65", "x**65", "sin(exp(1e30))",
    "__import__('os').system('true')", "().__class__.__bases__[0]", "lambda: 0", "u1[0]",
    "open('/etc/passwd')", "eval('1')", "m if m else I", "[m, I]", "{m: I}", "m.real",
    "", " ", "#", "'m'", "atan2(1)", "sin(1, 2)", "Abs(x=1)", "sign(*m)", "pi", "E", "nan",
    "oo", "zoo", "t", "theta + theta", "1e400", "1e-400", "0x10", "1_0", "2j",
])

_LANG_ATOMS = st.one_of(st.sampled_from(["x", "y", "t", "theta", "u1", "u2", "m", "R", "pi"]),
                        st.sampled_from(NUMBERS[:12] + ["64", "65", "0.5", "1e80", "1e81"]),
                        st.integers(0, 10**6).map(str),
                        st.floats(0, 1e6, allow_nan=False).map(repr))


def _lang_compound(children):
    return st.one_of(
        st.tuples(children, st.sampled_from(["+", "-", "*", "/", "**"]), children)
        .map(lambda p: f"{p[0]}{p[1]}{p[2]}"),
        st.tuples(children, st.sampled_from(["+", "-", "*", "/", "**"]), children)
        .map(lambda p: f"({p[0]}){p[1]}({p[2]})"),
        children.map(lambda a: f"-{a}"),
        children.map(lambda a: f"+({a})"),
        st.tuples(st.sampled_from(["sin", "cos", "tan", "exp", "log", "sqrt", "Abs", "sign",
                                   "tanh"]), children).map(lambda p: f"{p[0]}({p[1]})"),
        st.tuples(children, children).map(lambda p: f"atan2({p[0]}, {p[1]})"),
    )


#: expressions of the spec language itself (mostly valid, some huge or undefined)
LANG_EXPRS = st.recursive(_LANG_ATOMS, _lang_compound, max_leaves=12)

SCALARS = st.one_of(
    st.none(), st.booleans(),
    st.integers(min_value=-10**30, max_value=10**30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -1, 1, 0.0, -0.0, 1e-300, 1e300, 3, 4, 5, 99, 100, 10**7]),
    st.text(max_size=20), EXPR_STRINGS,
    st.sampled_from(["auto", "kinematic", "adaptive", "robust", "rk4", "rest", "matched",
                     "ring", "path", "complete", "star", "random", "chainsym/1", "r1", "c1",
                     "yes", "on", "~", "null", ".nan", "-.inf", "2001-01-01", "<<"]),
)
YAML_VALUES = st.recursive(
    SCALARS,
    lambda children: st.one_of(
        st.lists(children, max_size=4),
        st.dictionaries(st.one_of(st.text(max_size=8), st.sampled_from(NAMES),
                                  st.integers(-3, 3), st.none(), st.booleans()),
                        children, max_size=4)),
    max_leaves=12)


def _containers(tree: Any, out: list) -> list:
    """Every (container, key) pair in a nested dict/list tree."""
    if isinstance(tree, dict):
        for k in list(tree):
            out.append((tree, k))
            _containers(tree[k], out)
    elif isinstance(tree, list):
        for i in range(len(tree)):
            out.append((tree, i))
            _containers(tree[i], out)
    return out


def _misspell(word: str, data) -> str:
    if not word:
        return "x"
    i = data.draw(st.integers(0, len(word) - 1))
    how = data.draw(st.sampled_from(["drop", "double", "swap", "case"]))
    if how == "drop":
        return word[:i] + word[i + 1:] or "_"
    if how == "double":
        return word[:i] + word[i] + word[i:]
    if how == "swap" and i + 1 < len(word):
        return word[:i] + word[i + 1] + word[i] + word[i + 2:]
    return word.swapcase()


def mutate_tree(data) -> Any:
    """One of the bundled specs as plain data, with 1-4 random edits."""
    name = data.draw(st.sampled_from(sorted(SPEC_DATA)))
    tree = copy.deepcopy(SPEC_DATA[name])
    for _ in range(data.draw(st.integers(1, 4))):
        spots = _containers(tree, [])
        if not spots:
            break
        container, key = data.draw(st.sampled_from(spots))
        op = data.draw(st.sampled_from(["delete", "rename", "replace", "replace", "duplicate"]))
        if op == "delete":
            del container[key]
        elif op == "rename" and isinstance(container, dict):
            new = data.draw(st.one_of(st.text(max_size=10), st.just(_misspell(str(key), data)),
                                      st.sampled_from(NAMES)))
            value = container.pop(key)
            container[new] = value
        elif op == "duplicate" and isinstance(container, list):
            container.insert(key, copy.deepcopy(container[key]))
        else:
            container[key] = data.draw(YAML_VALUES)
    return tree


def mutate_text(data) -> str:
    """Character-level edits of a bundled spec's text."""
    text = SPEC_TEXTS[data.draw(st.sampled_from(sorted(SPEC_TEXTS)))]
    for _ in range(data.draw(st.integers(1, 6))):
        pos = data.draw(st.integers(0, len(text)))
        op = data.draw(st.sampled_from(["insert", "delete", "replace"]))
        piece = data.draw(st.one_of(st.sampled_from(list(":-[]{}&*!|>'\"#%@`,? \n\t") +
                                                    ["&a ", "*a", "!!python/name:os.system ",
                                                     "<<: ", "- ", "\t", "\x00", "\ufeff"]),
                                    st.text(max_size=4)))
        if op == "insert":
            text = text[:pos] + piece + text[pos:]
        elif op == "delete":
            text = text[:pos] + text[pos + data.draw(st.integers(1, 20)):]
        else:
            text = text[:pos] + piece + text[pos + len(piece):]
    return text


YAML_ALPHABET = st.lists(st.sampled_from(list("abcxyz019.:-_ []{},&*!|>'\"#%@`?~\n\t<=")
                                         + ["!!", "!!python/object:os.system ", "&a ", "*a",
                                            "<<: ", "---\n", "...\n", "- ", ": "]),
                         max_size=60).map("".join)


def reshape(template: Any, data, rate: int, depth: int = 0) -> Any:
    """Random plain data in the shape of ``template`` (a bundled spec as plain data): every
    node is kept with probability 1 - rate/100, otherwise replaced by a random value of the
    same kind (or, one time in five, by anything at all)."""
    changed = data.draw(st.integers(0, 99)) < rate
    if changed and data.draw(st.integers(0, 4)) == 0 or depth > 12:
        return data.draw(YAML_VALUES)                          # anything at all
    if isinstance(template, dict):
        out = {}
        for k, v in template.items():
            if data.draw(st.integers(0, 99)) < rate // 2:
                continue                                       # drop a key
            out[k] = reshape(v, data, rate, depth + 1)
        if data.draw(st.integers(0, 99)) < rate // 2:
            out[data.draw(st.sampled_from(NAMES + ["count", "initial", "kind", "chained_form",
                                                   "n", "x0", "q0", "beta0", "a_hat0"]))] = \
                data.draw(YAML_VALUES)
        return out
    if isinstance(template, list):
        size = len(template) + (data.draw(st.integers(-2, 2)) if changed else 0)
        return [reshape(template[min(i, len(template) - 1)] if template else None, data,
                        rate, depth + 1) for i in range(max(0, size))]
    if not changed:
        return template
    if isinstance(template, bool):
        return data.draw(st.booleans())
    if isinstance(template, (int, float)):
        return data.draw(st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                                   st.integers(-10**6, 10**6),
                                   st.sampled_from([0, 0.0, -1, 1, 1e-9, 1e9, 2, 3])))
    if isinstance(template, str):
        return data.draw(st.one_of(EXPR_STRINGS, LANG_EXPRS, st.sampled_from(NAMES),
                                   st.text(max_size=12)))
    return data.draw(SCALARS)


def token_text(data) -> str:
    tokens = data.draw(st.lists(st.sampled_from(TOKENS), min_size=1, max_size=25))
    seps = data.draw(st.lists(st.sampled_from(["", " ", "  "]), min_size=len(tokens),
                              max_size=len(tokens)))
    return "".join(t + s for t, s in zip(tokens, seps))


_ATOMS = st.one_of(st.sampled_from([n for n in NAMES if n not in ("lambda", "import")]),
                   st.sampled_from(NUMBERS),
                   st.text(max_size=6).map(repr), st.sampled_from(["x", "y", "t"]))


def _compound(children):
    two = st.tuples(children, children)
    three = st.tuples(children, children, children)
    name = st.sampled_from(NAMES + FUNCS)
    return st.one_of(
        st.tuples(children, st.sampled_from([o for o in OPERATORS[:18] if o != "~"]),
                  children).map(" ".join),
        children.map(lambda a: f"({a})"),
        st.tuples(name, st.lists(children, max_size=3)).map(
            lambda p: f"{p[0]}({', '.join(p[1])})"),
        st.tuples(children, name).map(lambda p: f"{p[0]}.{p[1]}"),
        two.map(lambda p: f"{p[0]}[{p[1]}]"),
        two.map(lambda p: f"{p[0]}[{p[1]}:]"),
        children.map(lambda a: f"lambda q: {a}"),
        two.map(lambda p: f"[{p[0]} for q in {p[1]}]"),
        two.map(lambda p: f"{{{p[0]} for q in {p[1]}}}"),
        two.map(lambda p: f"({p[0]} for q in {p[1]})"),
        three.map(lambda p: f"{p[0]} if {p[1]} else {p[2]}"),
        children.map(lambda a: f"-{a}"),
        children.map(lambda a: f"not {a}"),
        children.map(lambda a: f"~{a}"),
        two.map(lambda p: f"{{{p[0]}: {p[1]}}}"),
        two.map(lambda p: f"[{p[0]}, {p[1]}]"),
        two.map(lambda p: f"({p[0]}, {p[1]})"),
        children.map(lambda a: f"f'{{{a}}}'"),
        children.map(lambda a: f"(q := {a})"),
        two.map(lambda p: f"{p[0]}(*{p[1]})"),
        two.map(lambda p: f"sin({p[0]}, k={p[1]})"),
        children.map(lambda a: f"await {a}"),
        children.map(lambda a: f"(yield {a})"),
        two.map(lambda p: f"{p[0]} and {p[1]}"),
        two.map(lambda p: f"{p[0]} < {p[1]}"),
    )


PYTHON_SNIPPETS = st.recursive(_ATOMS, _compound, max_leaves=10)
#: statements where an expression belongs
PYTHON_STATEMENTS = st.one_of(
    PYTHON_SNIPPETS.map(lambda a: f"import {a}"),
    st.tuples(PYTHON_SNIPPETS, PYTHON_SNIPPETS).map(lambda p: f"{p[0]}; {p[1]}"),
    st.tuples(PYTHON_SNIPPETS, PYTHON_SNIPPETS).map(lambda p: f"{p[0]} = {p[1]}"),
    PYTHON_SNIPPETS.map(lambda a: f"{a}\nimport os"))

EXPR_ALLOWED = {name: sym(name) for name in ("x", "y", "theta", "u1", "u2", "m", "R")}
EXPR_ALLOWED["t"] = sympy.Symbol("t", real=True)


# ---- the properties ---------------------------------------------------------------------------
def prop_yaml_text(text: str) -> None:
    out = only_spec_errors(load_spec_text, text)
    assert isinstance(out, SpecError) or out.name


def prop_spec_mutation(text: str) -> None:
    only_spec_errors(load_spec_text, text)


def prop_schema_shape(tree: Any) -> None:
    only_spec_errors(build_spec, Located(tree, {}))


def prop_expr(text: str) -> None:
    out = only_spec_errors(parse_expr_safe, text, EXPR_ALLOWED, "model.kinematics.X")
    if not isinstance(out, SpecError):
        assert isinstance(out, sympy.Expr)
        assert out.free_symbols <= set(EXPR_ALLOWED.values()), (text, out)
        assert not out.has(sympy.zoo, sympy.nan, sympy.oo, sympy.I), (text, out)


@st.composite
def yaml_texts(draw):
    return draw(st.one_of(st.text(max_size=300), YAML_ALPHABET))


@st.composite
def mutated_specs(draw):
    data = _Drawer(draw)
    if draw(st.booleans()):
        tree = mutate_tree(data)
        return yaml.safe_dump(tree, sort_keys=False, allow_unicode=draw(st.booleans()))
    return mutate_text(data)


@st.composite
def spec_shaped(draw):
    data = _Drawer(draw)
    rate = draw(st.sampled_from([1, 2, 5, 10, 30]))
    return reshape(SPEC_DATA[draw(st.sampled_from(sorted(SPEC_DATA)))], data, rate)


@st.composite
def token_exprs(draw):
    kind = draw(st.integers(0, 2))
    if kind == 0:
        return token_text(_Drawer(draw))
    text = draw(LANG_EXPRS)
    if kind == 2:                                      # one token inserted somewhere
        pos = draw(st.integers(0, len(text)))
        text = text[:pos] + draw(st.sampled_from(TOKENS)) + text[pos:]
    return text


@st.composite
def python_exprs(draw):
    kind = draw(st.integers(0, 9))                 # mostly expressions, some statements/text
    if kind < 7:
        return draw(PYTHON_SNIPPETS)
    return draw([PYTHON_STATEMENTS, st.text(max_size=60), YAML_ALPHABET][kind - 7])


class _Drawer:
    """Gives the helpers above ``data.draw`` inside a composite strategy."""

    def __init__(self, draw):
        self.draw = draw


PROPERTIES = {
    "yaml_text": (prop_yaml_text, yaml_texts()),
    "spec_mutation": (prop_spec_mutation, mutated_specs()),
    "schema_shape": (prop_schema_shape, spec_shaped()),
    "expr_tokens": (prop_expr, token_exprs()),
    "expr_python": (prop_expr, python_exprs()),
}

_HEALTH = [HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much,
           HealthCheck.large_base_example]


def _run(name: str, examples: int) -> None:
    prop, strategy = PROPERTIES[name]

    @settings(max_examples=examples, deadline=None, suppress_health_check=_HEALTH,
              print_blob=True)
    @given(strategy)
    def run(value):
        COUNTS[name] += 1
        prop(value)

    before = COUNTS[name]
    run()
    ran = COUNTS[name] - before
    print(f"chainsym fuzz: {name}: {ran} examples")
    assert ran >= min(examples, 50), f"{name}: only {ran} examples ran"


@pytest.fixture(scope="module", autouse=True)
def _report_counts(request):
    """Print the examples run per property in the terminal summary (without xdist)."""
    class Summary:
        def pytest_terminal_summary(self, terminalreporter):
            if COUNTS:
                total = sum(COUNTS.values())
                parts = ", ".join(f"{k} {v}" for k, v in sorted(COUNTS.items()))
                terminalreporter.write_line(
                    f"chainsym fuzz: {total} examples in total ({parts})")

    pm = request.config.pluginmanager
    if not pm.has_plugin("chainsym-fuzz-summary"):
        pm.register(Summary(), "chainsym-fuzz-summary")
    yield


@pytest.mark.parametrize("name", sorted(PROPERTIES))
def test_fuzz(name):
    _run(name, DEFAULT_EXAMPLES)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(PROPERTIES))
def test_fuzz_slow(name):
    _run(name, SLOW_EXAMPLES)


# ---- a few fixed inputs the fuzzers found worth keeping ------------------------------------------
@pytest.mark.parametrize("text", [
    "__import__('os').system('touch /tmp/chainsym-fuzz-marker')",
    "().__class__.__base__.__subclasses__()",
    "(lambda: __import__('os'))()",
    "exec('1')", "compile('1', 'f', 'exec')", "getattr(x, 'real')",
    "f'{__import__(\"os\")}'", "[q for q in x]", "x if y else t",
])
def test_hostile_expressions_are_refused_unexecuted(text):
    out = only_spec_errors(parse_expr_safe, text, EXPR_ALLOWED, "p")
    assert isinstance(out, SpecError)
    assert not os.path.exists("/tmp/chainsym-fuzz-marker")


def test_huge_but_valid_parameters_are_accepted_without_warnings():
    """Found by the fuzzer: an inertia of 1.34e154 made the positive-definiteness test
    overflow (a RuntimeWarning on stderr) and refuse a valid mass matrix."""
    text = SPEC_TEXTS["paper-unicycle"]
    for value in ("1.3407807929942597e+154", "1e300", "1e-300"):
        edited = text.replace("parameters: {m: 12.0, I: 6.0}",
                              f"parameters: {{m: 12.0, I: {value}}}")
        assert edited != text
        spec = only_spec_errors(load_spec_text, edited)
        assert not isinstance(spec, SpecError), spec
