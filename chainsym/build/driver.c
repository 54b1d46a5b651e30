/* chainsym fixed-step RK4 driver for m agents over a sparse communication graph.
 *
 * Part of chainsym; compiled together with the CasADi-generated per-agent functions.
 * The agent functions are reached through pointers in cs_problem, so this file does not
 * depend on the spec: the graph (CSR rows = receivers) and every per-agent constant are
 * data. One call advances nsteps steps and evaluates the recorded outputs at the end, so
 * the caller is entered once per recorded sample.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#ifdef _OPENMP
#include <omp.h>
#endif

typedef long long cs_int;
typedef int (*cs_fun)(const double **arg, double **res, cs_int *iw, double *w, int mem);

typedef struct {
  cs_fun f;
  cs_int sz_arg, sz_res, sz_iw, sz_w;
} cs_fn;

typedef struct {
  cs_int m, ns, nd, n, nc, ng, nout;
  int two_exchange;        /* dynamic laws need e' too */
  double dt;
  const cs_int *rowptr;    /* m + 1 */
  const cs_int *col;       /* neighbours i of receiver j */
  const double *w;         /* a_ji */
  const double *b;         /* pinning weights b_j (m) */
  const double *c;         /* per-agent constants, m x nc */
  const double *g;         /* globals, ng */
  cs_fn leader, pre, mid, post, out;
  int threads;
} cs_problem;

/* status codes */
#define CS_OK 0
#define CS_NONFINITE 1
#define CS_FAIL 2
#define CS_NOMEM 3

typedef struct {
  const double **arg;
  double **res;
  cs_int *iw;
  double *w;
} cs_mem;

static int mem_alloc(cs_mem *mm, const cs_problem *P) {
  cs_int a = 8, r = 4, iw = 0, w = 0;
  const cs_fn *fs[5] = {&P->leader, &P->pre, &P->mid, &P->post, &P->out};
  for (int k = 0; k < 5; ++k) {
    if (!fs[k]->f) continue;
    if (fs[k]->sz_arg > a) a = fs[k]->sz_arg;
    if (fs[k]->sz_res > r) r = fs[k]->sz_res;
    if (fs[k]->sz_iw > iw) iw = fs[k]->sz_iw;
    if (fs[k]->sz_w > w) w = fs[k]->sz_w;
  }
  mm->arg = (const double **)calloc((size_t)a, sizeof(double *));
  mm->res = (double **)calloc((size_t)r, sizeof(double *));
  mm->iw = (cs_int *)calloc((size_t)(iw + 1), sizeof(cs_int));
  mm->w = (double *)calloc((size_t)(w + 1), sizeof(double));
  return (mm->arg && mm->res && mm->iw && mm->w) ? 0 : -1;
}

static void mem_free(cs_mem *mm) {
  free((void *)mm->arg);
  free(mm->res);
  free(mm->iw);
  free(mm->w);
}

/* one agent function call: (s, e, ed, t, c, g) -> res0 */
static inline int call_agent(const cs_fn *fn, cs_mem *mm, const double *s, const double *e,
                             const double *ed, const double *t, const double *c,
                             const double *g, double *res0) {
  mm->arg[0] = s; mm->arg[1] = e; mm->arg[2] = ed; mm->arg[3] = t; mm->arg[4] = c;
  mm->arg[5] = g;
  mm->res[0] = res0;
  return fn->f(mm->arg, mm->res, mm->iw, mm->w, 0);
}

/* e_j = sum_i a_ji (z_j - z_i) + b_j (z_j - xd), rows j0..j1-1 */
static void exchange_rows(const cs_problem *P, const double *Z, const double *xd, double *E,
                          cs_int j0, cs_int j1) {
  const cs_int n = P->n;
  for (cs_int j = j0; j < j1; ++j) {
    const double *zj = Z + j * n;
    double *ej = E + j * n;
    const double bj = P->b[j];
    for (cs_int k = 0; k < n; ++k) ej[k] = bj * (zj[k] - xd[k]);
    for (cs_int p = P->rowptr[j]; p < P->rowptr[j + 1]; ++p) {
      const double a = P->w[p];
      const double *zi = Z + P->col[p] * n;
      for (cs_int k = 0; k < n; ++k) ej[k] += a * (zj[k] - zi[k]);
    }
  }
}

static void exchange(const cs_problem *P, const double *Z, const double *xd, double *E) {
#ifdef _OPENMP
  if (P->threads > 1 && P->m > 256) {
#pragma omp parallel num_threads(P->threads)
    {
      const cs_int nt = omp_get_num_threads(), id = omp_get_thread_num();
      const cs_int chunk = (P->m + nt - 1) / nt;
      const cs_int j0 = id * chunk, j1 = j0 + chunk < P->m ? j0 + chunk : P->m;
      if (j0 < j1) exchange_rows(P, Z, xd, E, j0, j1);
    }
    return;
  }
#endif
  exchange_rows(P, Z, xd, E, 0, P->m);
}

