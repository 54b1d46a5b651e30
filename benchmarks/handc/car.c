/* Hand-written C baseline for chainsym's benchmark: the kinematic law of Theorem 1
 * (docs/math.md, sections 2-5) for the n = 4 car-like robot of specs/car-like.yaml (rear-wheel
 * drive, front steering), m agents over a CSR graph, fixed-step RK4 with the leader integrated
 * in the same step. The structure mirrors handc/kinematic.c (the paper robot).
 *
 * Structure of arrays: the agent state is S = [X(m) | Y(m) | theta(m) | phi(m) | b1(m) | b2(m)]
 * (chainsym's kinematic state order: q, beta). Per agent the constants l, eps1, eps2.
 * Closed form for n = 4 (c = cos theta, s = sin theta, tp = tan phi):
 *   x = (X, tp/(l c^3), s/c, Y)                                          chained state
 *   f1 = e1 sin b1 + e2 sin b2,  f2 = e1 cos b1,  f3 = e2 cos b2 + e1^2/2 sin b1 cos b1,
 *   f4 = e2^2/2 sin b2 cos b2 + e1 e2 sin b1 cos b2 + e1^3/6 sin^2 b1 cos b1   (transverse f)
 *   z = x . f^{-1} = (x1 - f1, x2 - f2, x3 - f1 x2 - f3 + f1 f2,
 *                     x4 - f1 x3 + f1^2/2 x2 - f4 + f1 f3 - f1^2 f2 / 2)
 *   e_j = sum_i a_ji (z_j - z_i) + b_j (z_j - x_d)
 *   Delta_k = (gamma_k + delta_k) e_k / sqrt(e_k^2 + exp(-c t) + floor)
 *   r = -(e + Delta);  w = M_z^{-1} r = (r1, a, b + f1 a, c + f1 b + f1^2/2 a)
 *            with (a, b, c) = (r2, r3 - z2 r1, r4 - z3 r1)
 *   y = G^{-1} w, G = [g1(f), g2, df/db1, df/db2], g1(f) = (1, 0, f2, f3), g2 = e2:
 *     eliminating y1 and y2 leaves a 2 x 2 system in (y3, y4) (Cramer's rule)
 *   eta = (y1, y2), beta' = (-y3, -y4)
 *   u = T eta: u1 = y1 / c, u2 = l c^3 cos^2 phi (y2 - 3 s tp^2 u1 / (l^2 c^4))
 *            = l c^3 cos^2 phi y2 - 3 s sin^2 phi u1 / (l c)
 *   X' = u1 c, Y' = u1 s, theta' = u1 tp / l, phi' = u2
 * Leader: q_d' = (vd cos th_d, vd sin th_d, vd tan(phi_d)/l_d, w_amp sin t), x_d the same map.
 * model.domain: after every step an agent with |theta| or |phi| outside its bound stops the
 * run (status 2), as chainsym's driver does.
 *
 * Per stage: one agent loop computes z and caches the trigonometry (8 libm calls per agent:
 * sin/cos of theta, phi, b1, b2), one loop does the neighbour sum, one agent loop computes
 * the law and the plant from the cached values and folds the RK4 combination in. Global
 * quantities of a stage (exp(-c t), sin t, the leader) are computed once per stage; 1/l once
 * per call. Built by benchmarks/handc.py:
 *   car-scalar:  -O3 -march=native                 (strict IEEE)
 *   car-simd:    -O3 -march=native -ffast-math -fno-builtin-cos -fopenmp-simd -DHANDC_SIMD
 */
#include <math.h>
#include <stdlib.h>

/* one thread (the agent loops marked `omp simd` in the simd build) */
#if defined(HANDC_SIMD)
#define PRAGMA(x) _Pragma(#x)
#define OMP_FOR_SIMD PRAGMA(omp simd)
#else
#define OMP_FOR_SIMD
#endif
#define OMP_FOR

typedef long long idx_t;

