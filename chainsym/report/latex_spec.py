"""The spec's own sections of ``chainsym latex``: the three laws written with the spec's
quantities, the parameter values, the agents and the graph (and the network when the spec
has one); the document around them is latex.py's."""

from __future__ import annotations

import sympy as sp

from .latex import PAPER_TITLE, _latex, _tabular, escape_text, prose


# ---- the spec's own sections: the laws with its quantities, values, agents, graph ------------
def _num(v: float) -> str:
    return f"{float(v):g}"


def _vec(vals) -> str:
    vals = list(vals)
    return _num(vals[0]) if len(vals) == 1 else "(" + ", ".join(_num(v) for v in vals) + ")"


def _math_list(exprs) -> str:
    return ", ".join("$" + _latex(e) + "$" for e in exprs)


def _origin_text(ct) -> str:
    """How the chained transform came about, for the report's sentence on it."""
    if ct is None or ct.origin == "given":
        return ""
    if ct.found is None:
        return ", given in the spec, with $v = (\\dot x_1, \\dot x_2)$ derived along the kinematics"
    f = ct.found
    return (", found by chainsym from the kinematics (Murray--Sastry construction, "
            "docs/math.md): generator $" + escape_text(f.generator).replace(" ", "\\,") + "$, $h_1 = "
            + _latex(f.h1) + "$, $h_2 = " + _latex(f.h2) + "$, growth vector $("
            + ", ".join(str(g) for g in f.growth) + ")$, and $v = (\\dot x_1, \\dot x_2) = ("
            + ", ".join(_latex(e) for e in f.input) + ")$")


def spec_sections(spec, d, delta=None) -> tuple[str, list[tuple[str, str]]]:
    """(preface, sections) of the report of ``spec`` and its derivation ``d``: the paper
    named by its title, the three laws written with this spec's quantities, the parameter
    values, the agents and the graph. ``delta``: the bounds on |x_d'| when known (else
    the spec's value or 'auto')."""
    laws = (f"The spec's default law is \\texttt{{{escape_text(spec.controller.law)}}}.\n\n"
            + _laws(spec, d, delta))
    return _preface(spec), [("The control laws", laws),
                            ("Parameter values", _values(spec, delta)),
                            ("Agents", _agents(spec)), ("Communication graph", _graph(spec))]


def _preface(spec) -> str:
    """The opening paragraph: which spec, which paper, and that the errata are used."""
    preface = ("This document is chainsym's derivation for the spec \\texttt{"
               + escape_text(spec.name) + "}. It implements the controllers of the report "
               "``" + escape_text(PAPER_TITLE) + "'' (called ``the report'' below; equation "
               "numbers such as (13) or (44) are the report's). Where the report's printed "
               "equations are wrong, chainsym uses the corrected forms listed in the last "
               "section.")
    if spec.description:
        preface += "\n\n\\textit{Spec description:} " + prose(spec.description.strip())
    return preface


