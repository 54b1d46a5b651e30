/* chainsym fixed-step RK4 driver for m agents over a sparse communication graph.
 *
 * Part of chainsym. This file is included at the end of each generated per-law kernel file
 * (kernel_<law>.c), which defines the sizes CS_NS, CS_N, CS_NC, CS_NG, CS_ND, CS_NOUT,
 * CS_NH, CS_NK1, CS_NK2, CS_NQ, CS_DYNAMIC, the exported names CS_RUN, CS_WORK, CS_INFO,
 * the interface of chainsym/codegen/abi.py (the cs_problem struct, the kernel-argument
 * struct cs_in with CS_KERNEL_ARGS, the prototypes of CS_RUN and CS_WORK, and CS_INFO),
 * and the kernels
 *   cs_const  derived per-agent constants q (reciprocals, costly terms in c and g), per call
 *   cs_glob   leader derivative, x_d, x_d' and the time-only terms h, once per stage
 *   cs_pre    z and the cache k1, per agent
 *   cs_mid    dynamic laws: z' and the cache k2, per agent
 *   cs_final_first, _middle, _last
 *             s' (mid of the kinematic law, post of the dynamic laws) with the RK4 update
 *             of the stage folded in, per agent
 *   cs_out    the recorded outputs, per agent
 * so sizes are compile-time constants and every kernel is a static function the compiler
 * can inline. Inside, per-agent arrays are structures of arrays (element k of agent j at
 * [k * m + j]); the caller's states (m x ns) and outputs (m x nout) are transposed once per
 * call, its constants are given as nc x m. The graph (CSR, rows = receivers) and the
 * constants are data. One call advances nsteps steps and evaluates the recorded outputs at
 * the end.
 *
 * Threads: one OpenMP parallel region per call; each thread owns a contiguous block of
 * agents for the whole call. Per stage: the leader in a `single` (its barrier also ends the
 * previous stage's neighbour reads), pre on own agents, a barrier, the neighbour sum and
 * mid on own agents (dynamic laws: a barrier, the second sum and post), the RK4
 * combination on own agents.
 */

/* agents at which more than one thread is used (below, the barriers cost more) */
#ifndef CS_NDOM
#define CS_NDOM 0
#endif
#ifndef CS_OMP_MIN_AGENTS
#define CS_OMP_MIN_AGENTS 256
#endif

#define CS_AT_LEAST_1(x) ((x) > 0 ? (x) : 1)

/* e_j = sum_i a_ji (z_j - z_i) + b_j (z_j - xd), rows j0..j1-1 (SoA): every component in
   one pass over the graph's rows (read once per exchange, not once per component), each
   component summed in row order */
static void cs_exchange(const cs_problem *P, cs_int j0, cs_int j1, const double *restrict Z,
                        const double *restrict xd, double *restrict E) {
  const cs_int m = P->m;
  const cs_int *restrict rowptr = P->rowptr, *restrict col = P->col;
  const double *restrict w = P->w, *restrict b = P->b;
  for (cs_int j = j0; j < j1; ++j) {
    double zj[CS_N], acc[CS_N];
    const double bj = b[j];
    for (int k = 0; k < CS_N; ++k) { zj[k] = Z[k * m + j]; acc[k] = bj * (zj[k] - xd[k]); }
    for (cs_int p = rowptr[j]; p < rowptr[j + 1]; ++p) {
      const cs_int i = col[p];
      const double a = w[p];
      for (int k = 0; k < CS_N; ++k) acc[k] += a * (zj[k] - Z[k * m + i]);
    }
    for (int k = 0; k < CS_N; ++k) E[k * m + j] = acc[k];
  }
}

/* ---- the network exchange (docs/math.md, section 13): used when P->net is not NULL ---- */

#define CS_NV (CS_DYNAMIC ? 2 * CS_N : CS_N)      /* values per message: z (and z') */
#define CS_GOLDEN 0x9E3779B97F4A7C15ULL

