/* Hand-written C comparator for chainsym's benchmark: the ADAPTIVE law of Theorem 2
 * (docs/math.md, sections 4-8) for the n = 3 wheeled robot of specs/paper-unicycle.yaml (form A,
 * slip P = p_amp sin t), m agents over a CSR graph, fixed-step RK4 with the leader integrated
 * in the same step; with -DHANDC_ROBUST the ROBUST law of Theorem 3 with the boundary layer
 * sat(s / phi) (controller.boundary_layer; the benchmark uses it so that the law is continuous
 * and the check against chainsym holds to rounding, docs/math.md section 12).
 *
 * The same closed loop as chainsym's kernels (kernel_ada.c / kernel_rob.c), written by hand:
 *
 * State (structure of arrays, chainsym's state order):
 *   adaptive  S = [X | Y | th | u1 | u2 | beta | a1 | a2]   (8 m)
 *   robust    S = [X | Y | th | u1 | u2 | beta]             (6 m)
 * Per-agent parameters (par, 12 x m, chainsym's constants order):
 *   mass, inertia, R, L, eps, K1, K2, Gamma1, Gamma2, a_bar1, a_bar2, gamma_a
 *
 * Per RK4 stage (t, stage state St):
 *   leader   q_d' = (vd cos th_d, vd sin th_d, w_amp cos(w_freq t)), x_d, x_d' (once per stage)
 *   loop 1   x = (-th, X c + Y s, -X s + Y c), f = (eps sin b, eps cos b, eps^2/2 sin b cos b),
 *            z = x . f^-1 = (x1 - f1, x2 - f2, x3 + f3 - x2 f1); caches sin/cos of th and b
 *   sum 1    e_j = sum_i a_ji (z_j - z_i) + b_j (z_j - x_d)
 *   loop 2   the kinematic law: sq_k = sqrt(e_k^2 + exp(-c t) + floor),
 *            w_k = -(e_k + gd_k e_k / sq_k), gd = (delta1, delta2, gamma3 + delta3),
 *            r3 = w3 - z2 w1 + f1 w2 (M_z^-1), y3 = -(2/eps^2)(r3 - f2 w1) (G^-1),
 *            eta = (w1 - f2 y3, w2 + f1 y3), beta' = -y3;
 *            the measured chained velocity x' = (-u2, u1 + x3 u2, -P - x2 u2) and
 *            z' = (x1' - f1', x2' - f2', x3' + f3' - x2' f1 - x2 f1'); caches 1/sq, y3, eta
 *   sum 2    e'_j = sum_i a_ji (z'_j - z'_i) + b_j (z'_j - x_d')
 *   loop 3   eta' (the total derivative: through e', t in sq, and x, beta along the motion),
 *            v = S u = (-u2, u1 + x3 u2), v~ = v - eta, Lambda = (e1 + x2 e3, e2 - f1 e3),
 *            Y = [[x3 Y21, eta1'], [Y21, 0]], Y21 = x3 eta1' + eta2' + x3' eta1 (a = (m, I)),
 *            adaptive: rhs = -K v~ + Y a^ - Lambda,  a^' = -Gamma Y^T v~
 *            robust:   rhs = -K v~ + Y a_bar - gamma_a Y sat(Y^T v~ / phi) - Lambda
 *            tau = B~^-1 rhs, B~^-1 = -(R/2L) [[1, -(x3 + L)], [-1, x3 - L]];
 *            the plant m u1' = (tau1 + tau2)/R, I u2' = L (tau1 - tau2)/R,
 *            X' = u1 c + P s, Y' = u1 s - P c, th' = u2; and the RK4 combination folded in.
 * (rho = model.dynamics.disturbance_bound = 0 in the paper spec: no rho sign(v~) term, as in
 * chainsym's kernels, where the zero term is folded away.)
 *
 * Derived per-agent constants (-2/eps^2, R/2L, 1/(R m), L/(R I)) are computed once per call, as
 * chainsym's cs_const does. Built by benchmarks/handc.py:
 *   dyn-scalar:  -O3 -march=native                           (strict IEEE)
 *   dyn-simd:    -O3 -march=native -ffast-math -fno-builtin-cos -fopenmp-simd -DHANDC_SIMD
 *                (agent loops marked `omp simd`, libmvec sin/cos; see kinematic.c)
 *   + -DHANDC_ROBUST for the robust law.
 */
#include <math.h>
#include <stdlib.h>

#if defined(HANDC_SIMD)
#define PRAGMA(x) _Pragma(#x)
#define OMP_SIMD PRAGMA(omp simd)
#else
#define OMP_SIMD
#endif