def _kinematic_law(spec, d, delta) -> str:
    """The kinematic law (13) with this spec's gains, gamma and delta."""
    ctl, n = spec.controller, spec.n
    gamma = ctl.gamma if ctl.gamma is not None else None
    if gamma is not None:
        gam_tex = r"\gamma = (" + ", ".join(_latex(g) for g in gamma) + ")"
    else:
        gam_tex = (r"\gamma = \left|\mathrm{blockdiag}(1, e^{-f_1 N})\right| \gamma_{\mathrm{raw}},"
                   r"\quad \gamma_{\mathrm{raw}} = ("
                   + ", ".join(_latex(g) for g in d.gamma_raw) + ")")
    if delta is not None:
        delta_tex = r"\delta = " + _vec(delta)
    elif ctl.delta is not None:
        delta_tex = r"\delta = " + _vec(ctl.delta)
    else:
        delta_tex = (r"\delta_k \ge \sup_t |\dot x_{d,k}(t)| \text{ (``auto'': chainsym "
                     r"bounds it from a pass over the leader's path)}")
    kin = (
        "Each agent $j$ forms the neighbour sum from the transformed states $z_i = x_i "
        "\\cdot f(\\beta_i)^{-1}$ it hears ($a_{ji}$ the graph's weights, $b_j$ the leader's):\n"
        "\\begin{align*}\n"
        r"e_j &= \sum_i a_{ji}\,(z_j - z_i) + b_j\,(z_j - x_d),\\" "\n"
        r"\Delta_{jk} &= \frac{(\gamma_k + \delta_k)\, e_{jk}}{\sqrt{e_{jk}^2 + e^{-c t} + "
        r"\mu^2}},\qquad c = " + _num(ctl.decay) + r",\ \mu^2 = " + _num(ctl.floor)
        + r",\ k = 1, \dots, "
        + str(n) + r",\\" "\n"
        r"\begin{pmatrix} \eta_j \\ -\dot\beta_j \end{pmatrix} &= -\chi_j^{-1}\,(e_j + "
        r"\Delta_j), \qquad \chi = M_z G \text{ (section ``Derived quantities'')},"
        "\n\\end{align*}\n"
        "with $\\varepsilon = " + _vec(spec.agents[0].eps if spec.agents else ()) + "$, $"
        + gam_tex + "$ and $" + delta_tex + "$. "
        "This is the report's law (13) with $+\\Delta$ (see the errata).\n")
    return kin


def _laws(spec, d, delta) -> str:
    """The three laws (form A) or the kinematic one (form B), with this spec's values."""
    model, ctl = spec.model, spec.controller
    kin = _kinematic_law(spec, d, delta)
    if spec.is_form_a:
        ct = d.chained
        state = ct.state_map if ct is not None else model.chained_state
        kin += ("The kinematic law commands the velocities $u = T(q)\\,\\eta$; the chained "
                "coordinates are $x = (" + ", ".join(_latex(e) for e in state) + ")$"
                + _origin_text(ct) + ".\n")
        common = (r"\tilde v_j = v_j - \eta_j, \qquad \Lambda_j = \chi_j[:, 1{:}2]^\top e_j,"
                  r"\qquad \rho = " + _latex(model.disturbance_bound))
        ada = ("\\begin{align*}\n" + common + r",\\" "\n"
               r"\tau_j &= \tilde B^{-1}\big(-K \tilde v_j + Y \hat a_j - \rho\,"
               r"\mathrm{sign}(\tilde v_j) - \Lambda_j\big),\\" "\n"
               r"\dot{\hat a}_j &= -\Gamma\, Y^\top \tilde v_j," "\n\\end{align*}\n"
               "with $K = " + _vec(ctl.K) + "$, $\\Gamma = " + _vec(ctl.Gamma)
               + "$, $a = (" + ", ".join(model.inertia_parameters) + ")$ "
               "and $\\hat a_j(0)$ per agent in the agents' table; $\\tilde B$ and $Y$ are "
               "derived below.\n")
        ada = ada.replace("\\begin{align*}\n" + common, "\\begin{align*}\n&" + common)
        rob = ("\\begin{align*}\n"
               r"\tau_j &= \tilde B^{-1}\big(-K \tilde v_j + Y \bar a_j - \gamma_a\, Y\,"
               r"\mathrm{sign}(Y^\top \tilde v_j) - \rho\,\mathrm{sign}(\tilde v_j) - "
               r"\Lambda_j\big)" "\n\\end{align*}\n"
               "with $\\gamma_a = " + _num(ctl.gamma_a) + "$, $K = " + _vec(ctl.K)
               + "$ and the nominal $\\bar a_j$ in the agents' table.\n")
        laws = (f"\\subsection*{{Kinematic law}}\n{kin}\\subsection*{{Adaptive law}}\n{ada}"
                f"\\subsection*{{Robust law}}\n{rob}")
    else:
        laws = ("\\subsection*{Kinematic law}\n" + kin + "A form-B spec is already in chained "
                "form, $\\dot x = g_1(x) v_1 + g_2 v_2 + \\phi$ with $v = \\eta$; the dynamic "
                "(adaptive and robust) laws need a form-A model and do not apply.\n")
    return laws


