"""The stage plan of the hot loop's kernels: the stage functions split where the data flow
allows.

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

The kernels are written out as C by ``cprint.kernel_source``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from . import abi
from .abi import KERNEL_INPUT_NAMES as AGENT_INPUTS


class KernelError(ValueError):
    """A stage function the kernels cannot be made from: an operation with no C form, or a
    kernel that would read a value not yet known at its point in the stage."""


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
    return _assemble(law, v, args, stage_fns["out"], hoist, ex[0], k1d, mid_outs,
                     post_x[0] if dynamic else None, qd)


def _assemble(law: str, v: dict, args: list, out: ca.Function, hoist: ca.Function, z_expr,
              k1d: list, mid_outs: list, post_expr, qd: list) -> StagePlan:
    """The kernels of one law from the split expressions (``plan``), each checked to read
    only what is known at its point of the stage."""
    dynamic = post_expr is not None
    all_in = [v[k] for k in AGENT_INPUTS]

    def vec(x):
        return ca.densify(ca.vertcat(*x)) if x else ca.SX(0, 1)
    fpre = ca.Function(f"k_pre_{law}", all_in, ca.cse([ca.densify(z_expr), vec(k1d)]),
                       list(AGENT_INPUTS), ["z", "k1_out"])
    fmid = ca.Function(f"k_mid_{law}", all_in, ca.cse([ca.densify(o) for o in mid_outs]),
                       list(AGENT_INPUTS), ["zdot", "k2_out"] if dynamic else ["sdot"])
    fpost = (ca.Function(f"k_post_{law}", all_in, [ca.densify(post_expr)], list(AGENT_INPUTS),
                         ["sdot"]) if dynamic else None)
    fconst = ca.Function(f"k_const_{law}", all_in, [vec(qd)], list(AGENT_INPUTS), ["q_out"])
    fout = ca.Function(f"k_out_{law}", all_in, [ca.densify(ca.cse(out.call(args)[0]))],
                       list(AGENT_INPUTS), ["out"])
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