typedef long long idx_t;

typedef struct {
  idx_t m;
  double dt;
  const idx_t *rowptr;     /* m + 1, rows = receivers */
  const idx_t *col;        /* senders */
  const double *w;         /* a_ji */
  const double *b;         /* pinning weights, m */
  const double *par;       /* 12 x m (see the top) */
  double decay, floor;     /* smoothing exp(-decay t) + floor */
  double delta[3];         /* bound on |x_d'| */
  double gamma3;           /* bound on |P| (gamma = (0, 0, gamma3)) */
  double p_amp;            /* P = p_amp sin t */
  double vd, w_amp, w_freq;/* leader: u1 = vd, u2 = w_amp cos(w_freq t) */
  double phi;              /* robust: boundary layer */
} dyn_problem;

#ifdef HANDC_ROBUST
#define NS 6
#else
#define NS 8
#endif
#define ND 11                /* derived per-agent constants */

int dyn_ns(void) { return NS; }

/* Work array: doubles needed for m agents. */
idx_t dyn_work_size(idx_t m) { return (2 * NS + 12 + 4 + 6 + ND) * m + 16; }

static inline void leader_stage(const dyn_problem *P, const double *sd, double t, double *kd,
                                double *xd, double *xdd) {
  const double s = sin(sd[2]), c = cos(sd[2]);
  kd[0] = P->vd * c;
  kd[1] = P->vd * s;
  kd[2] = P->w_amp * cos(P->w_freq * t);
  xd[0] = -sd[2];
  xd[1] = sd[0] * c + sd[1] * s;
  xd[2] = -sd[0] * s + sd[1] * c;
  /* x_d' = J(q_d) q_d' */
  xdd[0] = -kd[2];
  xdd[1] = kd[0] * c + kd[1] * s + kd[2] * xd[2];
  xdd[2] = -kd[0] * s + kd[1] * c - kd[2] * xd[1];
}

/* e_j = sum_i a_ji (z_j - z_i) + b_j (z_j - x) for the three components */
static void exchange(const dyn_problem *P, const double *restrict Z, const double *x,
                     double *restrict E) {
  const idx_t m = P->m;
  const idx_t *restrict rowptr = P->rowptr;
  const idx_t *restrict col = P->col;
  const double *restrict wt = P->w;
  const double *restrict pin = P->b;
  for (idx_t j = 0; j < m; ++j) {
    const double z1 = Z[j], z2 = Z[m + j], z3 = Z[2 * m + j], bj = pin[j];
    double e1 = bj * (z1 - x[0]), e2 = bj * (z2 - x[1]), e3 = bj * (z3 - x[2]);
    for (idx_t p = rowptr[j]; p < rowptr[j + 1]; ++p) {
      const idx_t i = col[p];
      const double a = wt[p];
      e1 += a * (z1 - Z[i]);
      e2 += a * (z2 - Z[m + i]);
      e3 += a * (z3 - Z[2 * m + i]);
    }
    E[j] = e1;
    E[m + j] = e2;
    E[2 * m + j] = e3;
  }
}

/* loop 1: z and the trigonometric cache */
static void stage_z(idx_t m, const double *restrict St, const double *restrict D,
                    double *restrict Z, double *restrict Tc) {
  OMP_SIMD
  for (idx_t j = 0; j < m; ++j) {
    const double X = St[j], Y = St[m + j], th = St[2 * m + j], be = St[5 * m + j];
    const double sth = sin(th), cth = cos(th), sb = sin(be), cb = cos(be);
    const double ep = D[j];
    const double x2 = X * cth + Y * sth, x3 = -X * sth + Y * cth;
    const double f1 = ep * sb, f2 = ep * cb, f3 = 0.5 * ep * ep * sb * cb;
    Tc[j] = sth; Tc[m + j] = cth; Tc[2 * m + j] = sb; Tc[3 * m + j] = cb;
    Z[j] = -th - f1;
    Z[m + j] = x2 - f2;
    Z[2 * m + j] = x3 + f3 - x2 * f1;
  }
}

