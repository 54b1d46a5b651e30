/* Hand-written C baseline for chainsym's benchmark: the kinematic law of Theorem 1
 * (docs/math.md, sections 2-5, 8) for the n = 3 wheeled robot with slip, m agents over a CSR
 * graph, fixed-step RK4 with the leader integrated in the same step.
 *
 * Structure of arrays: the agent state is S = [X(m) | Y(m) | theta(m) | beta(m)].
 * Closed form for n = 3:
 *   x = (-th, X cos th + Y sin th, -X sin th + Y cos th)       chained state
 *   f = (eps sin b, eps cos b, eps^2/2 sin b cos b)            transverse function (eq. 40)
 *   z = x . f^{-1} = (x1 - f1, x2 - f2, x3 - f3 + f1 f2 - x2 f1)
 *   e_j = sum_i a_ji (z_j - z_i) + b_j (z_j - x_d)
 *   Delta_k = (gamma_k + delta_k) e_k / sqrt(e_k^2 + exp(-c t) + floor), gamma = (0, 0, |P|max)
 *   w = M_z^{-1} (-(e + Delta)) = (r1, r2, r3 - z2 r1 + f1 r2)
 *   y = G^{-1} w:  y3 = -(2/eps^2)(w3 - f2 w1), y1 = w1 - f2 y3, y2 = w2 + f1 y3  (det G = -eps^2/2)
 *   eta = (y1, y2), beta' = -y3,  u = T eta = (x3 eta1 + eta2, -eta1)
 *   X' = u1 cos th + P sin th, Y' = u1 sin th - P cos th, th' = u2,  P = Pamp sin t
 * Leader: q_d' = (v_d cos th_d, v_d sin th_d, w_amp cos(w_freq t)), x_d the same transform.
 *
 * Per stage: one agent loop computes z and caches sin/cos of theta and beta, one loop does
 * the neighbour sum, one agent loop computes the law and the plant (reusing the cached
 * trigonometry) and folds the RK4 combination in. Global quantities of a stage (exp(-c t),
 * sin t, the leader) are computed once per stage, not per agent. Built by benchmarks/handc.py:
 *   scalar:  -O3 -march=native                          (strict IEEE, no OpenMP)
 *   simd:    -O3 -march=native -ffast-math -fno-builtin-cos -fopenmp-simd -DHANDC_SIMD
 *            (agent loops marked `omp simd`; glibc's libmvec provides vector sin/cos;
 *            -fno-builtin-cos stops gcc from merging sin and cos into sincos, which has no
 *            vector variant and would block the vectorisation of the z loop)
 *   omp:     the simd flags + -fopenmp                   (one parallel region per call)
 *   scalar-recompute: scalar + -DHANDC_RECOMPUTE (diagnostic: the law loop recomputes the
 *            trigonometry instead of reusing it, as chainsym's separate pre/mid functions must)
 */
#include <math.h>
#include <stdlib.h>

#if defined(_OPENMP)
#include <omp.h>
#define PRAGMA(x) _Pragma(#x)
#define OMP_FOR_SIMD PRAGMA(omp for simd schedule(static))
#define OMP_FOR PRAGMA(omp for schedule(static))
#elif defined(HANDC_SIMD)
#define PRAGMA(x) _Pragma(#x)
#define OMP_FOR_SIMD PRAGMA(omp simd)
#define OMP_FOR
#else
#define OMP_FOR_SIMD
#define OMP_FOR
#endif

typedef long long idx_t;

typedef struct {
  idx_t m;
  double dt;
  const idx_t *rowptr;     /* m + 1, rows = receivers */
  const idx_t *col;        /* senders */
  const double *w;         /* a_ji */
  const double *b;         /* pinning weights, m */
  const double *eps;       /* per agent, m */
  double decay, floor;     /* smoothing exp(-decay t) + floor */
  double delta[3];         /* bound on |x_d'| */
  double gamma3;           /* bound on |P| (gamma = (0, 0, gamma3)) */
  double p_amp;            /* P = p_amp sin t */
  double vd, w_amp, w_freq;/* leader: u1 = vd, u2 = w_amp cos(w_freq t) */
  int threads;
} kin_problem;

