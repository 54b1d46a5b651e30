"""``chainsym export``: one robot's controller, any law, as a self-contained C folder.

The folder (``--out``) holds the robot's control period in its own terms: q and u measured,
the neighbours' messages in, the robot's inputs out (``<id>_controller.h`` documents every
argument with its units), the CasADi functions it calls (``<id>_core.c``, composed in
functions.py from the emitted stage functions), a Makefile building ``lib<id>.a``, and
test vectors from a chainsym run (vectors.py) that ``make check`` replays. ``<id>`` is the
spec's name made a C identifier (never the cache key). The boilerplate text is in
templates/ (string.Template: no template library is needed for placeholders alone).

The folder is written into a temporary sibling and moved into place; an existing folder is
replaced only when it holds the marker file ``.chainsym-export`` (or is empty).
"""

from __future__ import annotations

import keyword
import os
import re
from pathlib import Path
from string import Template

import numpy as np

from .. import __version__
from ..errors import OutputError

MARKER = ".chainsym-export"
_TEMPLATES = Path(__file__).with_name("templates")
_C_KEYWORDS = set("""auto break case char const continue default do double else enum extern
float for goto if inline int long register restrict return short signed sizeof static struct
switch typedef union unsigned void volatile while _Bool _Complex _Imaginary""".split())
_REFUSE = ("give --out a new folder, or a folder chainsym export wrote; move that one away "
           "yourself if it should be replaced")
_PRAGMA = ("/* chainsym: CasADi's generated code leaves some parameters unused */\n"
           "#if defined(__GNUC__)\n#pragma GCC diagnostic ignored \"-Wunused-parameter\"\n"
           "#endif\n")

__all__ = ["MARKER", "c_name", "check_export_destination", "export"]


def c_name(name: str) -> str:
    """``name`` as a C identifier: runs of other characters become '_', a leading digit or
    a C keyword gets a 'c_' in front (e.g. 'paper-unicycle' -> 'paper_unicycle')."""
    ident = re.sub(r"[^A-Za-z0-9_]+", "_", name).strip("_") or "robot"
    if ident[0].isdigit() or ident in _C_KEYWORDS or keyword.iskeyword(ident):
        ident = "c_" + ident
    return ident


def check_export_destination(out: Path) -> None:
    """Refuse (OutputError) an ``out`` that an export may not replace."""
    out = Path(out)
    try:
        here, target = Path.cwd().resolve(), out.resolve()
    except (OSError, RuntimeError):
        here = target = None
    if target is not None and (target == here or target in here.parents):
        raise OutputError(f"cannot export to {out}: it is the current folder or one of its "
                          "parents", "give --out a folder of its own, e.g. --out export/robot")
    if out.is_symlink():
        raise OutputError(f"cannot export to {out}: it is a symbolic link", _REFUSE)
    if not out.exists():
        return
    if not out.is_dir():
        raise OutputError(f"cannot export to {out}: it is a file, not a folder", _REFUSE)
    names = os.listdir(out)
    if names and MARKER not in names:
        shown = ", ".join(sorted(names)[:3]) + (" ..." if len(names) > 3 else "")
        raise OutputError(f"cannot export to {out}: it exists and is not a chainsym export "
                          f"(it holds {shown})", _REFUSE)