def _values(spec, delta) -> str:
    """The table of parameter values: model, controller, leader and run."""
    model, ctl = spec.model, spec.controller
    rows = []
    for name, val in getattr(model, "parameters", ()):
        rows.append([f"model parameter ${_latex(sp.Symbol(name))}$", _num(val)])
    eps = sorted({_vec(e) for e in spec.agents.distinct("eps")})
    rows += [["$\\varepsilon$", ", ".join(eps)],
             ["$\\gamma$", "auto (derived)" if ctl.gamma is None else _math_list(ctl.gamma)],
             ["$\\delta$", _vec(delta) if delta is not None else
              (_vec(ctl.delta) if ctl.delta is not None else "auto")],
             ["smoothing decay $c$", _num(ctl.decay)], ["smoothing floor $\\mu^2$",
                                                         _num(ctl.floor)]]
    if spec.is_form_a:
        rows += [["$K$", _vec(ctl.K)], ["$\\Gamma$", _vec(ctl.Gamma)],
                 ["$\\gamma_a$", _num(ctl.gamma_a)]]
    sim = spec.simulation
    rows += [["leader velocities", _math_list(spec.leader.velocities)],
             ["leader initial state", _vec(spec.leader.init)],
             ["$t_{\\mathrm{final}}$, $\\Delta t$, record every",
              f"{_num(sim.t_final)} s, {_num(sim.dt)} s, {sim.record_every} steps"]]
    values = _tabular("|l|p{11cm}|", ["\\textbf{quantity}", "\\textbf{value}"], rows)
    return values


def _agents(spec) -> str:
    """The table of agents: initial states, beta0, eps, parameters and estimates."""
    model = spec.model
    init_name = "$q_0$ (" + ", ".join(escape_text(c) for c in model.configuration) + ")" \
        if spec.is_form_a else "$x_0$"
    header = ["\\textbf{agent}", init_name, "$\\beta_0$", "$\\varepsilon$"]
    par_names = list(getattr(model, "parameter_names", ()))
    if spec.is_form_a:
        header += ["parameters (" + ", ".join(f"${_latex(sp.Symbol(p))}$" for p in par_names)
                   + ")", "$\\hat a(0)$", "$\\bar a$"]
    arows = []
    shown = spec.agents[:60]
    for a in shown:
        r = [escape_text(a.name), _vec(a.init), _vec(a.beta0), _vec(a.eps)]
        if spec.is_form_a:
            r += [_vec(a.parameters), _vec(a.a_hat0) if a.a_hat0 else "--",
                  _vec(a.a_bar) if a.a_bar else "--"]
        arows.append(r)
    agents = _tabular("|" + "l|" * len(header), header, arows)
    if spec.m > len(shown):
        agents += f"\\dots{{}} and {spec.m - len(shown)} more agents.\n"
    return agents


def _graph(spec) -> str:
    """The communication graph: its links and the leader's weights."""
    names = spec.agents.names
    grows = [[escape_text(names[i]), escape_text(names[j]), _num(w)]
             for i, j, w in spec.graph.edges[:120]]
    graph = (("Undirected" if not spec.graph.directed else "Directed") + " graph, "
             f"{len(spec.graph.edges)} links; an undirected link carries $a_{{ji}} = a_{{ij}}$ "
             "in both directions, a directed link from $i$ to $j$ means $j$ hears $i$.\n\n"
             + _tabular("|l|l|l|", ["\\textbf{from} $i$", "\\textbf{to} $j$",
                                    "$a_{ji}$"], grows)
             + "Leader weights: " + ", ".join(f"$b_{{{escape_text(names[j])}}} = {_num(w)}$"
                                              for j, w in spec.graph.leader) + "; every other "
             "agent has $b_j = 0$.\n")
    return graph
