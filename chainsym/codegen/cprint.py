"""The C printer of the hot loop's kernels: a CasADi SX Function as straight-line C, the
agent loops of a stage plan (``kernel.plan``), and the translation unit of one law.

Each kernel is emitted from the CasADi instruction list as a C loop over agents whose body is
straight-line code on locals, with every per-agent array in structure-of-arrays layout
(element k of agent j at [k * m + j]), so that the compiler can inline everything and, with
-ffast-math and a vector libm, vectorise across agents. The RK4 combination of a stage is
folded into the stage's last kernel.
"""

from __future__ import annotations

import math

import casadi as ca

from . import abi
from .kernel import KernelError, StagePlan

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
                  header: str, domain=()) -> str:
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
    lines += abi.c_domain(domain)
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
