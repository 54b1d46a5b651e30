"""The text files of ``chainsym export`` (export.py writes them): the documented controller
header and its C wrapper, the example main that replays the test vectors, the Makefile and
the folder's README."""

from __future__ import annotations

from .. import __version__

#: recorded samples per agent in the test vectors
SAMPLES = 4


def _controller_h(ident, spec, law_fn, z_fn, doc, banner) -> str:
    I = ident.upper()
    lines = [banner, f"#ifndef {I}_CONTROLLER_H", f"#define {I}_CONTROLLER_H", "",
             f"/* The kinematic law of spec '{spec.name}' for one robot (form {spec.form}, "
             f"n = {spec.n}).",
             f" * {ident}_eval(in, out) evaluates {ident}_law (the CasADi function in",
             f" * {ident}_law.c) on named arrays; {ident}_z(x, beta, eps, z) gives the z to send",
             " * to the neighbours before e is known. Both return 0 on success. */", "",
             f"#define {I}_N {spec.n}", ""]
    for part, title in (("in", "input"), ("out", "output")):
        lines.append(f"typedef struct {{")
        for k, (name, size, meaning) in enumerate(doc[part]):
            lines.append(f"    /* {title} {k}: {name}[{size}]: {meaning} */")
            lines.append(f"    double {name}[{size}];")
        lines.append(f"}} {ident}_{part}put;")
        lines.append("")
    lines += [f"int {ident}_eval(const {ident}_input *in, {ident}_output *out);",
              f"int {ident}_transformed(const double x[{spec.n}], const double "
              f"beta[{spec.n - 2}], const double eps[{spec.n - 2}], double z[{spec.n}]);", "",
              "#endif", ""]
    return "\n".join(lines)


def _controller_c(ident, spec, law_fn, z_fn, banner) -> str:
    ins = [law_fn.name_in(i) for i in range(law_fn.n_in())]
    outs = [law_fn.name_out(i) for i in range(law_fn.n_out())]

    def work(fn):
        return (max(1, fn.sz_arg()), max(1, fn.sz_res()), max(1, fn.sz_iw()),
                max(1, fn.sz_w()))
    a, r, iw, w = work(law_fn)
    za, zr, ziw, zw = work(z_fn)
    return "\n".join([
        banner, f'#include "{ident}_controller.h"', f'#include "{ident}_law.h"',
        f'#include "{ident}_z.h"', "",
        f"int {ident}_eval(const {ident}_input *in, {ident}_output *out) {{",
        f"    const casadi_real *arg[{a}] = {{0}};",
        f"    casadi_real *res[{r}] = {{0}};",
        f"    casadi_int iw[{iw}];",
        f"    casadi_real w[{w}];",
        *[f"    arg[{k}] = in->{name};" for k, name in enumerate(ins)],
        *[f"    res[{k}] = out->{name};" for k, name in enumerate(outs)],
        f"    return {ident}_law(arg, res, iw, w, 0);",
        "}", "",
        f"int {ident}_transformed(const double x[{spec.n}], const double beta[{spec.n - 2}], "
        f"const double eps[{spec.n - 2}], double z[{spec.n}]) {{",
        f"    const casadi_real *arg[{za}] = {{0}};",
        f"    casadi_real *res[{zr}] = {{0}};",
        f"    casadi_int iw[{ziw}];",
        f"    casadi_real w[{zw}];",
        "    arg[0] = x; arg[1] = beta; arg[2] = eps; res[0] = z;",
        f"    return {ident}_z(arg, res, iw, w, 0);",
        "}", ""])


def _example_c(ident, spec, law_fn, banner) -> str:
    ins = [(law_fn.name_in(i), int(law_fn.numel_in(i))) for i in range(law_fn.n_in())]
    outs = [(law_fn.name_out(i), int(law_fn.numel_out(i))) for i in range(law_fn.n_out())]
    read_in = "\n".join(f"        for (k = 0; k < {sz}; ++k) ok &= fscanf(f, \"%lf\", "
                        f"&in.{nm}[k]) == 1;" for nm, sz in ins)
    read_out = "\n".join(f"        for (k = 0; k < {sz}; ++k) ok &= fscanf(f, \"%lf\", "
                         f"&want.{nm}[k]) == 1;" for nm, sz in outs)
    compare = "\n".join(f"        for (k = 0; k < {sz}; ++k) bad += check(\"{nm}\", line, k, "
                        f"got.{nm}[k], want.{nm}[k]);" for nm, sz in outs)
    return f"""{banner}/* Replays vectors.txt (recorded from a chainsym simulation): each line is the agent's
 * index, the inputs of {ident}_law and its outputs, as C99 hexadecimal floats. Every output
 * must match within 1e-12 * max(1, |value|); z must also match {ident}_transformed.
 * Exit status 0 when all match. */
#include <math.h>
#include <stdio.h>
#include "{ident}_controller.h"

static int check(const char *name, int line, int k, double got, double want) {{
    double tol = 1e-12 * (fabs(want) > 1.0 ? fabs(want) : 1.0);
    if (!(fabs(got - want) <= tol)) {{
        printf("vector %d: %s[%d] = %.17g, expected %.17g\\n", line, name, k, got, want);
        return 1;
    }}
    return 0;
}}

int main(int argc, char **argv) {{
    const char *path = argc > 1 ? argv[1] : "vectors.txt";
    FILE *f = fopen(path, "r");
    int line = 0, bad = 0, agent, k;
    if (!f) {{
        printf("cannot open %s\\n", path);
        return 2;
    }}
    while (fscanf(f, "%d", &agent) == 1) {{
        {ident}_input in;
        {ident}_output want, got;
        double z[{spec.n}];
        int ok = 1;
        ++line;
{read_in}
{read_out}
        if (!ok) {{
            printf("vector %d: malformed line\\n", line);
            fclose(f);
            return 2;
        }}
        if ({ident}_eval(&in, &got) != 0 || {ident}_transformed(in.x, in.beta, in.eps, z)) {{
            printf("vector %d: evaluation failed\\n", line);
            ++bad;
            continue;
        }}
{compare}
        for (k = 0; k < {spec.n}; ++k) bad += check("z (transformed)", line, k, z[k], want.z[k]);
    }}
    fclose(f);
    if (line == 0) {{
        printf("no vectors in %s\\n", path);
        return 2;
    }}
    printf("%d vectors, %d mismatches\\n", line, bad);
    return bad ? 1 : 0;
}}
"""


