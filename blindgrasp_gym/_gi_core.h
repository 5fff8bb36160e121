/* The Goldfarb-Idnani solver's core on plain arrays (the compiled twin of gi_qp.solve), shared
 * by _gi_qp.c (its Python entry point) and _cbf_rows.c (the filter's fused QP pass,
 * qp_pass): one source, so both modules take the same steps in the same order. The includer
 * provides <math.h>, <stdlib.h>, <string.h> and _wide_clones.h. */
#ifndef BLINDGRASP_GI_CORE_H
#define BLINDGRASP_GI_CORE_H

#define FEAS_TOL 1e-10
#define DEP_TOL 1e-14

/* (c, s, rho) with [c s; -s c](a, b) = (rho, 0) */
static void gi_givens(double a, double b, double *c, double *s, double *rho) {
  double r = sqrt(a * a + b * b);
  if (r == 0.0) {
    *c = 1.0;
    *s = 0.0;
    *rho = 0.0;
    return;
  }
  *c = a / r;
  *s = b / r;
  *rho = r;
}

/* a'b with four partial sums (k = 0, 1, 2, 3 mod 4) added at the end: independent chains
 * that strict IEEE order (no -ffast-math) can still pipeline */
static inline double gi_dot(const double *a, const double *b, int n) {
  double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
  int k = 0;
  for (; k + 4 <= n; k += 4) {
    s0 += a[k] * b[k];
    s1 += a[k + 1] * b[k + 1];
    s2 += a[k + 2] * b[k + 2];
    s3 += a[k + 3] * b[k + 3];
  }
  for (; k < n; k++) s0 += a[k] * b[k];
  return (s0 + s1) + (s2 + s3);
}

/* rotate rows j0, j1 of JT (columns of J): a' = c a + s b, b' = -s a + c b */
static void gi_rotate(double *JT, int n, int j0, int j1, double c, double s) {
  double *a = JT + (size_t)j0 * n, *b = JT + (size_t)j1 * n;
  for (int i = 0; i < n; i++) {
    double ai = a[i], bi = b[i];
    a[i] = c * ai + s * bi;
    b[i] = -s * ai + c * bi;
  }
}

/* The solver on plain arrays: JT (n x n, J0 transposed: overwritten), R (n x n, zeroed),
 * work arrays as named. Returns the exit code (0 solved, 1 infeasible, 2 iteration limit,
 * 3 a NaN in the input or a non-finite solution) and
 * the iterations in *iters. x holds the last iterate. */
