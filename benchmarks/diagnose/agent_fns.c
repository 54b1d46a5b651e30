/* Hand-written per-agent stage functions with chainsym's CasADi calling convention
 * (arg = s[4], e[3], ed[3], t, c[12], g[5]; res[0]), for benchmarks/diagnose.py: swapped into
 * chainsym's own driver (driver.c) in place of the generated pre_kin / mid_kin, they separate
 * what the generated arithmetic costs from what the driver structure costs.
 *   pre_min / mid_min:    the same math with the fewest libm calls (sincos of theta and beta;
 *                         sin 2b = 2 sin b cos b), but exp(-c t) and sin t still per agent
 *   mid_hoist:            mid_min with exp(-c t) + floor and P(t) computed once per stage
 *                         time (a cache keyed by t stands in for stage-level globals)
 */
#include <math.h>

typedef long long ci;
#define GAMMA3 0.2
#define PAMP 0.2

int pre_min(const double **arg, double **res, ci *iw, double *w, int mem) {
  const double *s = arg[0], *c = arg[4];
  const double X = s[0], Y = s[1], th = s[2], be = s[3], ep = c[4];
  const double sth = sin(th), cth = cos(th), sb = sin(be), cb = cos(be);
  const double x2 = X * cth + Y * sth, x3 = -X * sth + Y * cth;
  const double f1 = ep * sb, f2 = ep * cb, f3 = 0.5 * ep * ep * sb * cb;
  double *z = res[0];
  z[0] = -th - f1;
  z[1] = x2 - f2;
  z[2] = x3 - f3 + f1 * f2 - x2 * f1;
  return 0;
}

static inline int mid_body(const double **arg, double **res, double smooth, double Pt) {
  const double *s = arg[0], *e = arg[1], *c = arg[4], *g = arg[5];
  const double X = s[0], Y = s[1], th = s[2], be = s[3], ep = c[4];
  const double sth = sin(th), cth = cos(th), sb = sin(be), cb = cos(be);
  const double x2 = X * cth + Y * sth, x3 = -X * sth + Y * cth;
  const double f1 = ep * sb, f2 = ep * cb, z2 = x2 - f2;
  const double e1 = e[0], e2 = e[1], e3 = e[2];
  const double g1 = g[2], g2 = g[3], g3 = GAMMA3 + g[4];
  const double r1 = -(e1 + g1 * e1 / sqrt(e1 * e1 + smooth));
  const double r2 = -(e2 + g2 * e2 / sqrt(e2 * e2 + smooth));
  const double r3 = -(e3 + g3 * e3 / sqrt(e3 * e3 + smooth));
  const double y3 = -2.0 / (ep * ep) * (r3 - z2 * r1 + f1 * r2 - f2 * r1);
  const double eta1 = r1 - f2 * y3, eta2 = r2 + f1 * y3;
  const double u1 = x3 * eta1 + eta2;
  double *k = res[0];
  k[0] = u1 * cth + Pt * sth;
  k[1] = u1 * sth - Pt * cth;
  k[2] = -eta1;
  k[3] = -y3;
  return 0;
}

int mid_min(const double **arg, double **res, ci *iw, double *w, int mem) {
  const double t = arg[3][0], *g = arg[5];
  return mid_body(arg, res, exp(-g[0] * t) + g[1], PAMP * sin(t));
}

int mid_hoist(const double **arg, double **res, ci *iw, double *w, int mem) {
  static double last_t = NAN, smooth = 0.0, Pt = 0.0;
  const double t = arg[3][0], *g = arg[5];
  if (t != last_t) {
    last_t = t;
    smooth = exp(-g[0] * t) + g[1];
    Pt = PAMP * sin(t);
  }
  return mid_body(arg, res, smooth, Pt);
}

/* size query in CasADi's convention: (sz_arg, sz_res, sz_iw, sz_w) */
int agent_work(ci *a, ci *r, ci *iw, ci *w) { *a = 6; *r = 1; *iw = 0; *w = 0; return 0; }
