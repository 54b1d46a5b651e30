"""The one description of the compiled team simulator's interface.

The generated kernel file of each law and the Python engine that calls it must agree on the
problem struct, the order of the kernels' arguments, the run/work/info entry points and the
sizes the info function reports. Everything below is written once, here; the C side
(``c_interface``) and the ctypes side (``ctypes_problem``, ``run_argtypes``) are both
generated from it, so that changing an argument is a change in one place.

Per-agent arrays are structures of arrays: element k of agent j at ``[k * m + j]``.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .layout import Layout

#: the inputs of every per-agent stage function, in order (codegen/functions.py):
#: agent state, first and second neighbour sums, time, agent constants, globals
STAGE_INPUTS = ("s", "e", "ed", "t", "c", "g")


def stage_args(**named):
    """The stage functions' arguments in their order, from keywords (s=, e=, ed=, t=, c=, g=)."""
    if set(named) != set(STAGE_INPUTS):
        raise TypeError(f"stage functions take {STAGE_INPUTS}, got {sorted(named)}")
    return [named[k] for k in STAGE_INPUTS]


@dataclass(frozen=True)
class KernelInput:
    name: str          # the CasADi input name
    array: str         # the C parameter name
    kind: str          # "agent" (SoA, [k*m+j]), "global" ([k]) or "scalar"

    @property
    def access(self) -> str:
        """How element {k} of agent j is read in a kernel body."""
        return {"agent": f"{self.array}[{{k}}*m+j]", "global": f"{self.array}[{{k}}]",
                "scalar": self.array}[self.kind]

    @property
    def param(self) -> str:
        if self.kind == "scalar":
            return f"double {self.array}"
        return f"const double *restrict {self.array}"


#: what every kernel takes after (j0, j1, m), in this order: the stage inputs, then the
#: time-only terms h, the caches k1 (from pre) and k2 (from mid), the derived constants q
KERNEL_INPUTS: tuple[KernelInput, ...] = (
    KernelInput("s", "S", "agent"),
    KernelInput("e", "E", "agent"),
    KernelInput("ed", "ED", "agent"),
    KernelInput("t", "t", "scalar"),
    KernelInput("c", "C", "agent"),
    KernelInput("g", "G", "global"),
    KernelInput("h", "H", "global"),
    KernelInput("k1", "K1", "agent"),
    KernelInput("k2", "K2", "agent"),
    KernelInput("q", "Q", "agent"),
)
assert tuple(k.name for k in KERNEL_INPUTS[:len(STAGE_INPUTS)]) == STAGE_INPUTS

KERNEL_INPUT_NAMES = tuple(k.name for k in KERNEL_INPUTS)

#: the problem struct: (field, C type, ctypes type)
_INT, _DP = ctypes.c_longlong, ctypes.POINTER(ctypes.c_double)
_IP = ctypes.POINTER(_INT)

#: the network exchange (docs/math.md, section 13); the problem's ``net`` is NULL for the
#: ideal exchange. nv = n values per message (2n for the dynamic laws: z and z').
NET: tuple[tuple[str, str, object], ...] = (
    ("delay", "cs_int", _INT),               # D: senders' values D steps old
    ("loss", "double", ctypes.c_double),     # probability a message is lost
    ("noise", "double", ctypes.c_double),    # standard deviation of the received values
    ("seed", "unsigned long long", ctypes.c_ulonglong),
    ("reset_step", "cs_int", _INT),          # the graph in force holds from this step: the
                                             # first exchange of its links is delivered
    ("hist", "double *", _DP),               # D > 0: (D+1) x 4 x nv x m ring of agents' values
    ("lhist", "double *", _DP),              # D > 0: (D+1) x 4 x 2n ring of the leader's
    ("held", "double *", _DP),               # links x nv: the values each link last delivered
    ("lheld", "double *", _DP),              # m x nv: the leader's, per receiver
    ("dlv", "unsigned char *", ctypes.POINTER(ctypes.c_ubyte)),  # the stage's deliveries
    ("lost", "cs_int", _INT),                # messages lost, accumulated by run
)
_NetStruct = type("cs_net", (ctypes.Structure,), {"_fields_": [(n, t) for n, _, t in NET]})

PROBLEM: tuple[tuple[str, str, object], ...] = (
    ("m", "cs_int", _INT),                   # agents
    ("dt", "double", ctypes.c_double),       # step
    ("rowptr", "const cs_int *", _IP),       # CSR graph, rows = receivers (m + 1)
    ("col", "const cs_int *", _IP),          # neighbours i of receiver j
    ("w", "const double *", _DP),            # a_ji
    ("b", "const double *", _DP),            # pinning weights b_j (m)
    ("c", "const double *", _DP),            # per-agent constants, nc x m (SoA)
    ("g", "const double *", _DP),            # globals, ng
    ("threads", "int", ctypes.c_int),        # OpenMP threads over agents
    ("net", "cs_net *", ctypes.POINTER(_NetStruct)),   # NULL: the ideal exchange
)

#: the run entry point after the problem: (name, C type, ctypes type)
RUN_ARGS: tuple[tuple[str, str, object], ...] = (
    ("step0", "cs_int", _INT),               # step index of the first step (t = step dt)
    ("nsteps", "cs_int", _INT),
    ("S", "double *", _DP),                  # agent states, m x ns, updated in place
    ("sd", "double *", _DP),                 # leader state, nd, updated in place
    ("work", "double *", _DP),               # work_size(P) doubles
    ("out", "double *", _DP),                # recorded outputs at the final time, m x nout
    ("xd_out", "double *", _DP),             # x_d and x_d' at the final time (2n)
    ("xd_dot_max", "double *", _DP),         # max |x_d'| over the grid times, accumulated
    ("bad_step", "cs_int *", _IP),           # where a non-finite state appeared
    ("bad_agent", "cs_int *", _IP),
)