WIDE_CLONES static int gi_solve(int n, int q, double *JT, const double *c, const double *G,
                                double *GT,
                    const double *lo, const double *hi, int max_iter, double feas_tol,
                    double *x, double *R, double *d, double *z, double *r, double *u,
                    double *v, double *scale, double *npv, int *active, char *is_active,
                    int *iters) {
  const int nc = q + n;
  int it = 0, qa = 0;
  /* GT = G' (n x q), so that G x and the row norms are sums of whole rows of GT (elementwise,
   * along memory) rather than q short dot products */
  for (int k = 0; k < n; k++) {
    double *gk = GT + (size_t)k * q;
    for (int i = 0; i < q; i++) gk[i] = G[(size_t)i * n + k];
  }
  for (int i = 0; i < q; i++) v[i] = 0.0;
  for (int k = 0; k < n; k++) {
    const double *gk = GT + (size_t)k * q;
    for (int i = 0; i < q; i++) v[i] += gk[i] * gk[i];
  }
  for (int i = 0; i < q; i++) {
    const double s = sqrt(v[i]);
    scale[i] = s > 0.0 ? 1.0 / s : 1.0;
  }
  for (int i = q; i < nc; i++) scale[i] = 1.0;
  /* x = -J J' c */
  for (int j = 0; j < n; j++) d[j] = gi_dot(JT + (size_t)j * n, c, n);
  for (int k = 0; k < n; k++) x[k] = 0.0;
  for (int j = 0; j < n; j++) {
    const double *Jj = JT + (size_t)j * n;
    for (int k = 0; k < n; k++) x[k] -= Jj[k] * d[j];
  }
  memset(R, 0, sizeof(double) * (size_t)n * n);
  memset(is_active, 0, (size_t)2 * nc);
  for (;;) {
    /* step 1: the most violated constraint, per unit of its row's norm */
    for (int i = 0; i < q; i++) v[i] = 0.0;
    for (int k = 0; k < n; k++) {
      const double *gk = GT + (size_t)k * q;
      const double xk = x[k];
      for (int i = 0; i < q; i++) v[i] += gk[i] * xk;
    }
    for (int k = 0; k < n; k++) v[q + k] = x[k];
    double worst = -feas_tol;
    int p = -1;
    for (int i = 0; i < nc; i++) {
      for (int side = 0; side < 2; side++) {
        const int k = 2 * i + side;
        if (is_active[k]) continue;
        const double bound = side == 0 ? lo[i] : hi[i];
        if (!isfinite(bound)) {
          if (isnan(bound)) {
            *iters = it;
            return 3;
          }
          continue;
        }
        double s = side == 0 ? v[i] - bound : bound - v[i];
        s *= scale[i];
        if (s != s) { /* a NaN in c, G or x: no answer to give */
          *iters = it;
          return 3;
        }
        if (s < worst) {
          worst = s;
          p = k;
        }
      }
    }
    if (p < 0) {
      *iters = it;
      for (int k = 0; k < n; k++)
        if (!isfinite(x[k])) return 3;
      return 0;
    }
    const int row = p / 2;
    const double sg = p % 2 == 0 ? 1.0 : -1.0;
    const double beta = sg * (p % 2 == 0 ? lo[row] : hi[row]);
    if (row < q) {
      const double *g = G + (size_t)row * n;
      for (int k = 0; k < n; k++) npv[k] = sg * g[k];
    } else {
      for (int k = 0; k < n; k++) npv[k] = 0.0;
      npv[row - q] = sg;
    }
    u[qa] = 0.0;
    for (;;) { /* step 2, until p is added */
      it++;
      if (it > max_iter) {
        *iters = it;
        return 2;
      }
      double zn = 0.0, dd = 0.0;
      for (int j = 0; j < n; j++) {
        const double *Jj = JT + (size_t)j * n;
        const double s = row < q ? gi_dot(Jj, npv, n) : sg * Jj[row - q];
        d[j] = s;
        dd += s * s;
        if (j >= qa) zn += s * s;
      }
      const int full = zn > DEP_TOL * dd;
      for (int k = 0; k < n; k++) z[k] = 0.0;
      for (int j = qa; j < n; j++) {
        const double *Jj = JT + (size_t)j * n;
        const double dj = d[j];
        for (int k = 0; k < n; k++) z[k] += Jj[k] * dj;
      }
      for (int i = qa - 1; i >= 0; i--) { /* r = R^-1 d1 */
        double acc = d[i];
        for (int j = i + 1; j < qa; j++) acc -= R[(size_t)i * n + j] * r[j];
        r[i] = acc / R[(size_t)i * n + i];
      }
      double t1 = INFINITY;
      int drop = -1;
      for (int j = 0; j < qa; j++) {
        if (r[j] > 0.0) {
          const double tj = u[j] / r[j];
          if (tj < t1) {
            t1 = tj;
            drop = j;
          }
        }
      }
      const double sp = gi_dot(npv, x, n) - beta;
      const double t2 = full ? -sp / zn : INFINITY;
      const double t = t1 < t2 ? t1 : t2;
      if (isinf(t)) {
        *iters = it;
        return 1;
      }
      if (full)
        for (int k = 0; k < n; k++) x[k] += t * z[k];
      for (int j = 0; j < qa; j++) u[j] -= t * r[j];
      u[qa] += t;
      if (full && t2 <= t1) { /* a full step: add p */
        for (int j = n - 1; j > qa; j--) {
          double cc, ss, rho;
          gi_givens(d[j - 1], d[j], &cc, &ss, &rho);
          if (ss == 0.0) continue;
          d[j - 1] = rho;
          d[j] = 0.0;
          gi_rotate(JT, n, j - 1, j, cc, ss);
        }
        for (int i = 0; i <= qa; i++) R[(size_t)i * n + qa] = d[i];
        active[qa] = p;
        is_active[p] = 1;
        qa++;
        break;
      }
      /* a partial step: drop one, try p again */
      is_active[active[drop]] = 0;
      for (int j = drop; j < qa - 1; j++) {
        for (int i = 0; i < n; i++) R[(size_t)i * n + j] = R[(size_t)i * n + j + 1];
        active[j] = active[j + 1];
      }
      for (int i = 0; i < n; i++) R[(size_t)i * n + qa - 1] = 0.0;
      for (int j = drop; j < qa - 1; j++) {
        double cc, ss, rho;
        gi_givens(R[(size_t)j * n + j], R[(size_t)(j + 1) * n + j], &cc, &ss, &rho);
        if (ss == 0.0) continue;
        R[(size_t)j * n + j] = rho;
        R[(size_t)(j + 1) * n + j] = 0.0;
        for (int k = j + 1; k < qa - 1; k++) {
          const double a = R[(size_t)j * n + k], b = R[(size_t)(j + 1) * n + k];
          R[(size_t)j * n + k] = cc * a + ss * b;
          R[(size_t)(j + 1) * n + k] = -ss * a + cc * b;
        }
        gi_rotate(JT, n, j, j + 1, cc, ss);
      }
      for (int j = drop; j < qa; j++) u[j] = u[j + 1];
      u[qa] = 0.0;
      qa--;
    }
  }
}