/* loop 2: the kinematic law (eta, beta') and z' along the measured motion */
static void stage_zdot(idx_t m, const double *restrict St, const double *restrict D,
                       const double *restrict Tc, const double *restrict E, double smooth,
                       double Pt, double g1, double g2, double g3, double *restrict ZD,
                       double *restrict Lw) {
  OMP_SIMD
  for (idx_t j = 0; j < m; ++j) {
    const double X = St[j], Y = St[m + j], u1 = St[3 * m + j], u2 = St[4 * m + j];
    const double sth = Tc[j], cth = Tc[m + j], sb = Tc[2 * m + j], cb = Tc[3 * m + j];
    const double ep = D[j], q0 = D[m + j];
    const double x2 = X * cth + Y * sth, x3 = -X * sth + Y * cth;
    const double f1 = ep * sb, f2 = ep * cb;
    const double z2 = x2 - f2;
    const double e1 = E[j], e2 = E[m + j], e3 = E[2 * m + j];
    const double i1 = 1.0 / sqrt(e1 * e1 + smooth), i2 = 1.0 / sqrt(e2 * e2 + smooth),
                 i3 = 1.0 / sqrt(e3 * e3 + smooth);
    const double w1 = -(e1 + g1 * e1 * i1), w2 = -(e2 + g2 * e2 * i2),
                 w3 = -(e3 + g3 * e3 * i3);
    const double r3 = w3 - z2 * w1 + f1 * w2;
    const double y3 = q0 * (r3 - f2 * w1);
    const double eta1 = w1 - f2 * y3, eta2 = w2 + f1 * y3;
    const double bd = -y3;
    const double f1d = f2 * bd, f2d = -f1 * bd, f3d = 0.5 * (f2 * f2 - f1 * f1) * bd;
    const double x1d = -u2, x2d = u1 + x3 * u2, x3d = -Pt - x2 * u2;
    ZD[j] = x1d - f1d;
    ZD[m + j] = x2d - f2d;
    ZD[2 * m + j] = x3d + f3d - x2d * f1 - x2 * f1d;
    Lw[j] = i1; Lw[m + j] = i2; Lw[2 * m + j] = i3;
    Lw[3 * m + j] = y3; Lw[4 * m + j] = eta1; Lw[5 * m + j] = eta2;
  }
}

#ifdef HANDC_ROBUST
static inline double sat(double s) { return fmin(fmax(s, -1.0), 1.0); }
#endif

/* loop 3: eta', the dynamic law, the plant and the RK4 combination of stage stg */
/* St0 is the stage state: S at stage 0, else St, which this loop rewrites in place (each
   agent's inputs are read before its outputs are written), hence no restrict on them */