/* Evaluate one agent function over agents j0..j1-1; returns a failing agent or -1. */
static cs_int sweep_rows(const cs_problem *P, const cs_fn *fn, cs_mem *mm, const double *S,
                         const double *E, const double *ED, double t, double *R,
                         cs_int rstride, cs_int j0, cs_int j1) {
  cs_int bad = -1;
  for (cs_int j = j0; j < j1; ++j)
    if (call_agent(fn, mm, S + j * P->ns, E + j * P->n, ED + j * P->n, &t, P->c + j * P->nc,
                   P->g, R + j * rstride))
      bad = j;
  return bad;
}

static cs_int sweep(const cs_problem *P, const cs_fn *fn, cs_mem *mems, const double *S,
                    const double *E, const double *ED, double t, double *R, cs_int rstride) {
#ifdef _OPENMP
  if (P->threads > 1 && P->m > 256) {
    cs_int bad = -1;
#pragma omp parallel num_threads(P->threads)
    {
      const cs_int nt = omp_get_num_threads(), id = omp_get_thread_num();
      const cs_int chunk = (P->m + nt - 1) / nt;
      const cs_int j0 = id * chunk, j1 = j0 + chunk < P->m ? j0 + chunk : P->m;
      cs_int b = j0 < j1 ? sweep_rows(P, fn, mems + id, S, E, ED, t, R, rstride, j0, j1) : -1;
      if (b >= 0) {
#pragma omp critical
        bad = b;
      }
    }
    return bad;
  }
#endif
  return sweep_rows(P, fn, mems, S, E, ED, t, R, rstride, 0, P->m);
}

static int finite_all(const double *v, cs_int len) {
  for (cs_int k = 0; k < len; ++k)
    if (!isfinite(v[k])) return 0;
  return 1;
}

/* Work array length the caller must provide (doubles). */
cs_int chainsym_work_size(const cs_problem *P) {
  return 6 * P->m * P->ns + 4 * P->m * P->n + 6 * P->nd + 4 * P->n;
}

/* stage derivative: Kd (leader) and K (agents) at state (S, sd, t) */
static int stage(const cs_problem *P, cs_mem *mems, const double *S, const double *sd, double t,
                 double *K, double *Kd, double *Z, double *E, double *ZD, double *ED,
                 double *xd, double *xdd, cs_int *bad) {
  cs_mem *m0 = mems;
  m0->arg[0] = sd; m0->arg[1] = &t; m0->arg[2] = P->g;
  m0->res[0] = Kd; m0->res[1] = xd; m0->res[2] = xdd;
  if (P->leader.f(m0->arg, m0->res, m0->iw, m0->w, 0)) { *bad = -1; return CS_FAIL; }
  cs_int j;
  if ((j = sweep(P, &P->pre, mems, S, E, ED, t, Z, P->n)) >= 0) { *bad = j; return CS_FAIL; }
  exchange(P, Z, xd, E);
  if (!P->two_exchange) {
    if ((j = sweep(P, &P->mid, mems, S, E, ED, t, K, P->ns)) >= 0) { *bad = j; return CS_FAIL; }
    return CS_OK;
  }
  if ((j = sweep(P, &P->mid, mems, S, E, ED, t, ZD, P->n)) >= 0) { *bad = j; return CS_FAIL; }
  exchange(P, ZD, xdd, ED);
  if ((j = sweep(P, &P->post, mems, S, E, ED, t, K, P->ns)) >= 0) { *bad = j; return CS_FAIL; }
  return CS_OK;
}

/* Advance nsteps RK4 steps from step index step0 (t = step * dt), then evaluate the outputs.
 *   S (m x ns) and sd (nd) are updated in place; out (m x nout) and xd_out (2n: x_d, x_d')
 *   receive the recorded outputs at the final time; xd_dot_max (n) accumulates max |x_d'|
 *   over the grid times visited. On a non-finite state *bad_step and *bad_agent say where.
 */