typedef struct {
  idx_t m;
  double dt;
  const idx_t *rowptr;     /* m + 1, rows = receivers */
  const idx_t *col;        /* senders */
  const double *w;         /* a_ji */
  const double *b;         /* pinning weights, m */
  const double *par;       /* 3 x m (SoA): l, eps1, eps2 */
  double decay, floor;     /* smoothing exp(-decay t) + floor */
  double delta[4];         /* bound on |x_d'| */
  double gamma[4];         /* bound on |phi~| */
  double vd, w_amp, l_d;   /* leader: u1 = vd, u2 = w_amp sin t, its wheelbase l_d */
  double th_max, ph_max;   /* model.domain: |theta| <= th_max, |phi| <= ph_max */
} car_problem;

#define NS 6
#define NT 10  /* cached per agent: s, 1/c, tan phi, cos phi, sin b1, cos b1, sin b2, cos b2,
                  1/l (per call), c */

/* Work array: doubles needed for m agents. */
idx_t car_work_size(idx_t m) { return (2 * NS + 4 + 4 + NT) * m + 16; }

static inline void leader_rhs(const car_problem *P, const double *sd, double t, double *kd,
                              double *xd) {
  const double s = sin(sd[2]), c = cos(sd[2]);
  const double tp = tan(sd[3]), tt = tan(sd[2]);
  kd[0] = P->vd * c;
  kd[1] = P->vd * s;
  kd[2] = P->vd * tp / P->l_d;
  kd[3] = P->w_amp * sin(t);
  xd[0] = sd[0];
  xd[1] = tp / P->l_d / (c * c * c);
  xd[2] = tt;
  xd[3] = sd[1];
}

/* Advance nsteps RK4 steps from step index step0. S (6m, SoA) and sd (4) in place.
 * Returns 0, 1 when the state is not finite at the end, 2 when an agent left the domain
 * (the run stops after that step). */
