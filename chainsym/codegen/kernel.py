"""The hot loop's kernels: the stage functions split where the data flow allows, and written
out as C loops over agents.

The stage functions of ``functions.py`` take (s, e, ed, t, c, g) and recompute everything
from the state at every call: ``mid`` redoes the trigonometry of ``pre``, and terms that
depend on time alone (e^{-c t}, a slip signal sin t) are evaluated once per agent. Here the
expression graphs are cut:

  hoist   h  = the maximal subexpressions in (t, g) only            once per stage
             (casadi.extract_parametric)
  const   q  = costly terms in (c, g) only, and the reciprocals     once per run call
             that turn divisions by them into products
  pre     z, and k1 = the costly values (libm calls)                per agent
             of mid/post that do not depend on e, ed
  mid     s' (kinematic) | z', k2 = the costly values of post       per agent, after
             that do not depend on ed                               exchange 1
  post    s' (dynamic laws)                                         per agent, after exchange 2

so no libm call is evaluated twice per agent and stage (time-only terms once
per stage); the cheap arithmetic around them is redone rather than stored, which measured
faster than caching every e-free subexpression (less memory traffic per agent). The split
changes where a value is computed, not the operations that compute it, with one exception:
a division by a derived constant becomes a product with its reciprocal (one rounding more).

Each kernel is emitted from the CasADi instruction list as a C loop over agents whose body is
straight-line code on locals, with every per-agent array in structure-of-arrays layout
(element k of agent j at [k * m + j]), so that the compiler can inline everything and, with
-ffast-math and a vector libm, vectorise across agents.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

from . import abi
from .abi import KERNEL_INPUT_NAMES as AGENT_INPUTS

# CasADi operation -> C (a, b: operand names)
_UNARY = {
    ca.OP_ASSIGN: "{a}", ca.OP_NEG: "(-{a})", ca.OP_EXP: "exp({a})", ca.OP_LOG: "log({a})",
    ca.OP_SQRT: "sqrt({a})", ca.OP_SQ: "({a}*{a})", ca.OP_TWICE: "(2.*{a})",
    ca.OP_SIN: "sin({a})", ca.OP_COS: "cos({a})", ca.OP_TAN: "tan({a})",
    ca.OP_ASIN: "asin({a})", ca.OP_ACOS: "acos({a})", ca.OP_ATAN: "atan({a})",
    ca.OP_NOT: "(double)(!{a})", ca.OP_FLOOR: "floor({a})", ca.OP_CEIL: "ceil({a})",
    ca.OP_FABS: "fabs({a})", ca.OP_SIGN: "cs_sign({a})", ca.OP_ERF: "erf({a})",
    ca.OP_INV: "(1./{a})", ca.OP_SINH: "sinh({a})", ca.OP_COSH: "cosh({a})",
    ca.OP_TANH: "tanh({a})", ca.OP_ASINH: "asinh({a})", ca.OP_ACOSH: "acosh({a})",
    ca.OP_ATANH: "atanh({a})", ca.OP_LOG1P: "log1p({a})", ca.OP_EXPM1: "expm1({a})",
}
_BINARY = {
    ca.OP_ADD: "({a}+{b})", ca.OP_SUB: "({a}-{b})", ca.OP_MUL: "({a}*{b})",
    ca.OP_DIV: "({a}/{b})", ca.OP_POW: "pow({a},{b})", ca.OP_CONSTPOW: "pow({a},{b})",
    ca.OP_LT: "(double)({a}<{b})", ca.OP_LE: "(double)({a}<={b})",
    ca.OP_EQ: "(double)({a}=={b})", ca.OP_NE: "(double)({a}!={b})",
    ca.OP_AND: "(double)({a}&&{b})", ca.OP_OR: "(double)({a}||{b})",
    ca.OP_FMOD: "fmod({a},{b})", ca.OP_COPYSIGN: "copysign({a},{b})",
    ca.OP_IF_ELSE_ZERO: "({a}?{b}:0.)", ca.OP_FMIN: "cs_fmin({a},{b})",
    ca.OP_FMAX: "cs_fmax({a},{b})", ca.OP_ATAN2: "atan2({a},{b})",
    ca.OP_HYPOT: "hypot({a},{b})",
}



class KernelError(ValueError):
    """An operation the kernel emitter has no C form for."""


def c_literal(v: float) -> str:
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    text = repr(float(v))
    return f"({text})" if v < 0 else text


def c_body(f: ca.Function, inputs: list[str], outputs: list, indent: str = "    "
           ) -> list[str]:
    """Straight-line C for an SX Function. inputs[i] / outputs[i] are format strings with
    {k} for the nonzero index, e.g. "S[{k}*m+j]" or "H[{k}]"; an output may instead be a
    callable (k, value) -> C statement."""
    def store(o: int, nz: int, value: str) -> str:
        target = outputs[o]
        return target(nz, value) if callable(target) else f"{target.format(k=nz)} = {value};"

    if not f.is_a("SXFunction"):
        raise KernelError(f"{f.name()}: only SX functions are emitted as kernels")
    for i in range(f.n_in()):
        if not f.sparsity_in(i).is_dense():
            raise KernelError(f"{f.name()}: input {i} is not dense")
    written = [set() for _ in range(f.n_out())]
    lines: list[str] = []
    loads: dict[tuple[int, int], str] = {}      # (input, nonzero) -> local holding it
    used: set[int] = set()
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        ins, outs = f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_INPUT:
            key = (ins[0], ins[1])
            if key not in loads:
                loads[key] = f"x{ins[0]}_{ins[1]}"
            lines.append(f"w{outs[0]} = {loads[key]};")
            used.add(outs[0])
        elif op == ca.OP_OUTPUT:
            nz = f.sparsity_out(outs[0]).row()[outs[1]] if not f.sparsity_out(outs[0]).is_dense() \
                else outs[1]
            lines.append(store(outs[0], nz, f"w{ins[0]}"))
            written[outs[0]].add(nz)
        elif op == ca.OP_CONST:
            lines.append(f"w{outs[0]} = {c_literal(f.instruction_constant(k))};")
            used.add(outs[0])
        elif op in _UNARY:
            lines.append(f"w{outs[0]} = {_UNARY[op].format(a=f'w{ins[0]}')};")
            used.add(outs[0])
        elif op in _BINARY:
            lines.append(f"w{outs[0]} = {_BINARY[op].format(a=f'w{ins[0]}', b=f'w{ins[1]}')};")
            used.add(outs[0])
        else:
            raise KernelError(f"{f.name()}: CasADi operation {op} has no C form in the kernel "
                              "emitter")
    # structurally zero outputs (sparse patterns) are written explicitly
    for o in range(f.n_out()):
        for nz in range(f.numel_out(o)):
            if nz not in written[o]:
                lines.append(store(o, nz, "0."))
    # every input is read before anything is written: a kernel may update its input state
    # in place (the stage state St is read and rewritten by the stage's last kernel)
    head = [f"const double {v} = {inputs[i].format(k=nz)};" for (i, nz), v in loads.items()]
    decl = [f"double {', '.join(f'w{i}' for i in sorted(used)[p:p + 16])};"
            for p in range(0, len(used), 16)]
    lines = head + lines
    return [indent + ln for ln in decl + lines]


@dataclass(frozen=True)
class StagePlan:
    """The split stage functions of one law (all SX Functions)."""
    law: str
    hoist: ca.Function       # (t, g) -> h
    pre: ca.Function         # AGENT_INPUTS -> (z, k1)
    mid: ca.Function         # AGENT_INPUTS -> s' | (z', k2)
    post: ca.Function | None  # AGENT_INPUTS -> s'
    out: ca.Function         # AGENT_INPUTS -> recorded outputs
    const: ca.Function       # AGENT_INPUTS -> q (derived constants, once per run call)

    @property
    def nh(self) -> int:
        return self.hoist.numel_out(0)

    @property
    def nk1(self) -> int:
        return self.pre.numel_out(1)

    @property
    def nk2(self) -> int:
        return self.mid.numel_out(1) if self.post is not None else 0

    @property
    def nq(self) -> int:
        return self.const.numel_out(0)


def _sym(name: str, syms: list[ca.SX]) -> tuple[ca.SX, list[ca.SX]]:
    """One vector symbol replacing the list of scalar symbols extract_parametric made."""
    v = ca.SX.sym(name, len(syms))
    return v, [v[i] for i in range(len(syms))]


def _subst(exprs: list[ca.SX], old: list[ca.SX], new: list[ca.SX]) -> list[ca.SX]:
    if not old:
        return exprs
    return ca.substitute(exprs, [ca.vertcat(*old)], [ca.vertcat(*new)])


#: operations worth computing once and keeping (libm calls); everything else, divisions
#: included, measured cheaper to recompute than to store and reload per agent
COSTLY = frozenset({
    ca.OP_SIN, ca.OP_COS, ca.OP_TAN, ca.OP_EXP, ca.OP_LOG, ca.OP_POW, ca.OP_CONSTPOW,
    ca.OP_SQRT, ca.OP_ASIN, ca.OP_ACOS, ca.OP_ATAN, ca.OP_ATAN2, ca.OP_SINH, ca.OP_COSH,
    ca.OP_TANH, ca.OP_ASINH, ca.OP_ACOSH, ca.OP_ATANH, ca.OP_ERF, ca.OP_LOG1P, ca.OP_EXPM1,
    ca.OP_HYPOT, ca.OP_FMOD,
})


@dataclass
class _Node:
    value: ca.SX          # in the new symbols
    full: ca.SX           # in the original inputs only
    deps: frozenset       # indices of the inputs it depends on
    at: int               # the instruction that produced it


def _rebuild(exprs: list[ca.SX], inputs: list[ca.SX], replace) -> list[ca.SX]:
    """Rebuild ``exprs`` (functions of ``inputs``) instruction by instruction. For each
    operation, replace(op, node, operands) may return a new value for the node (e.g. a
    symbol standing for it), or None to keep it."""
    f = ca.Function("x", inputs, [ca.densify(ca.vec(x)) for x in exprs],
                    {"allow_free": False})
    work: dict[int, _Node] = {}
    outs = [[ca.SX(0)] * f.numel_out(o) for o in range(f.n_out())]
    for k in range(f.n_instructions()):
        op = f.instruction_id(k)
        ins, res = f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_OUTPUT:
            outs[res[0]][res[1]] = work[ins[0]].value
            continue
        if op == ca.OP_INPUT:
            x = inputs[ins[0]][ins[1]]
            work[res[0]] = _Node(x, x, frozenset((ins[0],)), k)
            continue
        if op == ca.OP_CONST:
            x = ca.SX(f.instruction_constant(k))
            work[res[0]] = _Node(x, x, frozenset(), k)
            continue
        args = [work[i] for i in ins]
        if len(args) == 1:
            v, vf = ca.SX.unary(op, args[0].value), ca.SX.unary(op, args[0].full)
        else:
            v = ca.SX.binary(op, args[0].value, args[1].value)
            vf = ca.SX.binary(op, args[0].full, args[1].full)
        node = _Node(v, vf, frozenset().union(*(a.deps for a in args)), k)
        new = replace(op, node, args)
        if new is not None:
            node.value = new
        work[res[0]] = node
    return [ca.reshape(ca.vertcat(*o), *x.shape) for o, x in zip(outs, exprs)]


class _Symbols:
    def __init__(self, prefix: str):
        self.prefix, self.syms, self.defs = prefix, [], []

    def new(self, definition: ca.SX) -> ca.SX:
        s = ca.SX.sym(f"{self.prefix}{len(self.syms)}")
        self.syms.append(s)
        self.defs.append(definition)
        return s


def extract_costly(exprs: list[ca.SX], inputs: list[ca.SX], late: set[int]
                   ) -> tuple[list[ca.SX], list[ca.SX], list[ca.SX]]:
    """Like casadi.extract_parametric, but only the costly operations (COSTLY) that do not
    depend on the inputs numbered in ``late`` become new symbols: (exprs with the symbols,
    symbols, their definitions in the inputs)."""
    out = _Symbols("c")

    def replace(op, node, args):
        if op in COSTLY and not node.deps & late:
            return out.new(node.full)
        return None
    return _rebuild(exprs, inputs, replace), out.syms, out.defs


def derive_constants(exprs: list[ca.SX], inputs: list[ca.SX], const: set[int]
                     ) -> tuple[list[ca.SX], list[ca.SX], list[ca.SX]]:
    """Per-agent derived constants: every costly operation or division whose operands
    depend only on the inputs numbered in ``const`` (the agent's constants and the globals)
    becomes a symbol q computed once per run, and a division by such a value a / b becomes
    a * q with q = 1 / b (one rounding more: the result may differ from a / b in the last
    bit; no division is left in the stages for b = eps, eps^2, a wheel radius...).
    Returns (exprs in the symbols, symbols, their definitions in the inputs)."""
    out = _Symbols("q")
    costly = COSTLY | {ca.OP_DIV, ca.OP_INV}
    recip: dict[int, ca.SX] = {}          # instruction of b -> symbol of 1 / b

    def replace(op, node, args):
        if node.deps and node.deps <= const and op in costly:
            return out.new(node.full)
        if op == ca.OP_DIV and args[1].deps and args[1].deps <= const:
            b = args[1]
            if b.at not in recip:
                recip[b.at] = out.new(1 / b.full)
            return args[0].value * recip[b.at]
        return None
    return _rebuild(exprs, inputs, replace), out.syms, out.defs


def plan(stage_fns: dict[str, ca.Function], law: str) -> StagePlan:
    """Split the stage functions {pre, mid, [post], out} of one law (all taking
    (s, e, ed, t, c, g))."""
    pre = stage_fns["pre"]
    v = dict(zip(abi.STAGE_INPUTS, pre.sx_in()))       # name -> SX input
    args = [v[k] for k in abi.STAGE_INPUTS]
    t, g = v["t"], v["g"]

    def inputs(*names: str) -> list[ca.SX]:
        return [v[k] for k in names]

    def where(names: tuple[str, ...], *which: str) -> set[int]:
        return {names.index(k) for k in which}

    dynamic = "post" in stage_fns
    names = ["pre", "mid"] + (["post"] if dynamic else [])
    # one graph for all stages: the same sin(theta) built by separate translations merges
    exprs = ca.cse([stage_fns[k].call(args)[0] for k in names])
    # 1. time-only terms
    ex, hs, hd = ca.extract_parametric(exprs, [t, g])
    v["h"], hv = _sym("h", hs)
    ex = _subst(ex, hs, hv)
    hoist = ca.Function("hoist", [t, g], [ca.densify(ca.vertcat(*hd)) if hd else ca.SX(0, 1)],
                        ["t", "g"], ["h"])
    # 1b. per-agent derived constants (once per run): costly terms in c and g only, and the
    #     reciprocals that turn divisions by them into products
    cin = (*abi.STAGE_INPUTS, "h")
    ex, qs, qd = derive_constants(ex, inputs(*cin), where(cin, "c", "g"))
    v["q"], qv = _sym("q", qs)
    ex = _subst(ex, qs, qv)
    # 2. the costly values mid and post need that do not depend on e or ed: computed by
    #    pre (k1). Caching only these (not every e-free subexpression) measured 1.1-1.9x
    #    faster: the arithmetic is cheaper to redo than to store and reload per agent.
    kin1 = (*cin, "q")
    rest, k1s, k1d = extract_costly(ex[1:], inputs(*kin1), where(kin1, "e", "ed"))
    v["k1"], k1v = _sym("k1", k1s)
    rest = _subst(rest, k1s, k1v)
    v["k2"] = ca.SX.sym("k2", 0)
    if dynamic:
        # 3. the costly values post needs that do not depend on ed: computed by mid (k2)
        kin2 = (*kin1, "k1")
        post_x, k2s, k2d = extract_costly([rest[1]], inputs(*kin2), where(kin2, "ed"))
        v["k2"], k2v = _sym("k2", k2s)
        post_x = _subst(post_x, k2s, k2v)
        mid_outs = [rest[0], ca.vertcat(*k2d) if k2d else ca.SX(0, 1)]
    else:
        mid_outs = [rest[0]]
    all_in = inputs(*AGENT_INPUTS)
    vec = lambda x: ca.densify(ca.vertcat(*x)) if x else ca.SX(0, 1)
    fpre = ca.Function(f"k_pre_{law}", all_in, ca.cse([ca.densify(ex[0]), vec(k1d)]),
                       list(AGENT_INPUTS), ["z", "k1_out"])
    fmid = ca.Function(f"k_mid_{law}", all_in, ca.cse([ca.densify(o) for o in mid_outs]),
                       list(AGENT_INPUTS), ["zdot", "k2_out"] if dynamic else ["sdot"])
    fpost = (ca.Function(f"k_post_{law}", all_in, [ca.densify(post_x[0])], list(AGENT_INPUTS),
                         ["sdot"]) if dynamic else None)
    fconst = ca.Function(f"k_const_{law}", all_in, [vec(qd)], list(AGENT_INPUTS), ["q_out"])
    out = stage_fns["out"]
    fout = ca.Function(f"k_out_{law}", all_in, [ca.densify(ca.cse(out.call(args)[0]))],
                       list(AGENT_INPUTS), ["out"])
    # every kernel reads only what it is given at its point in the stage
    _check_free(fconst, {"s", "e", "ed", "t", "h", "k1", "k2", "q"})
    _check_free(fpre, {"e", "ed", "k1", "k2"})
    _check_free(fmid, {"ed", "k2"})
    if fpost is not None:
        _check_free(fpost, set())
    return StagePlan(law, hoist, fpre, fmid, fpost, fout, fconst)


def _check_free(f: ca.Function, forbidden: set[str]) -> None:
    for i, name in enumerate(AGENT_INPUTS):
        if name in forbidden and f.numel_in(i) and ca.depends_on(
                ca.vertcat(*[ca.vec(o) for o in f.call(f.sx_in())]), f.sx_in(i)):
            raise KernelError(f"{f.name()} depends on {name}, which is not yet known there")


# ---- C ------------------------------------------------------------------------------

_LOOP_ARGS = abi.kernel_params()


def _loop(name: str, f: ca.Function) -> list[str]:
    """static void name(<loop args>, double *restrict O0, ...): the agent loop, one output
    array per output of f."""
    oargs = ", ".join(f"double *restrict O{i}" for i in range(f.n_out()))
    body = c_body(f, abi.kernel_accessors(), [f"O{i}[{{k}}*m+j]" for i in range(f.n_out())],
                  indent="    ")
    return ([f"static void {name}({_LOOP_ARGS}, {oargs}) {{", "  CS_SIMD",
             "  for (cs_int j = j0; j < j1; ++j) {"] + body + ["  }", "}", ""])


# the RK4 combination folded into the last kernel of a stage, per stage kind; k' = kx.
# The operations are those of S + h/6 (K1 + 2 K2 + 2 K3 + K4), S + h/2 K1, ... in that order.
_RK = {
    "first": "Acc[{k}*m+j] = {v}; St[{k}*m+j] = S0[{k}*m+j] + a * {v};",
    "middle": "Acc[{k}*m+j] = Acc[{k}*m+j] + 2.0 * {v}; St[{k}*m+j] = S0[{k}*m+j] + a * {v};",
    "last": "{{ const double v_ = S0[{k}*m+j] + h6 * (Acc[{k}*m+j] + {v}); S0[{k}*m+j] = v_; "
            "bad_ |= cs_nonfinite(v_); }}",
}


def _rk_loop(name: str, f: ca.Function, kind: str) -> list[str]:
    """The stage's last kernel with the RK4 update of agents j0..j1-1 folded in:
    static int name(<loop args>, S0, Acc, St, a, h6) returns nonzero on a non-finite state."""
    rk = _RK[kind]
    out = c_body(f, abi.kernel_accessors(), [lambda k, v: rk.format(k=k, v=v)], indent="    ")
    # St may be the stage state S itself (updated in place): neither is restrict here
    args = _LOOP_ARGS.replace("const double *restrict S,", "const double *S,")
    return ([f"static int {name}({args}, double *restrict S0, double *restrict Acc, "
             "double *St, double a, double h6) {", "  int bad_ = 0;",
             "  CS_SIMD_CLAUSE(reduction(|:bad_))" if kind == "last" else "  CS_SIMD",
             "  for (cs_int j = j0; j < j1; ++j) {"] + out
            + ["  }", "  (void)a; (void)h6; (void)S0; (void)Acc; (void)St;", "  return bad_;",
               "}", ""])


def kernel_source(p: StagePlan, leader: ca.Function, dims: dict[str, int], symbol: str,
                  header: str) -> str:
    """The C translation unit of one law: constants, the kernels, then the driver template
    (driver.c, included by the caller's build) is compiled against them."""
    lines = [header.rstrip(), f"/* law: {p.law} */", "#include \"kernel_common.h\"", ""]
    for k, v in dims.items():
        lines.append(f"#define CS_{k.upper()} {int(v)}")
    lines += [f"#define CS_NH {p.nh}", f"#define CS_NK1 {p.nk1}", f"#define CS_NK2 {p.nk2}",
              f"#define CS_NQ {p.nq}",
              f"#define CS_DYNAMIC {1 if p.post is not None else 0}",
              f"#define CS_RUN {symbol}_run", f"#define CS_WORK {symbol}_work_size",
              f"#define CS_INFO {symbol}_info", ""]
    lines += [abi.c_interface()]
    # leader and hoisted terms: one scalar function per stage
    g_in = ["SD[{k}]", "t", "G[{k}]"]
    lines += ["static void cs_glob(const double *restrict SD, double t, const double *restrict G,"
              " double *restrict KD, double *restrict XD, double *restrict XDD,"
              " double *restrict H) {"]
    lines += c_body(leader, g_in, ["KD[{k}]", "XD[{k}]", "XDD[{k}]"], indent="  ")
    lines += ["  {"]
    lines += c_body(p.hoist, ["t", "G[{k}]"], ["H[{k}]"], indent="    ")
    lines += ["  }", "}", ""]
    lines += _loop("cs_const", p.const)
    lines += _loop("cs_pre", p.pre)
    last = p.post if p.post is not None else p.mid
    if p.post is not None:
        lines += _loop("cs_mid", p.mid)
    for kind in ("first", "middle", "last"):
        lines += _rk_loop(f"cs_final_{kind}", last, kind)
    lines += _loop("cs_out", p.out)
    lines += ["#include \"driver.c\"", ""]
    return "\n".join(lines)