def _makefile(ident) -> str:
    return f"""# Builds lib{ident}_law.a and the example that replays vectors.txt (chainsym export).
CC ?= cc
CFLAGS ?= -O2 -Wall -Wextra
AR ?= ar
OBJS = {ident}_law.o {ident}_z.o {ident}_controller.o

all: lib{ident}_law.a example

lib{ident}_law.a: $(OBJS)
\t$(AR) rcs $@ $(OBJS)

%.o: %.c
\t$(CC) $(CFLAGS) -c $< -o $@

{ident}_controller.o: {ident}_controller.c {ident}_controller.h {ident}_law.h {ident}_z.h

example: example.c {ident}_controller.h lib{ident}_law.a
\t$(CC) $(CFLAGS) example.c -o $@ -L. -l{ident}_law -lm

check: example
\t./example vectors.txt

clean:
\trm -f $(OBJS) lib{ident}_law.a example

.PHONY: all check clean
"""


def _readme(ident, spec, d, doc, info, nvec) -> str:
    from ..runtime.graph import build_csr
    g = build_csr(spec.graph, spec.m)
    rows = []
    names = spec.agents.names
    for j, name in enumerate(names):
        hears = [f"{names[int(i)]} (a = {w:g})" for i, w in
                 zip(g.col[g.rowptr[j]:g.rowptr[j + 1]], g.w[g.rowptr[j]:g.rowptr[j + 1]])]
        rows.append(f"| {name} | {', '.join(hears) or '-'} | {g.b[j]:g} |")
    ports = "\n".join(f"| {k} | `{name}` | {size} | {meaning} |"
                      for k, (name, size, meaning) in enumerate(doc["in"]))
    outs = "\n".join(f"| {k} | `{name}` | {size} | {meaning} |"
                     for k, (name, size, meaning) in enumerate(doc["out"]))
    n = spec.n
    return f"""# {spec.name}: the kinematic controller of one robot

Generated by chainsym {__version__} (`chainsym export`) from spec `{spec.name}` (form
{spec.form}, n = {n}). The law is docs/math.md, sections 4-5, of chainsym:
`[eta, -beta'] = -chi^-1 (e + Delta)`, `Delta_k = (gamma_k + delta_k) e_k / sqrt(e_k^2 +
exp(-decay t) + floor)`.

    make            # lib{ident}_law.a and ./example
    make check      # replays vectors.txt: exit 0 when every output matches to 1e-12

Files: `{ident}_law.c/.h` (the CasADi function `{ident}_law`), `{ident}_z.c/.h`
(`{ident}_z`, the transformed state), `{ident}_controller.h/.c` (named-array wrappers
`{ident}_eval` and `{ident}_transformed`; the header documents every field), `example.c`,
`vectors.txt` ({nvec} vectors: the states of every agent at {SAMPLES} times of a
{info['t_final']:g} s chainsym simulation with dt = {info['dt']:g} s; the outputs are
CasADi's evaluation of the same function). The names do not depend on chainsym's cache key
or version.

## Inputs of `{ident}_law` (in this order)

| # | name | size | meaning (units) |
|---|------|------|-----------------|
{ports}

## Outputs

| # | name | size | meaning (units) |
|---|------|------|-----------------|
{outs}

## One control period of robot j

```c
{ident}_input in;  {ident}_output out;
/* x from the robot's sensors (see x above); beta, eps, delta, decay, floor held */
{ident}_transformed(in.x, in.beta, in.eps, z_j);    /* z_j does not depend on e */
broadcast(z_j);                                      /* to the robots that hear j */
for (k = 0; k < {n}; ++k) {{
    in.e[k] = b_j * (z_j[k] - x_d[k]);               /* b_j > 0 only if j hears the leader */
    for (each message (i, z_i) received from a neighbour i with weight a_ji)
        in.e[k] += a_ji * (z_j[k] - z_i[k]);
}}
in.t = t;  /* gamma: from the formula above at this x, t */
{ident}_eval(&in, &out);
apply(out.eta);                                      /* chained inputs v = eta */
for (k = 0; k < {n - 2}; ++k) in.beta[k] += dt * out.beta_dot[k];
```

The graph of spec `{spec.name}` (robot j hears these neighbours, b_j the leader weight):

| robot | hears (a_ji) | b_j |
|-------|--------------|-----|
{chr(10).join(rows)}

delta used by chainsym for this spec: {', '.join(f'{v:.6g}' for v in info['delta'])}.
"""