def export(spec, out, law: str | None = None) -> dict:
    """Write the export folder of ``spec`` under ``law`` (default: the spec's) at ``out``;
    returns {"folder", "name", "files", "vectors", "law"}. Raises SpecError (a law the
    spec's form has not), BuildError, OutputError (a destination it may not replace)."""
    from ..codegen.functions import emit
    from ..model.vocabulary import has_dynamics, require_law
    from ..pipeline import build, derive
    from .functions import agent_functions
    from .vectors import as_text, record
    law = require_law(spec.form, spec.controller.law if law is None else law, "--law",
                      has_dynamics(spec.model))
    out = Path(out)
    check_export_destination(out)
    em = emit(derive(spec))
    L = em.layouts[law]
    ident = c_name(spec.name)
    fns = agent_functions(em.functions, em.stage_names[law], L, spec.simulation.dt, ident)
    artifact = build(spec, backend="vm")
    vectors, info = record(spec, law, artifact)
    info["samples"] = len({v["t"] for v in vectors})
    texts = _texts(spec, law, L, ident, fns, info, len(vectors))
    texts["vectors.txt"] = as_text(vectors)
    files = _publish(out, texts, fns, ident)
    return {"folder": out, "name": ident, "files": files, "vectors": len(vectors), "law": law}


# ---- the folder ---------------------------------------------------------------------------
def _publish(out: Path, texts: dict[str, str], fns, ident: str) -> list[str]:
    """Write the folder beside ``out`` and put it in place (fileio.publish_dir: a previous
    export is replaced only whole, anything else at ``out`` never); returns its files."""
    import tempfile

    import casadi as ca

    from ..fileio import publish_dir, temp_folder
    parent = out.parent if str(out.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot export to {out}: {exc.strerror or exc}",
                          "choose a writable --out") from exc
    with temp_folder(out, lambda exc: OutputError(f"cannot export to {out}: "
                                                  f"{exc.strerror or exc}", "choose a "
                                                  "writable --out, or free some space")) as tmp:
        cg = ca.CodeGenerator(f"{ident}_core.c", {"with_header": True})
        for f in (fns.z, fns.zd, fns.core):
            if f is not None:
                cg.add(f)
        # CasADi takes its folder as text: it writes into a folder whose name is plain
        # ASCII (a name that is not UTF-8 would send its files to the current folder)
        with tempfile.TemporaryDirectory(prefix="chainsym-export-") as gen:
            cg.generate(gen + os.sep)
            banner = texts["banner"]
            for name in (f"{ident}_core.c", f"{ident}_core.h"):
                body = (Path(gen) / name).read_text()
                pragma = _PRAGMA if name.endswith(".c") else ""
                (tmp / name).write_text(banner + "\n" + pragma + body)
        for name, text in texts.items():
            if name != "banner":
                (tmp / name).write_text(text)
        (tmp / MARKER).write_text(f"written by chainsym {__version__} export; chainsym "
                                  "export may replace this folder\n")
        files = sorted(p.name for p in tmp.iterdir())
        publish_dir(tmp, out, _replaceable, _refusal)
    return files


def _replaceable(path: Path) -> bool:
    """A folder an export may replace: a real folder, empty or holding the marker."""
    if path.is_symlink() or not path.is_dir():
        return False
    try:
        names = os.listdir(path)
    except OSError:
        return False
    return not names or MARKER in names


def _refusal(path: Path) -> OutputError:
    return OutputError(f"cannot export to {path}: it exists and is not a chainsym export",
                       _REFUSE)


def _fill(name: str, **values) -> str:
    return Template((_TEMPLATES / name).read_text()).substitute(
        {k: str(v) for k, v in values.items()})


def _work(fn) -> dict[str, int]:
    return {"arg": max(1, fn.sz_arg()), "res": max(1, fn.sz_res()),
            "iw": max(1, fn.sz_iw()), "w": max(1, fn.sz_w())}


def _c_list(values) -> str:
    vals = [float(v) for v in np.asarray(values, dtype=float).ravel()]
    return ", ".join(v.hex() if np.isfinite(v) else "0.0" for v in vals) or "0.0"