static inline uint64_t cs_mix(uint64_t x) {
  x ^= x >> 30;
  x *= 0xBF58476D1CE4E5B9ULL;
  x ^= x >> 27;
  x *= 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

/* the counter-based key of (seed, step, stage, link) and its words as uniforms in [0, 1) */
static inline uint64_t cs_net_key(const cs_net *N, cs_int k, int st, cs_int link) {
  uint64_t h = cs_mix(cs_mix((uint64_t)N->seed + CS_GOLDEN) ^ ((uint64_t)k + CS_GOLDEN));
  return cs_mix(h ^ ((uint64_t)link * 4u + (uint64_t)st + CS_GOLDEN));
}
static inline double cs_net_u(uint64_t key, uint64_t i) {
  return (double)(cs_mix(key + (i + 1u) * CS_GOLDEN) >> 11) * 0x1.0p-53;
}

/* whether the message of link at exchange (k, st) is delivered */
static inline int cs_net_delivered(const cs_net *N, int first, cs_int k, int st, cs_int link) {
  if (first || !(N->loss > 0.0)) return 1;
  return !(cs_net_u(cs_net_key(N, k, st, link), 0) < N->loss);
}

/* whether the message of link at exchange (k, st) is delivered: decided in part 0 (and
   counted in *lost when not), reused by part 1 (z') */
static inline int cs_net_decide(cs_net *N, int part, int first, cs_int k, int st,
                                cs_int link, cs_int *lost) {
  if (part) return N->dlv[link];
  const int dl = cs_net_delivered(N, first, k, st, link);
  N->dlv[link] = (unsigned char)dl;
  *lost += !dl;
  return dl;
}

/* a delivered message: held[c] = src[c * stride] + noise of component part * n + c */
static inline void cs_net_receive(const cs_net *N, cs_int k, int st, cs_int link, int part,
                                  const double *src, cs_int stride, double *held) {
  if (N->noise > 0.0) {
    const uint64_t key = cs_net_key(N, k, st, link);
    for (int c = 0; c < CS_N; ++c) {
      const uint64_t i = 2u * (uint64_t)(part * CS_N + c);
      const double r = sqrt(-2.0 * log(1.0 - cs_net_u(key, i + 1u)));
      held[c] = src[c * stride] + N->noise * (r * cos(6.283185307179586 * cs_net_u(key, i + 2u)));
    }
  } else {
    for (int c = 0; c < CS_N; ++c) held[c] = src[c * stride];
  }
}

/* own agents' values of stage st (part 0: z - c, part 1: z') into the ring's slot of step
   k; at step 0 stage 0 into every slot (what is heard before step D) */
static void cs_net_put(const cs_problem *P, cs_int j0, cs_int j1, cs_int k, int st,
                       int part, const double *Z) {
  const cs_net *N = P->net;
  const cs_int m = P->m, D = N->delay;
  if (D <= 0) return;
  const int all = k == 0 && st == 0;
  for (cs_int r = all ? 0 : k % (D + 1); r <= (all ? D : k % (D + 1)); ++r)
    for (int s = all ? 0 : st; s <= (all ? 3 : st); ++s) {
      double *h = P->net->hist + ((r * 4 + s) * CS_NV + part * CS_N) * m;
      for (int c = 0; c < CS_N; ++c)
        memcpy(h + c * m + j0, Z + c * m + j0, sizeof(double) * (size_t)(j1 - j0));
    }
}

/* the leader's x_d, x_d' of stage st into its ring (the leader's single) */
static void cs_net_put_leader(const cs_problem *P, cs_int k, int st, const double *xd,
                              const double *xdd) {
  const cs_int D = P->net->delay;
  if (D <= 0) return;
  const int all = k == 0 && st == 0;
  for (cs_int r = all ? 0 : k % (D + 1); r <= (all ? D : k % (D + 1)); ++r)
    for (int s = all ? 0 : st; s <= (all ? 3 : st); ++s) {
      double *h = P->net->lhist + (r * 4 + s) * 2 * CS_N;
      memcpy(h, xd, sizeof(double) * CS_N);
      memcpy(h + CS_N, xdd, sizeof(double) * CS_N);
    }
}

/* e_j over rows j0..j1-1 from the values held of each link (part 0: z and x_d into E,
   part 1: z' and x_d' into ED, with the deliveries decided in part 0). Returns the number
   of messages lost. The sums are formed in the ideal exchange's order, so that an exchange
   that loses nothing, adds no noise and has no delay gives the ideal E bitwise. */
static cs_int cs_exchange_net(const cs_problem *P, cs_int j0, cs_int j1, cs_int k, int st,
                              int part, const double *restrict Z, const double *xcur,
                              double *restrict E) {
  cs_net *N = P->net;
  const cs_int m = P->m, D = N->delay;
  const cs_int *restrict rowptr = P->rowptr, *restrict col = P->col;
  const double *restrict w = P->w, *restrict b = P->b;
  const double *Zs = Z, *xs = xcur;
  if (D > 0) {
    const cs_int r = (k + 1) % (D + 1);            /* the slot written at step k - D */
    Zs = N->hist + ((r * 4 + st) * CS_NV + part * CS_N) * m;
    xs = N->lhist + (r * 4 + st) * 2 * CS_N + part * CS_N;
  }
  const int first = k == N->reset_step && st == 0;
  const cs_int np = rowptr[m];
  cs_int lost = 0;
  for (cs_int j = j0; j < j1; ++j) {
    double *hl = N->lheld + j * CS_NV + part * CS_N;
    if (b[j] != 0.0) {
      if (cs_net_decide(N, part, first, k, st, np + j, &lost))
        cs_net_receive(N, k, st, np + j, part, xs, 1, hl);
    } else {
      for (int c = 0; c < CS_N; ++c) hl[c] = xs[c];
    }
    for (cs_int p = rowptr[j]; p < rowptr[j + 1]; ++p)
      if (cs_net_decide(N, part, first, k, st, p, &lost))
        cs_net_receive(N, k, st, p, part, Zs + col[p], m, N->held + p * CS_NV + part * CS_N);
    for (int c = 0; c < CS_N; ++c) {
      const double zj = Z[c * m + j];
      double acc = b[j] * (zj - hl[c]);
      for (cs_int p = rowptr[j]; p < rowptr[j + 1]; ++p)
        acc += w[p] * (zj - N->held[p * CS_NV + part * CS_N + c]);
      E[c * m + j] = acc;
    }
  }
  return lost;
}

/* Work array length the caller must provide (doubles). */
cs_int CS_WORK(const cs_problem *P) {
  return P->m * (3 * CS_NS + 4 * CS_N + CS_NK1 + CS_NK2 + CS_NQ + CS_NOUT) + 1;
}

/* transpose a (rows x cols, row-major) into b (cols x rows) */
static void cs_transpose(const double *restrict a, double *restrict b, cs_int rows,
                         cs_int cols) {
  for (cs_int i = 0; i < rows; ++i)
    for (cs_int k = 0; k < cols; ++k) b[k * rows + i] = a[i * cols + k];
}

/* Everything one run() call shares between its threads. */
typedef struct {
  const cs_problem *P;
  cs_int step0, nsteps;
  double *S0, *Acc, *St, *Q, *Z, *E, *ZD, *ED, *K1, *K2;
  double *sd, *xd_dot_max;
  double sdt[CS_AT_LEAST_1(CS_ND)], kd[CS_AT_LEAST_1(CS_ND)], kacc[CS_AT_LEAST_1(CS_ND)];
  /* what the leader's single writes, double-buffered by stage parity: a thread may still be
     reading the previous stage's values while the single runs (its barrier is at its end) */
  double xdb[2][CS_N], xddb[2][CS_N], Hb[2][CS_AT_LEAST_1(CS_NH)];
  int nonfinite;
  cs_int bad_it;
  cs_int lost;               /* network: messages lost in this call */
} cs_ctx;

/* the leader's part of stage st at time ts: derivative, x_d, x_d', h; the RK4 sums */
static inline void cs_leader_stage(cs_ctx *X, int st, double ts) {
  const double dt = X->P->dt;
  double *xd = X->xdb[st & 1], *xdd = X->xddb[st & 1], *H = X->Hb[st & 1];
  cs_glob(st == 0 ? X->sd : X->sdt, ts, X->P->g, X->kd, xd, xdd, H);
  if (st == 0)
    for (int k = 0; k < CS_N; ++k)
      if (fabs(xdd[k]) > X->xd_dot_max[k]) X->xd_dot_max[k] = fabs(xdd[k]);
  const double a = st < 2 ? 0.5 * dt : dt;
  for (int k = 0; k < CS_ND; ++k) {
    X->kacc[k] = st == 0 ? X->kd[k] : X->kacc[k] + (st == 3 ? 1.0 : 2.0) * X->kd[k];
    if (st < 3) X->sdt[k] = X->sd[k] + a * X->kd[k];
  }
  if (st == 3)
    for (int k = 0; k < CS_ND; ++k) X->sd[k] += dt / 6.0 * X->kacc[k];
}

/* the stage's last kernel (s' with the RK4 update of stage st folded in) */
static inline int cs_final(int st, cs_int j0, cs_int j1, cs_int m, const cs_in *a,
                           double *S0, double *Acc, double *St, double h, double h6) {
  switch (st) {
    case 0: return cs_final_first(j0, j1, m, CS_KERNEL_ARGS(*a), S0, Acc, St, h, h6);
    case 3: return cs_final_last(j0, j1, m, CS_KERNEL_ARGS(*a), S0, Acc, St, h, h6);
    default: return cs_final_middle(j0, j1, m, CS_KERNEL_ARGS(*a), S0, Acc, St, h, h6);
  }
}

/* pre and the neighbour sums of stage st of step k at state Xs, time ts, on agents j0..j1-1:
   E, and for the dynamic laws ZD, ED and K2. par: inside a parallel region (barriers before
   each sum, which reads every agent's z or z'). Returns the network's lost messages. */
static cs_int cs_coupling(cs_ctx *X, int par, cs_int j0, cs_int j1, const double *Xs,
                          double ts, const double *xd, const double *xdd, const double *H,
                          cs_int k, int st) {
  const cs_problem *P = X->P;
  const cs_int m = P->m;
  cs_int lost = 0;
  const cs_in pre = CS_IN(.S = Xs, .t = ts, .C = P->c, .G = P->g, .H = H, .Q = X->Q);
  cs_pre(j0, j1, m, CS_KERNEL_ARGS(pre), X->Z, X->K1);
  if (P->net) cs_net_put(P, j0, j1, k, st, 0, X->Z);
  if (par) {
#pragma omp barrier
  }
  if (P->net)
    lost += cs_exchange_net(P, j0, j1, k, st, 0, X->Z, xd, X->E);
  else
    cs_exchange(P, j0, j1, X->Z, xd, X->E);
#if CS_DYNAMIC
  const cs_in mid = CS_IN(.S = Xs, .E = X->E, .t = ts, .C = P->c, .G = P->g, .H = H,
                          .K1 = X->K1, .Q = X->Q);
  cs_mid(j0, j1, m, CS_KERNEL_ARGS(mid), X->ZD, X->K2);
  if (P->net) cs_net_put(P, j0, j1, k, st, 1, X->ZD);
  if (par) {
#pragma omp barrier
  }
  if (P->net)
    cs_exchange_net(P, j0, j1, k, st, 1, X->ZD, xdd, X->ED);
  else
    cs_exchange(P, j0, j1, X->ZD, xdd, X->ED);
#else
  (void)xdd;
#endif
  return lost;
}

/* The first agent among j0..j1-1 of the transposed state S (CS_NS x m) outside
   model.domain, or -1 (always -1 without a domain). */
static cs_int cs_first_outside(const double *S, cs_int m, cs_int j0, cs_int j1) {
#if CS_NDOM
  for (cs_int j = j0; j < j1; ++j)
    for (int d = 0; d < CS_NDOM; ++d) {
      const double v = S[cs_dom_k[d] * m + j];
      if (v < cs_dom_lo[d] || v > cs_dom_hi[d]) return j;
    }
#else
  (void)S; (void)m; (void)j0; (void)j1;
#endif
  return -1;
}

/* The first agent of the transposed state S (CS_NS x m) with a non-finite entry, or -1. */
static cs_int cs_first_nonfinite(const double *S, cs_int m) {
  for (cs_int j = 0; j < m; ++j)
    for (cs_int k = 0; k < CS_NS; ++k)
      if (cs_nonfinite(S[k * m + j])) return j;
  return -1;
}

/* The step loop over agents j0..j1-1. par: called by every thread of a parallel region
   (the leader in a single, barriers between the phases); else serially, with no OpenMP
   construct at all (each costs ~0.1 us even in a team of one). */
static void cs_steps(cs_ctx *X, int par, cs_int j0, cs_int j1) {
  const cs_problem *P = X->P;
  const cs_int m = P->m;
  const double dt = P->dt;
  const double *ED = CS_DYNAMIC ? X->ED : NULL, *K2 = CS_DYNAMIC ? X->K2 : NULL;
  cs_int lost = 0;
  for (cs_int it = 0; it < X->nsteps; ++it) {
    const cs_int k = X->step0 + it;
    const double t0 = (double)(X->step0 + it) * dt;
    const double th = t0 + 0.5 * dt, t1 = (double)(X->step0 + it + 1) * dt;
    int stop = 0;
    for (int st = 0; st < 4; ++st) {
      const double ts = st == 0 ? t0 : (st == 3 ? t1 : th);
      /* the stage state; the stage's last kernel rewrites it in place (each kernel reads
         all its inputs of an agent before it writes anything of that agent) */
      const double *Xs = st == 0 ? X->S0 : X->St;
      const double *xd = X->xdb[st & 1], *xdd = X->xddb[st & 1], *H = X->Hb[st & 1];
      /* the leader's ring is written here, not in cs_leader_stage: a call inside it made
         the compiler contract the leader's RK4 sums differently (the ideal runs' rounding
         changed); kept apart, the ideal path compiles as it did without the network */
      if (par) {
#pragma omp single
        {
          cs_leader_stage(X, st, ts);
          if (P->net) cs_net_put_leader(P, k, st, xd, xdd);
        }
      } else {
        cs_leader_stage(X, st, ts);
        if (P->net) cs_net_put_leader(P, k, st, xd, xdd);
      }
      /* the flag was raised in the previous step's last stage, before the barrier of the
         single above: every thread reads the same value here */
      if (st == 0 && X->nonfinite) { stop = 1; break; }
      lost += cs_coupling(X, par, j0, j1, Xs, ts, xd, xdd, H, k, st);
      /* s' and the RK4 combination on own agents, in one loop */
      const cs_in fin = CS_IN(.S = Xs, .E = X->E, .ED = ED, .t = ts, .C = P->c, .G = P->g,
                              .H = H, .K1 = X->K1, .K2 = K2, .Q = X->Q);
      const int bad = cs_final(st, j0, j1, m, &fin, X->S0, X->Acc, X->St,
                               st < 2 ? 0.5 * dt : dt, dt / 6.0);
      if (bad) {
        if (par) {
#pragma omp critical(cs_flag)
          { X->nonfinite = 1; X->bad_it = it; }
        } else {
          X->nonfinite = 1;
          X->bad_it = it;
        }
      }
    }
#if CS_NDOM
    /* model.domain: an own agent outside [lo, hi] after the step stops the run (read by
       every thread at the next step's first stage, like the non-finite flag) */
    if (!stop && cs_first_outside(X->S0, m, j0, j1) >= 0) {
      if (par) {
#pragma omp critical(cs_flag)
        { if (!X->nonfinite) { X->nonfinite = 2; X->bad_it = it; } }
      } else if (!X->nonfinite) {
        X->nonfinite = 2;
        X->bad_it = it;
      }
    }
#endif
    if (stop) break;        /* the same decision in every thread (see above) */
    if (!par && X->nonfinite) break;
  }
  if (lost) {
    if (par) {
#pragma omp atomic
      X->lost += lost;
    } else {
      X->lost += lost;
    }
  }
}

/* Advance nsteps RK4 steps from step index step0 (t = step * dt), then evaluate the outputs.
 *   S (m x ns) and sd (nd) are updated in place; out (m x nout) and xd_out (2n: x_d, x_d')
 *   receive the recorded outputs at the final time; xd_dot_max (n) accumulates max |x_d'|
 *   over the grid times visited. On a non-finite state *bad_step and *bad_agent say where.
 */
int CS_RUN(const cs_problem *P, cs_int step0, cs_int nsteps, double *S, double *sd,
           double *work, double *out, double *xd_out, double *xd_dot_max, cs_int *bad_step,
           cs_int *bad_agent) {
  const cs_int m = P->m;
  const double dt = P->dt;
  cs_ctx ctx;
  cs_ctx *X = &ctx;
  memset(X, 0, sizeof ctx);
  X->P = P;
  X->step0 = step0;
  X->nsteps = nsteps;
  X->S0 = work;
  X->Acc = X->S0 + CS_NS * m;
  X->St = X->Acc + CS_NS * m;
  X->Z = X->St + CS_NS * m;
  X->E = X->Z + CS_N * m;
  X->ZD = X->E + CS_N * m;
  X->ED = X->ZD + CS_N * m;
  X->K1 = X->ED + CS_N * m;
  X->K2 = X->K1 + CS_NK1 * m;
  X->Q = X->K2 + CS_NK2 * m;
  double *O = X->Q + CS_NQ * m;
  X->sd = sd;
  X->xd_dot_max = xd_dot_max;
  X->bad_it = -1;
  cs_transpose(S, X->S0, m, CS_NS);
  memset(X->ED, 0, sizeof(double) * (size_t)(CS_N * m));
  /* the derived per-agent constants q (functions of c and g only) */
  const cs_in cst = CS_IN(.C = P->c, .G = P->g);
  cs_const(0, m, m, CS_KERNEL_ARGS(cst), X->Q);
  *bad_step = -1;
  *bad_agent = -1;
  const int nth = (P->threads > 1 && m >= CS_OMP_MIN_AGENTS) ? P->threads : 1;
  if (nth > 1) {
#pragma omp parallel num_threads(nth)
    {
      int id = 0, nt = 1;
#ifdef _OPENMP
      id = omp_get_thread_num();
      nt = omp_get_num_threads();
#endif
      const cs_int chunk = (m + nt - 1) / nt;
      const cs_int j0 = (cs_int)id * chunk < m ? (cs_int)id * chunk : m;
      const cs_int j1 = j0 + chunk < m ? j0 + chunk : m;
      cs_steps(X, 1, j0, j1);
    }
  } else {
    cs_steps(X, 0, 0, m);
  }
  const int status = X->nonfinite == 2 ? CS_OUTSIDE : X->nonfinite ? CS_NONFINITE : CS_OK;
  if (status != CS_OK) {
    *bad_step = step0 + X->bad_it + 1;
    *bad_agent = status == CS_OUTSIDE ? cs_first_outside(X->S0, m, 0, m)
                                      : cs_first_nonfinite(X->S0, m);
  } else {
    /* outputs at the final time */
    double *xd = X->xdb[0], *xdd = X->xddb[0], *H = X->Hb[0];
    const double t = (double)(step0 + nsteps) * dt;
    cs_glob(sd, t, P->g, X->kd, xd, xdd, H);
    for (int k = 0; k < CS_N; ++k)
      if (fabs(xdd[k]) > xd_dot_max[k]) xd_dot_max[k] = fabs(xdd[k]);
    /* what stage 0 of the next step hears (its deliveries are not counted: that stage
       decides them again, the same way) */
    if (P->net) cs_net_put_leader(P, step0 + nsteps, 0, xd, xdd);
    cs_coupling(X, 0, 0, m, X->S0, t, xd, xdd, H, step0 + nsteps, 0);
    const cs_in o = CS_IN(.S = X->S0, .E = X->E, .ED = X->ED, .t = t, .C = P->c, .G = P->g,
                          .H = H, .K1 = X->K1, .K2 = X->K2, .Q = X->Q);
    cs_out(0, m, m, CS_KERNEL_ARGS(o), O);
    cs_transpose(O, out, CS_NOUT, m);
    for (int k = 0; k < CS_N; ++k) { xd_out[k] = xd[k]; xd_out[CS_N + k] = xdd[k]; }
  }
  cs_transpose(X->S0, S, CS_NS, m);
  if (P->net) P->net->lost += X->lost;
  return status;
}