#: run's status codes (OUTSIDE: an agent's state left model.domain)
STATUS = {"OK": 0, "NONFINITE": 1, "OUTSIDE": 2}


def domain_checks(model, layout: "Layout") -> tuple[tuple[int, float, float, str], ...]:
    """model.domain as (state index, lo, hi, variable name) in ``layout``'s agent state:
    the bounds the RK4 loop tests after every step (the configuration q in form A, the
    chained x in form B; both sit in the state's "q" slot). Empty without a domain."""
    q0 = layout.slot("state", "q").start
    return tuple((q0 + k, float(lo), float(hi), v) for k, lo, hi, v in model.domain_indices)


def c_domain(checks) -> list[str]:
    """The kernel file's domain table (nothing without a domain: the driver then compiles
    exactly as before)."""
    if not checks:
        return []
    k = ", ".join(str(c[0]) for c in checks)
    lo = ", ".join(f"{c[1]!r}" for c in checks)
    hi = ", ".join(f"{c[2]!r}" for c in checks)
    return [f"#define CS_NDOM {len(checks)}",
            f"static const cs_int cs_dom_k[CS_NDOM] = {{{k}}};",
            f"static const double cs_dom_lo[CS_NDOM] = {{{lo}}};",
            f"static const double cs_dom_hi[CS_NDOM] = {{{hi}}};", ""]

#: the sizes the info entry point reports, in order: layout sizes, then the kernel plan's
INFO = ("ns", "n", "nc", "ng", "nd", "nout", "nh", "nk1", "nk2", "dynamic", "nq")


def _decl(ctype: str, name: str) -> str:
    return f"{ctype}{'' if ctype.endswith('*') else ' '}{name}"


def kernel_params() -> str:
    """The C parameters every agent kernel takes before its outputs."""
    return ", ".join(["cs_int j0", "cs_int j1", "cs_int m"] + [k.param for k in KERNEL_INPUTS])


def kernel_accessors() -> list[str]:
    return [k.access for k in KERNEL_INPUTS]


def c_interface() -> str:
    """C declarations shared by a generated kernel file and the driver it includes: the
    problem struct, the status codes, the kernel-argument struct ``cs_in`` (so the driver
    names the arguments it passes instead of relying on their order) and the prototypes
    of the three entry points."""
    lines = ["/* the team simulator's interface (chainsym/codegen/abi.py) */", "typedef struct {"]
    lines += [f"  {_decl(ctype, name)};" for name, ctype, _ in NET]
    lines += ["} cs_net;", "", "typedef struct {"]
    lines += [f"  {_decl(ctype, name)};" for name, ctype, _ in PROBLEM]
    lines += ["} cs_problem;", ""]
    lines += [f"#define CS_{k} {v}" for k, v in STATUS.items()]
    lines += ["", "/* the kernels' inputs by name; a field left out is NULL (or 0 for t) */",
              "typedef struct {"]
    for k in KERNEL_INPUTS:
        lines.append(f"  double {k.array};" if k.kind == "scalar"
                     else f"  const double *{k.array};")
    lines += ["} cs_in;", "#define CS_IN(...) ((cs_in){__VA_ARGS__})",
              "/* a kernel call with its inputs from a cs_in, in the kernels' order */",
              "#define CS_KERNEL_ARGS(a) " + ", ".join(f"(a).{k.array}" for k in KERNEL_INPUTS),
              ""]
    run = ", ".join(["const cs_problem *P"] + [_decl(ctype, name) for name, ctype, _ in RUN_ARGS])
    lines += [f"int CS_RUN({run});", "cs_int CS_WORK(const cs_problem *P);",
              "void CS_INFO(cs_int *dims);", ""]
    body = " ".join(f"dims[{i}] = CS_{name.upper()};" for i, name in enumerate(INFO))
    lines += ["/* the sizes of this law's arrays, in the order of abi.INFO */",
              f"void CS_INFO(cs_int *dims) {{ {body} }}", ""]
    return "\n".join(lines)


def ctypes_net() -> type:
    """The network struct as a ctypes Structure."""
    return _NetStruct


def ctypes_problem() -> type:
    """The problem struct as a ctypes Structure."""
    return type("cs_problem", (ctypes.Structure,),
                {"_fields_": [(name, ct) for name, _, ct in PROBLEM]})


def run_argtypes(problem: type) -> list:
    return [ctypes.POINTER(problem)] + [ct for _, _, ct in RUN_ARGS]


def info_problem(handle: ctypes.CDLL, law: str, layout: Layout, kernel) -> str | None:
    """Call a loaded library's info entry point for ``law`` and compare every size with the
    manifest's layout (a codegen.layout.Layout) and kernel record (an
    artifacts.manifest.KernelInfo); None when they all match, else what differs."""
    L = layout
    sizes = {**L.as_dict(), **kernel.sizes(), "nd": L.nd, "dynamic": int(L.dynamic)}
    want = [int(sizes[k]) for k in INFO]
    info = getattr(handle, kernel.info)
    info.restype = None
    info.argtypes = [_IP]
    dims = (_INT * len(INFO))()
    info(dims)
    if list(dims) != want:
        got = {k: v for k, v, w in zip(INFO, dims, want) if v != w}
        return (f"the {law} kernels report sizes {got}, the manifest says "
                f"{ {k: w for k, v, w in zip(INFO, dims, want) if v != w} }")
    return None