def _texts(spec, law, L, ident, fns, info, nvec) -> dict[str, str]:
    """Every text file of the folder from the templates."""
    from ..runtime.initial import constants, globals_vector, initial_state
    banner = (f"/* Generated by chainsym {__version__} from spec '{spec.name}' (chainsym "
              f"export --law {law}); docs/math.md of chainsym, sections 4-7. */")
    C = constants(spec, L)
    g = globals_vector(spec, L, np.asarray(info["delta"]))
    S0 = initial_state(spec, L)
    W0 = np.concatenate([S0[:, L.slot("state", "beta")], S0[:, L.slot("state", "a_hat")]], 1)
    vals = _values(spec, law, L, ident, banner, W0.shape[1])
    texts = {"banner": banner}
    texts[f"{ident}_controller.h"] = _fill("controller.h.tmpl", **vals)
    zw, cw = _work(fns.z), _work(fns.core)
    message_dot, dyn_step = _message_dot(ident, fns, L.dynamic)
    rows = lambda A: ",\n".join(f"    {{{_c_list(r)}}}" for r in A)   # noqa: E731
    texts[f"{ident}_controller.c"] = _fill(
        "controller.c.tmpl", **vals, c_table=rows(C), g_table=_c_list(g), w_table=rows(W0),
        message_dot=message_dot, dyn_step=dyn_step,
        **{f"z_{k}": v for k, v in zw.items()}, **{f"c_{k}": v for k, v in cw.items()})
    texts["check.c"] = _fill("check.c.tmpl", **vals)
    texts["Makefile"] = _fill("Makefile.tmpl", **vals,
                              objs=f"{ident}_core.o {ident}_controller.o",
                              headers=f"{ident}_core.h")
    texts["README.md"] = _readme(spec, L.dynamic, ident, vals, info, nvec)
    return texts


def _io_docs(spec, law, L) -> dict[str, str]:
    """The header's words for q, u, the input returned and the limits in force."""
    model, dyn = spec.model, L.dynamic
    q_names = ", ".join(model.state_names)
    if spec.is_form_a:
        q_doc = f"the measured configuration ({q_names}; the spec's units, m and rad)"
        u_doc = (f"the measured velocities ({', '.join(model.velocities)}; m/s, rad/s)"
                 + ("" if dyn else ", unused by the kinematic law (may be NULL)"))
    else:
        q_doc = "the measured chained state x (the spec's units)"
        u_doc = "unused (form B; may be NULL)"
    if dyn:
        input_doc = (f"the torques ({', '.join(model.inputs)}; N m)"
                     + (" after model.input_limits" if L.n_tau_lim else ""))
    elif spec.is_form_a:
        input_doc = (f"the velocities ({', '.join(model.velocities)}; m/s, rad/s) u = T(q) eta"
                     + (" after model.velocity_limits" if L.n_u_lim else ""))
    else:
        input_doc = "the chained inputs (v1, v2) of x' = g1(x) v1 + g2 v2"
    limits = []
    if L.n_tau_lim:
        limits.append("model.input_limits clip the torques")
    if L.n_u_lim:
        limits.append("model.velocity_limits clip the velocities")
    if L.phi:
        limits.append(f"the boundary layer phi = {spec.controller.boundary_layer:g} "
                      "replaces sign(s) by sat(s/phi)")
    limits_word = "; ".join(limits) if limits else "no input or velocity limits, no boundary layer"
    return dict(q_names=q_names, q_doc=q_doc, u_doc=u_doc, input_doc=input_doc,
                limits_word=limits_word)


def _values(spec, law, L, ident, banner, nw) -> dict:
    """The templates' common placeholders."""
    n, dyn = spec.n, L.dynamic
    ahat_doc = f", a_hat ({L.p}, the inertia estimates)" if law == "adaptive" else ""
    c_doc = ", ".join(f"{k}[{s}]" for k, s in L.entries("consts") if s)
    g_doc = ", ".join(f"{k}[{s}]" for k, s in L.entries("globals") if s)
    return dict(banner=banner, I=ident.upper(), ident=ident, law=law, spec=spec.name,
                form=spec.form, n=n, nq=L.nq, nb=n - 2, nw=nw, nc=L.nc, ng=L.ng, m=spec.m,
                dynamic=int(dyn), period=repr(float(spec.simulation.dt)),
                **_io_docs(spec, law, L),
                ahat_word=", a_hat" if law == "adaptive" else "", ahat_doc=ahat_doc,
                c_doc=c_doc, g_doc=g_doc,
                agents=", ".join(spec.agents.names[:8]) + (" ..." if spec.m > 8 else ""),
                ahat0=", a_hat0" if law == "adaptive" else "",
                offset_word=" - c_j (its formation offset)" if L.offsets else "",
                dyn_line=(f"{ident}_message_dot(&p, &s, t, q, u, &heard, zd);   send z' (after "
                          "the neighbours' z)" if dyn else "(the kinematic law sends z only)"))