static void stage_final(idx_t m, int stg, const double *St0, double *restrict S,
                        double *St, double *restrict Acc, const double *restrict D,
                        const double *restrict Tc, const double *restrict E,
                        const double *restrict ED, const double *restrict Lw, double cH,
                        double Pt, double g1, double g2, double g3, double iphi, double hn,
                        double h6) {
  OMP_SIMD
  for (idx_t j = 0; j < m; ++j) {
    const double X = St0[j], Y = St0[m + j], u1 = St0[3 * m + j], u2 = St0[4 * m + j];
    const double sth = Tc[j], cth = Tc[m + j], sb = Tc[2 * m + j], cb = Tc[3 * m + j];
    const double ep = D[j], q0 = D[m + j], K1 = D[2 * m + j], K2 = D[3 * m + j];
    const double kb = D[6 * m + j], L = D[7 * m + j], pm = D[8 * m + j], pi = D[9 * m + j];
    const double x2 = X * cth + Y * sth, x3 = -X * sth + Y * cth;
    const double f1 = ep * sb, f2 = ep * cb;
    const double e1 = E[j], e2 = E[m + j], e3 = E[2 * m + j];
    const double d1 = ED[j], d2 = ED[m + j], d3 = ED[2 * m + j];
    const double i1 = Lw[j], i2 = Lw[m + j], i3 = Lw[2 * m + j];
    const double y3 = Lw[3 * m + j], eta1 = Lw[4 * m + j], eta2 = Lw[5 * m + j];
    const double w1 = -(e1 + g1 * e1 * i1), w2 = -(e2 + g2 * e2 * i2);
    /* sq_k' = (2 e_k e_k' - c exp(-c t)) / (2 sq_k); Delta_k' = gd_k (e_k' - e_k sq_k'/sq_k)/sq_k */
    const double s1 = (e1 * d1 - 0.5 * cH) * i1, s2 = (e2 * d2 - 0.5 * cH) * i2,
                 s3 = (e3 * d3 - 0.5 * cH) * i3;
    const double wd1 = -(d1 + g1 * (d1 - e1 * s1 * i1) * i1);
    const double wd2 = -(d2 + g2 * (d2 - e2 * s2 * i2) * i2);
    const double wd3 = -(d3 + g3 * (d3 - e3 * s3 * i3) * i3);
    const double bd = -y3;
    const double f1d = f2 * bd, f2d = -f1 * bd;
    const double x2d = u1 + x3 * u2, x3d = -Pt - x2 * u2;
    const double z2 = x2 - f2, z2d = x2d - f2d;
    const double r3d = wd3 - z2d * w1 - z2 * wd1 + f1d * w2 + f1 * wd2;
    const double y3d = q0 * (r3d - f2d * w1 - f2 * wd1);
    const double eta1d = wd1 - f2d * y3 - f2 * y3d;
    const double eta2d = wd2 + f1d * y3 + f1 * y3d;
    const double vt1 = -u2 - eta1, vt2 = u1 + x3 * u2 - eta2;
    const double Y21 = x3 * eta1d + eta2d + x3d * eta1, Y11 = x3 * Y21, Y12 = eta1d;
    const double lam1 = e1 + x2 * e3, lam2 = e2 - f1 * e3;
#ifdef HANDC_ROBUST
    const double ab1 = D[4 * m + j], ab2 = D[5 * m + j], ga = D[10 * m + j];
    const double sg1 = sat((Y11 * vt1 + Y21 * vt2) * iphi), sg2 = sat(Y12 * vt1 * iphi);
    const double rhs1 = -K1 * vt1 + Y11 * ab1 + Y12 * ab2 - ga * (Y11 * sg1 + Y12 * sg2) - lam1;
    const double rhs2 = -K2 * vt2 + Y21 * ab1 - ga * (Y21 * sg1) - lam2;
#else
    const double a1 = St0[6 * m + j], a2 = St0[7 * m + j];
    const double G1 = D[4 * m + j], G2 = D[5 * m + j];
    const double rhs1 = -K1 * vt1 + Y11 * a1 + Y12 * a2 - lam1;
    const double rhs2 = -K2 * vt2 + Y21 * a1 - lam2;
    const double k6 = -G1 * (Y11 * vt1 + Y21 * vt2), k7 = -G2 * (Y12 * vt1);
    (void)iphi;
#endif
    const double tau1 = kb * ((x3 + L) * rhs2 - rhs1), tau2 = kb * (rhs1 - (x3 - L) * rhs2);
    const double k0 = u1 * cth + Pt * sth, k1 = u1 * sth - Pt * cth, k2 = u2;
    const double k3 = (tau1 + tau2) * pm, k4 = (tau1 - tau2) * pi, k5 = bd;
#ifdef HANDC_ROBUST
#define DYN_K(F) F(0, k0) F(1, k1) F(2, k2) F(3, k3) F(4, k4) F(5, k5)
#else
#define DYN_K(F) F(0, k0) F(1, k1) F(2, k2) F(3, k3) F(4, k4) F(5, k5) F(6, k6) F(7, k7)
#endif
    if (stg == 0) {
#define FIRST(i, k) Acc[i * m + j] = k; St[i * m + j] = S[i * m + j] + hn * k;
      DYN_K(FIRST)
    } else if (stg < 3) {
#define MIDDLE(i, k) Acc[i * m + j] += 2.0 * k; St[i * m + j] = S[i * m + j] + hn * k;
      DYN_K(MIDDLE)
    } else {
#define LAST(i, k) S[i * m + j] += h6 * (Acc[i * m + j] + k);
      DYN_K(LAST)
    }
  }
}

/* the derived per-agent constants D (ND x m) from par (12 x m) */
static void derive_consts(idx_t m, const double *restrict par, double *restrict D) {
  OMP_SIMD
  for (idx_t j = 0; j < m; ++j) {
    const double mass = par[j], inertia = par[m + j], R = par[2 * m + j], L = par[3 * m + j];
    const double ep = par[4 * m + j];
    D[j] = ep;
    D[m + j] = -2.0 / (ep * ep);
    D[2 * m + j] = par[5 * m + j];                       /* K1 */
    D[3 * m + j] = par[6 * m + j];                       /* K2 */
#ifdef HANDC_ROBUST
    D[4 * m + j] = par[9 * m + j];                       /* a_bar */
    D[5 * m + j] = par[10 * m + j];
#else
    D[4 * m + j] = par[7 * m + j];                       /* Gamma */
    D[5 * m + j] = par[8 * m + j];
#endif
    D[6 * m + j] = 0.5 * R / L;
    D[7 * m + j] = L;
    D[8 * m + j] = 1.0 / (R * mass);
    D[9 * m + j] = L / (R * inertia);
    D[10 * m + j] = par[11 * m + j];                     /* gamma_a */
  }
}

/* Advance nsteps RK4 steps from step index step0. S (NS m, SoA) and sd (3) in place.
 * Returns 0, or 1 when the state is not finite at the end. */