int car_run(const car_problem *P, idx_t step0, idx_t nsteps, double *restrict S,
            double *restrict sd, double *restrict work) {
  const idx_t m = P->m;
  const double dt = P->dt;
  double *restrict St = work;            /* 6m stage state */
  double *restrict acc = St + NS * m;    /* 6m RK4 accumulator */
  double *restrict Z = acc + NS * m;     /* 4m z */
  double *restrict E = Z + 4 * m;        /* 4m e */
  double *restrict Tc = E + 4 * m;       /* NT m cached values */
  const idx_t *restrict rowptr = P->rowptr;
  const idx_t *restrict col = P->col;
  const double *restrict wt = P->w;
  const double *restrict pin = P->b;
  const double *restrict lp = P->par;
  const double *restrict e1p = P->par + m;
  const double *restrict e2p = P->par + 2 * m;
  const double g1 = P->gamma[0] + P->delta[0], g2 = P->gamma[1] + P->delta[1];
  const double g3 = P->gamma[2] + P->delta[2], g4 = P->gamma[3] + P->delta[3];
  int status = 0;
  int outside = 0;

  {
    double sdt[4], kd[4], kacc[4] = {0.0, 0.0, 0.0, 0.0}, xd[4];
    /* per call: 1/l of every agent */
    OMP_FOR_SIMD
    for (idx_t j = 0; j < m; ++j) Tc[8 * m + j] = 1.0 / lp[j];
    for (idx_t it = 0; it < nsteps; ++it) {
      const double t0 = (double)(step0 + it) * dt;
      for (int k = 0; k < 4; ++k) sdt[k] = sd[k];
      if (it == 0) {
        OMP_FOR_SIMD
        for (idx_t j = 0; j < NS * m; ++j) St[j] = S[j];
      }
      for (int stg = 0; stg < 4; ++stg) {
        const double t = stg == 0 ? t0 : (stg == 3 ? (double)(step0 + it + 1) * dt : t0 + 0.5 * dt);
        leader_rhs(P, sdt, t, kd, xd);
        const double smooth = exp(-P->decay * t) + P->floor;
        const double xd1 = xd[0], xd2 = xd[1], xd3 = xd[2], xd4 = xd[3];
        /* z of every agent */
        OMP_FOR_SIMD
        for (idx_t j = 0; j < m; ++j) {
          const double X = St[j], Y = St[m + j], th = St[2 * m + j], ph = St[3 * m + j];
          const double b1 = St[4 * m + j], b2 = St[5 * m + j];
          const double sth = sin(th), cth = cos(th), sph = sin(ph), cph = cos(ph);
          const double sb1 = sin(b1), cb1 = cos(b1), sb2 = sin(b2), cb2 = cos(b2);
          const double il = Tc[8 * m + j], e1 = e1p[j], e2 = e2p[j];
          const double ic = 1.0 / cth, tph = sph / cph;
          const double x1 = X, x2 = tph * il * ic * ic * ic, x3 = sth * ic, x4 = Y;
          const double f1 = e1 * sb1 + e2 * sb2, f2 = e1 * cb1;
          const double f3 = e2 * cb2 + 0.5 * e1 * e1 * sb1 * cb1;
          const double f4 = 0.5 * e2 * e2 * sb2 * cb2 + e1 * e2 * sb1 * cb2
                            + e1 * e1 * e1 / 6.0 * sb1 * sb1 * cb1;
          Tc[j] = sth; Tc[m + j] = ic; Tc[2 * m + j] = tph; Tc[3 * m + j] = cph;
          Tc[4 * m + j] = sb1; Tc[5 * m + j] = cb1; Tc[6 * m + j] = sb2; Tc[7 * m + j] = cb2;
          Tc[9 * m + j] = cth;
          Z[j] = x1 - f1;
          Z[m + j] = x2 - f2;
          Z[2 * m + j] = x3 - f1 * x2 - f3 + f1 * f2;
          Z[3 * m + j] = x4 - f1 * x3 + 0.5 * f1 * f1 * x2 - f4 + f1 * f3 - 0.5 * f1 * f1 * f2;
        }
        /* neighbour sum */
        OMP_FOR
        for (idx_t j = 0; j < m; ++j) {
          const double z1 = Z[j], z2 = Z[m + j], z3 = Z[2 * m + j], z4 = Z[3 * m + j];
          const double bj = pin[j];
          double e1 = bj * (z1 - xd1), e2 = bj * (z2 - xd2), e3 = bj * (z3 - xd3),
                 e4 = bj * (z4 - xd4);
          for (idx_t p = rowptr[j]; p < rowptr[j + 1]; ++p) {
            const idx_t i = col[p];
            const double a = wt[p];
            e1 += a * (z1 - Z[i]);
            e2 += a * (z2 - Z[m + i]);
            e3 += a * (z3 - Z[2 * m + i]);
            e4 += a * (z4 - Z[3 * m + i]);
          }
          E[j] = e1;
          E[m + j] = e2;
          E[2 * m + j] = e3;
          E[3 * m + j] = e4;
        }
        /* the law, the plant, the RK4 combination */
        const double cw = stg == 0 ? 1.0 : (stg == 3 ? 1.0 : 2.0);
        const double hn = stg == 2 ? dt : 0.5 * dt;   /* next stage offset */
        const double h6 = dt / 6.0;
        OMP_FOR_SIMD
        for (idx_t j = 0; j < m; ++j) {
          const double sth = Tc[j], ic = Tc[m + j], tph = Tc[2 * m + j], cph = Tc[3 * m + j];
          const double sb1 = Tc[4 * m + j], cb1 = Tc[5 * m + j], sb2 = Tc[6 * m + j],
                       cb2 = Tc[7 * m + j], il = Tc[8 * m + j], cth = Tc[9 * m + j];
          const double l = lp[j], ep1 = e1p[j], ep2 = e2p[j];
          const double f1 = ep1 * sb1 + ep2 * sb2, f2 = ep1 * cb1;
          const double f3 = ep2 * cb2 + 0.5 * ep1 * ep1 * sb1 * cb1;
          const double z2 = Z[m + j], z3 = Z[2 * m + j];
          const double e1 = E[j], e2 = E[m + j], e3 = E[2 * m + j], e4 = E[3 * m + j];
          const double r1 = -(e1 + g1 * e1 / sqrt(e1 * e1 + smooth));
          const double r2 = -(e2 + g2 * e2 / sqrt(e2 * e2 + smooth));
          const double r3 = -(e3 + g3 * e3 / sqrt(e3 * e3 + smooth));
          const double r4 = -(e4 + g4 * e4 / sqrt(e4 * e4 + smooth));
          /* w = M_z^{-1} r */
          const double a = r2, bb = r3 - z2 * r1, cc = r4 - z3 * r1;
          const double w1 = r1, w2 = a, w3 = bb + f1 * a, w4 = cc + f1 * bb + 0.5 * f1 * f1 * a;
          /* the columns df/db1, df/db2 of G */
          const double d10 = ep1 * cb1, d11 = -ep1 * sb1;
          const double d12 = 0.5 * ep1 * ep1 * (cb1 * cb1 - sb1 * sb1);
          const double d13 = ep1 * ep2 * cb1 * cb2
                             + ep1 * ep1 * ep1 / 6.0 * (2.0 * sb1 * cb1 * cb1 - sb1 * sb1 * sb1);
          const double d20 = ep2 * cb2, d22 = -ep2 * sb2;
          const double d23 = 0.5 * ep2 * ep2 * (cb2 * cb2 - sb2 * sb2) - ep1 * ep2 * sb1 * sb2;
          /* y = G^{-1} w: rows 3 and 4 minus f2, f3 times row 1 */
          const double A = d12 - f2 * d10, B = d22 - f2 * d20;
          const double Cm = d13 - f3 * d10, D = d23 - f3 * d20;
          const double p = w3 - f2 * w1, q = w4 - f3 * w1;
          const double idet = 1.0 / (A * D - B * Cm);
          const double y3 = (p * D - B * q) * idet, y4 = (A * q - Cm * p) * idet;
          const double y1 = w1 - d10 * y3 - d20 * y4, y2 = w2 - d11 * y3;
          /* u = T eta and the plant */
          const double u1 = y1 * ic;
          const double sph = tph * cph;
          const double u2 = l * cth * cth * cth * cph * cph * y2 - 3.0 * sth * sph * sph * u1 * il * ic;
          const double k0 = u1 * cth, k1 = u1 * sth, k2 = u1 * tph * il, k3 = u2;
          const double k4 = -y3, k5 = -y4;
          const double k[NS] = {k0, k1, k2, k3, k4, k5};
          if (stg == 0) {
            for (int r = 0; r < NS; ++r) acc[r * m + j] = k[r];
          } else if (stg < 3) {
            for (int r = 0; r < NS; ++r) acc[r * m + j] += cw * k[r];
          }
          if (stg < 3) {
            for (int r = 0; r < NS; ++r) St[r * m + j] = S[r * m + j] + hn * k[r];
          } else {
            for (int r = 0; r < NS; ++r) {
              S[r * m + j] += h6 * (acc[r * m + j] + k[r]);
              St[r * m + j] = S[r * m + j];
            }
          }
        }
        /* the leader's RK4 */
        if (stg == 0) for (int k = 0; k < 4; ++k) kacc[k] = kd[k];
        else if (stg < 3) for (int k = 0; k < 4; ++k) kacc[k] += cw * kd[k];
        if (stg < 3) for (int k = 0; k < 4; ++k) sdt[k] = sd[k] + hn * kd[k];
        else {
          double nsd[4];
          for (int k = 0; k < 4; ++k) nsd[k] = sd[k] + h6 * (kacc[k] + kd[k]);
          for (int k = 0; k < 4; ++k) sd[k] = nsd[k];
        }
      }
      /* model.domain after the step */
      int out = 0;
      for (idx_t j = 0; j < m; ++j) {
        const double th = S[2 * m + j], ph = S[3 * m + j];
        if (th < -P->th_max || th > P->th_max || ph < -P->ph_max || ph > P->ph_max) {
          out = 1;
          break;
        }
      }
      if (out) { outside = 1; break; }
    }
  }
  if (outside) return 2;
  for (idx_t j = 0; j < NS * m; ++j)
    if (!isfinite(S[j])) { status = 1; break; }
  return status;
}