/* One solve from J0 = L^-T (n x n, C-ordered, not written): the work arrays allocated here,
 * the constraint bounds laid out as gi_solve takes them (rows, then the box). Returns
 * gi_solve's exit code with the iterations in *iters, or -1 when out of memory. */
static int gi_run(int n, int q, const double *J0, const double *c, const double *G,
                  const double *h_l, const double *h_u, const double *x_l, const double *x_u,
                  int max_iter, double feas_tol, double *x, int *iters) {
  const int nc = q + n;
  /* one block: JT, R (n*n each), d, z, r, npv (n each), u (n + 1), v, scale, lo, hi (nc each),
   * GT (q*n) */
  double *w = malloc(sizeof(double) * ((size_t)2 * n * n + 5 * (size_t)n + 1 + 4 * (size_t)nc +
                                       (size_t)q * n));
  int *active = malloc(sizeof(int) * ((size_t)n + 1));
  char *is_active = malloc((size_t)2 * nc);
  if (!w || !active || !is_active) {
    free(w);
    free(active);
    free(is_active);
    return -1;
  }
  double *JT = w, *R = JT + (size_t)n * n, *d = R + (size_t)n * n, *z = d + n, *r = z + n,
         *npv = r + n, *u = npv + n, *v = u + n + 1, *scale = v + nc, *lo = scale + nc,
         *hi = lo + nc, *GT = hi + nc;
  for (int i = 0; i < n; i++)
    for (int j = 0; j < n; j++) JT[(size_t)j * n + i] = J0[(size_t)i * n + j];
  memcpy(lo, h_l, sizeof(double) * (size_t)q);
  memcpy(lo + q, x_l, sizeof(double) * (size_t)n);
  memcpy(hi, h_u, sizeof(double) * (size_t)q);
  memcpy(hi + q, x_u, sizeof(double) * (size_t)n);
  const int code = gi_solve(n, q, JT, c, G, GT, lo, hi, max_iter, feas_tol, x, R, d, z, r, u, v,
                            scale, npv, active, is_active, iters);
  free(w);
  free(active);
  free(is_active);
  return code;
}

#endif /* BLINDGRASP_GI_CORE_H */