int dyn_run(const dyn_problem *P, idx_t step0, idx_t nsteps, double *restrict S,
            double *restrict sd, double *restrict work) {
  const idx_t m = P->m;
  const double dt = P->dt;
  double *restrict St = work;            /* NS m stage state */
  double *restrict Acc = St + NS * m;    /* NS m RK4 accumulator */
  double *restrict Z = Acc + NS * m;     /* 3m z */
  double *restrict E = Z + 3 * m;        /* 3m e */
  double *restrict ZD = E + 3 * m;       /* 3m z' */
  double *restrict ED = ZD + 3 * m;      /* 3m e' */
  double *restrict Tc = ED + 3 * m;      /* 4m sin th, cos th, sin b, cos b */
  double *restrict Lw = Tc + 4 * m;      /* 6m 1/sq_k, y3, eta */
  double *restrict D = Lw + 6 * m;       /* ND m derived constants */
  const double g1 = P->delta[0], g2 = P->delta[1], g3 = P->gamma3 + P->delta[2];
  const double iphi = P->phi > 0 ? 1.0 / P->phi : 0.0;
  derive_consts(m, P->par, D);
  double sdt[3], kd[3], kacc[3] = {0, 0, 0}, xd[3], xdd[3];
  for (idx_t it = 0; it < nsteps; ++it) {
    const double t0 = (double)(step0 + it) * dt;
    for (int k = 0; k < 3; ++k) sdt[k] = sd[k];
    for (int stg = 0; stg < 4; ++stg) {
      const double t = stg == 0 ? t0 : (stg == 3 ? (double)(step0 + it + 1) * dt : t0 + 0.5 * dt);
      const double *Xs = stg == 0 ? S : St;      /* the stage state */
      leader_stage(P, sdt, t, kd, xd, xdd);
      const double ex = exp(-P->decay * t);
      const double smooth = ex + P->floor, cH = P->decay * ex;
      const double Pt = P->p_amp * sin(t);
      stage_z(m, Xs, D, Z, Tc);
      exchange(P, Z, xd, E);
      stage_zdot(m, Xs, D, Tc, E, smooth, Pt, g1, g2, g3, ZD, Lw);
      exchange(P, ZD, xdd, ED);
      const double hn = stg == 2 ? dt : 0.5 * dt;   /* next stage offset */
      stage_final(m, stg, Xs, S, St, Acc, D, Tc, E, ED, Lw, cH, Pt, g1, g2, g3, iphi, hn,
                  dt / 6.0);
      /* the leader's RK4 */
      if (stg == 0) for (int k = 0; k < 3; ++k) kacc[k] = kd[k];
      else if (stg < 3) for (int k = 0; k < 3; ++k) kacc[k] += 2.0 * kd[k];
      if (stg < 3) for (int k = 0; k < 3; ++k) sdt[k] = sd[k] + hn * kd[k];
      else for (int k = 0; k < 3; ++k) sd[k] += dt / 6.0 * (kacc[k] + kd[k]);
    }
  }
  for (idx_t j = 0; j < NS * m; ++j)
    if (!isfinite(S[j])) return 1;
  return 0;
}

/* initial_velocity: matched: u = T eta at t = step0 dt (T = [[x3, 1], [-1, 0]]), from the
 * kinematic law at the state S; the rest of S unchanged. */
void dyn_match(const dyn_problem *P, idx_t step0, double *restrict S, const double *sd,
               double *restrict work) {
  const idx_t m = P->m;
  double *restrict Z = work + 2 * NS * m, *restrict E = Z + 3 * m, *restrict ZD = E + 3 * m;
  double *restrict Tc = ZD + 6 * m, *restrict Lw = Tc + 4 * m, *restrict D = Lw + 6 * m;
  double kd[3], xd[3], xdd[3];
  const double t = (double)step0 * P->dt;
  derive_consts(m, P->par, D);
  leader_stage(P, sd, t, kd, xd, xdd);
  stage_z(m, S, D, Z, Tc);
  exchange(P, Z, xd, E);
  stage_zdot(m, S, D, Tc, E, exp(-P->decay * t) + P->floor, P->p_amp * sin(t), P->delta[0],
             P->delta[1], P->gamma3 + P->delta[2], ZD, Lw);
  for (idx_t j = 0; j < m; ++j) {
    const double X = S[j], Y = S[m + j], sth = Tc[j], cth = Tc[m + j];
    const double x3 = -X * sth + Y * cth, eta1 = Lw[4 * m + j], eta2 = Lw[5 * m + j];
    S[3 * m + j] = x3 * eta1 + eta2;
    S[4 * m + j] = -eta1;
  }
}