def _message_dot(ident, fns, dyn: bool) -> tuple[str, str]:
    """The C of message_dot (z' of the dynamic laws; a stub for the kinematic law) and the
    step's lines that use it."""
    I = ident.upper()
    if not dyn:
        return f"""int {ident}_message_dot(const {ident}_params *p, const {ident}_state *s, double t,
                         const double q[{I}_NQ], const double u[2], const {ident}_heard *h,
                         double zd[{I}_N]) {{
    /* the kinematic law sends z only */
    (void)p; (void)s; (void)t; (void)q; (void)u; (void)h; (void)zd;
    return -1;
}}""", ""
    dw = _work(fns.zd)
    message_dot = f"""int {ident}_message_dot(const {ident}_params *p, const {ident}_state *s, double t,
                         const double q[{I}_NQ], const double u[2], const {ident}_heard *h,
                         double zd[{I}_N]) {{
    const casadi_real *arg[{dw['arg']}] = {{0}};
    casadi_real *res[{dw['res']}] = {{0}};
    casadi_int iw[{dw['iw']}];
    casadi_real w[{dw['w']}];
    double z[{I}_N], e[{I}_N];
    if (!h || !u) return -1;
    if ({ident}_message(p, s, t, q, u, z)) return -1;
    neighbour_sum(z, h->count, h->a, h->z, h->b, h->xd, e);
    arg[0] = &t; arg[1] = q; arg[2] = u; arg[3] = s->w; arg[4] = e; arg[5] = p->c; arg[6] = p->g;
    res[0] = zd;
    if ({ident}_zd(arg, res, iw, w, 0)) return -1;
    return all_finite(zd, {I}_N) ? 0 : -1;
}}"""
    dyn_step = (f"    if ({ident}_message_dot(p, s, t, q, u, h, zd)) return -1;\n"
                f"    neighbour_sum(zd, h->count, h->a, h->zd, h->b, h->xd_dot, ed);")
    return message_dot, dyn_step


def _readme(spec, dyn: bool, ident, vals, info, nvec) -> str:
    """The folder's README: the period, the graph (who hears whom), the vectors."""
    from ..runtime.graph import build_csr
    graph = build_csr(spec.graph, spec.m)
    names = spec.agents.names
    grows = []
    for j, name in enumerate(names[:50]):
        r0, r1 = graph.rowptr[j], graph.rowptr[j + 1]
        hears = [f"{names[int(i)]} ({w:g})" for i, w in zip(graph.col[r0:r1], graph.w[r0:r1])]
        grows.append(f"| {name} | {', '.join(hears) or '-'} | {graph.b[j]:g} |")
    return _fill(
        "README.md.tmpl", **vals, version=__version__,
        u_word=" and velocities u" if dyn else "",
        dyn_readme=(f"{ident}_message_dot(&p, &s, t, q, u, &h, zd);   /* send z'; receive "
                    "theirs into h.zd */\n" if dyn else ""),
        zd_file=f", `{ident}_zd`" if dyn else "", nvec=nvec, nagents=spec.m,
        nsamples=info["samples"], t_final=f"{info['t_final']:g}", graph_rows="\n".join(grows),
        delta=", ".join(f"{v:.6g}" for v in info["delta"]))