int chainsym_run(const cs_problem *P, cs_int step0, cs_int nsteps, double *S, double *sd,
                 double *work, double *out, double *xd_out, double *xd_dot_max,
                 cs_int *bad_step, cs_int *bad_agent) {
  const cs_int m = P->m, ns = P->ns, n = P->n, nd = P->nd, len = m * ns;
  double *K1 = work, *K2 = K1 + len, *K3 = K2 + len, *K4 = K3 + len, *St = K4 + len;
  double *Z = St + len + len, *E = Z + m * n, *ZD = E + m * n, *ED = ZD + m * n;
  double *Kd1 = ED + m * n, *Kd2 = Kd1 + nd, *Kd3 = Kd2 + nd, *Kd4 = Kd3 + nd, *sdt = Kd4 + nd;
  double *xd = sdt + 2 * nd, *xdd = xd + n, *xd2 = xdd + n, *xdd2 = xd2 + n;
  const double dt = P->dt;
  int nthreads = P->threads > 0 ? P->threads : 1;
  cs_mem *mems = (cs_mem *)calloc((size_t)nthreads, sizeof(cs_mem));
  if (!mems) return CS_NOMEM;
  int status = CS_OK;
  for (int k = 0; k < nthreads; ++k)
    if (mem_alloc(mems + k, P)) status = CS_NOMEM;
  memset(ED, 0, sizeof(double) * (size_t)(m * n));
  *bad_step = -1;
  *bad_agent = -1;
  for (cs_int it = 0; it < nsteps && status == CS_OK; ++it) {
    const double t = (double)(step0 + it) * dt;
    const double th = t + 0.5 * dt, t1 = (double)(step0 + it + 1) * dt;
    cs_int bad = -1;
    if ((status = stage(P, mems, S, sd, t, K1, Kd1, Z, E, ZD, ED, xd, xdd, &bad))) break;
    for (cs_int k = 0; k < n; ++k)
      if (fabs(xdd[k]) > xd_dot_max[k]) xd_dot_max[k] = fabs(xdd[k]);
    for (cs_int k = 0; k < len; ++k) St[k] = S[k] + 0.5 * dt * K1[k];
    for (cs_int k = 0; k < nd; ++k) sdt[k] = sd[k] + 0.5 * dt * Kd1[k];
    if ((status = stage(P, mems, St, sdt, th, K2, Kd2, Z, E, ZD, ED, xd2, xdd2, &bad))) break;
    for (cs_int k = 0; k < len; ++k) St[k] = S[k] + 0.5 * dt * K2[k];
    for (cs_int k = 0; k < nd; ++k) sdt[k] = sd[k] + 0.5 * dt * Kd2[k];
    if ((status = stage(P, mems, St, sdt, th, K3, Kd3, Z, E, ZD, ED, xd2, xdd2, &bad))) break;
    for (cs_int k = 0; k < len; ++k) St[k] = S[k] + dt * K3[k];
    for (cs_int k = 0; k < nd; ++k) sdt[k] = sd[k] + dt * Kd3[k];
    if ((status = stage(P, mems, St, sdt, t1, K4, Kd4, Z, E, ZD, ED, xd2, xdd2, &bad))) break;
    const double h6 = dt / 6.0;
    for (cs_int k = 0; k < len; ++k) S[k] += h6 * (K1[k] + 2.0 * K2[k] + 2.0 * K3[k] + K4[k]);
    for (cs_int k = 0; k < nd; ++k) sd[k] += h6 * (Kd1[k] + 2.0 * Kd2[k] + 2.0 * Kd3[k] + Kd4[k]);
    if (!finite_all(S, len)) {
      status = CS_NONFINITE;
      *bad_step = step0 + it + 1;
      for (cs_int j = 0; j < m; ++j)
        if (!finite_all(S + j * ns, ns)) { *bad_agent = j; break; }
    }
    (void)bad;
  }
  if (status == CS_OK) {
    /* outputs at the final time */
    const double t = (double)(step0 + nsteps) * dt;
    cs_int bad = -1;
    mems->arg[0] = sd; mems->arg[1] = &t; mems->arg[2] = P->g;
    mems->res[0] = Kd1; mems->res[1] = xd; mems->res[2] = xdd;
    if (P->leader.f(mems->arg, mems->res, mems->iw, mems->w, 0)) status = CS_FAIL;
    if (status == CS_OK) {
      for (cs_int k = 0; k < n; ++k)
        if (fabs(xdd[k]) > xd_dot_max[k]) xd_dot_max[k] = fabs(xdd[k]);
      if (sweep(P, &P->pre, mems, S, E, ED, t, Z, n) >= 0) status = CS_FAIL;
    }
    if (status == CS_OK) {
      exchange(P, Z, xd, E);
      if (P->two_exchange) {
        if (sweep(P, &P->mid, mems, S, E, ED, t, ZD, n) >= 0) status = CS_FAIL;
        else exchange(P, ZD, xdd, ED);
      }
    }
    if (status == CS_OK && (bad = sweep(P, &P->out, mems, S, E, ED, t, out, P->nout)) >= 0) {
      status = CS_FAIL;
      *bad_agent = bad;
    }
    for (cs_int k = 0; k < n; ++k) { xd_out[k] = xd[k]; xd_out[n + k] = xdd[k]; }
  }
  for (int k = 0; k < nthreads; ++k) mem_free(mems + k);
  free(mems);
  return status;
}