/* Work array: doubles needed for m agents. */
idx_t kin_work_size(idx_t m) { return 18 * m + 16; }

static inline void leader_rhs(const kin_problem *P, const double *sd, double t, double *kd,
                              double *xd) {
  const double s = sin(sd[2]), c = cos(sd[2]);
  kd[0] = P->vd * c;
  kd[1] = P->vd * s;
  kd[2] = P->w_amp * cos(P->w_freq * t);
  xd[0] = -sd[2];
  xd[1] = sd[0] * c + sd[1] * s;
  xd[2] = -sd[0] * s + sd[1] * c;
}

/* Advance nsteps RK4 steps from step index step0. S (4m, SoA) and sd (3) in place.
 * Returns 0, or 1 when the state is not finite at the end. */
int kin_run(const kin_problem *P, idx_t step0, idx_t nsteps, double *restrict S,
            double *restrict sd, double *restrict work) {
  const idx_t m = P->m;
  const double dt = P->dt;
  double *restrict St = work;            /* 4m stage state */
  double *restrict acc = St + 4 * m;     /* 4m RK4 accumulator */
  double *restrict Z = acc + 4 * m;      /* 3m z */
  double *restrict E = Z + 3 * m;        /* 3m e */
  double *restrict Tc = E + 3 * m;       /* 4m cached sin th, cos th, sin b, cos b */
  const idx_t *restrict rowptr = P->rowptr;
  const idx_t *restrict col = P->col;
  const double *restrict wt = P->w;
  const double *restrict pin = P->b;
  const double *restrict eps = P->eps;
  const double g1 = P->delta[0], g2 = P->delta[1], g3 = P->gamma3 + P->delta[2];
  int status = 0;

#if defined(_OPENMP)
#pragma omp parallel num_threads(P->threads > 0 ? P->threads : 1)
#endif
  {
    double sdt[3], kd[3], kacc[3], xd[3];
    for (idx_t it = 0; it < nsteps; ++it) {
      const double t0 = (double)(step0 + it) * dt;
      for (int k = 0; k < 3; ++k) sdt[k] = sd[k];
      if (it == 0) {
        OMP_FOR_SIMD
        for (idx_t j = 0; j < 4 * m; ++j) St[j] = S[j];
      }
      for (int stg = 0; stg < 4; ++stg) {
        const double t = stg == 0 ? t0 : (stg == 3 ? (double)(step0 + it + 1) * dt : t0 + 0.5 * dt);
        /* the leader and the stage's global quantities (every thread computes them) */
        leader_rhs(P, sdt, t, kd, xd);
        const double smooth = exp(-P->decay * t) + P->floor;
        const double Pt = P->p_amp * sin(t);
        const double xd1 = xd[0], xd2 = xd[1], xd3 = xd[2];
        /* z of every agent */
        OMP_FOR_SIMD
        for (idx_t j = 0; j < m; ++j) {
          const double X = St[j], Y = St[m + j], th = St[2 * m + j], be = St[3 * m + j];
          const double sth = sin(th), cth = cos(th), sb = sin(be), cb = cos(be);
          const double ep = eps[j];
          const double x1 = -th, x2 = X * cth + Y * sth, x3 = -X * sth + Y * cth;
          const double f1 = ep * sb, f2 = ep * cb, f3 = 0.5 * ep * ep * sb * cb;
          Tc[j] = sth; Tc[m + j] = cth; Tc[2 * m + j] = sb; Tc[3 * m + j] = cb;
          Z[j] = x1 - f1;
          Z[m + j] = x2 - f2;
          Z[2 * m + j] = x3 - f3 + f1 * f2 - x2 * f1;
        }
        /* neighbour sum */
        OMP_FOR
        for (idx_t j = 0; j < m; ++j) {
          const double z1 = Z[j], z2 = Z[m + j], z3 = Z[2 * m + j], bj = pin[j];
          double e1 = bj * (z1 - xd1), e2 = bj * (z2 - xd2), e3 = bj * (z3 - xd3);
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
        /* the law, the plant, the RK4 combination */
        const double cw = stg == 0 ? 1.0 : (stg == 3 ? 1.0 : 2.0);
        const double hn = stg == 2 ? dt : 0.5 * dt;   /* next stage offset */
        const double h6 = dt / 6.0;
        OMP_FOR_SIMD
        for (idx_t j = 0; j < m; ++j) {
          const double X = St[j], Y = St[m + j];
#ifdef HANDC_RECOMPUTE   /* diagnostic variant: recompute the trigonometry as chainsym's mid does */
          const double sth = sin(St[2 * m + j]), cth = cos(St[2 * m + j]);
          const double sb = sin(St[3 * m + j]), cb = cos(St[3 * m + j]);
#else
          const double sth = Tc[j], cth = Tc[m + j], sb = Tc[2 * m + j], cb = Tc[3 * m + j];
#endif
          const double ep = eps[j];
          const double x3 = -X * sth + Y * cth;
          const double f1 = ep * sb, f2 = ep * cb;
          const double z2 = Z[m + j];
          const double e1 = E[j], e2 = E[m + j], e3 = E[2 * m + j];
          const double r1 = -(e1 + g1 * e1 / sqrt(e1 * e1 + smooth));
          const double r2 = -(e2 + g2 * e2 / sqrt(e2 * e2 + smooth));
          const double r3 = -(e3 + g3 * e3 / sqrt(e3 * e3 + smooth));
          const double w3 = r3 - z2 * r1 + f1 * r2;
          const double y3 = -2.0 / (ep * ep) * (w3 - f2 * r1);
          const double eta1 = r1 - f2 * y3, eta2 = r2 + f1 * y3;
          const double u1 = x3 * eta1 + eta2, u2 = -eta1;
          const double k0 = u1 * cth + Pt * sth, k1 = u1 * sth - Pt * cth, k2 = u2, k3 = -y3;
          if (stg == 0) {
            acc[j] = k0; acc[m + j] = k1; acc[2 * m + j] = k2; acc[3 * m + j] = k3;
          } else if (stg < 3) {
            acc[j] += cw * k0; acc[m + j] += cw * k1; acc[2 * m + j] += cw * k2;
            acc[3 * m + j] += cw * k3;
          }
          if (stg < 3) {
            St[j] = S[j] + hn * k0;
            St[m + j] = S[m + j] + hn * k1;
            St[2 * m + j] = S[2 * m + j] + hn * k2;
            St[3 * m + j] = S[3 * m + j] + hn * k3;
          } else {
            S[j] += h6 * (acc[j] + k0);
            S[m + j] += h6 * (acc[m + j] + k1);
            S[2 * m + j] += h6 * (acc[2 * m + j] + k2);
            S[3 * m + j] += h6 * (acc[3 * m + j] + k3);
            St[j] = S[j]; St[m + j] = S[m + j]; St[2 * m + j] = S[2 * m + j];
            St[3 * m + j] = S[3 * m + j];
          }
        }
        /* the leader's RK4 (private copy per thread; all threads agree) */
        if (stg == 0) for (int k = 0; k < 3; ++k) kacc[k] = kd[k];
        else if (stg < 3) for (int k = 0; k < 3; ++k) kacc[k] += cw * kd[k];
        if (stg < 3) for (int k = 0; k < 3; ++k) sdt[k] = sd[k] + hn * kd[k];
        else {
          double nsd[3];
          for (int k = 0; k < 3; ++k) nsd[k] = sd[k] + h6 * (kacc[k] + kd[k]);
#if defined(_OPENMP)
#pragma omp barrier
#pragma omp single
#endif
          for (int k = 0; k < 3; ++k) sd[k] = nsd[k];
        }
      }
    }
  }
  for (idx_t j = 0; j < 4 * m; ++j)
    if (!isfinite(S[j])) { status = 1; break; }
  return status;
}
