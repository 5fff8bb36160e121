/* Compiled twin of blindgrasp_gym/gi_qp.py: Goldfarb and Idnani's dual active-set method for
 *
 *     minimise 1/2 x'Px + c'x   s.t.   h_l <= G x <= h_u,   x_l <= x <= x_u      (P > 0)
 *
 * given J0 = L^-T (P = L L'). The same steps in the same order as the Python reference
 * gi_qp.solve (its docstring has the method); pure math on plain arrays. J is kept transposed
 * here (row j of JT is column j of J) so that its column rotations run along memory.
 * tests/test_gi_qp.py compares the two, and both with DAQP and PIQP.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#ifdef GI_NUMPY
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#endif

/* The solver is compiled for AVX2 and for the baseline (WIDE_CLONES). */
#include "_wide_clones.h"

#define FEAS_TOL 1e-10
#define DEP_TOL 1e-14

typedef struct {
  Py_buffer b;
  int held;
} Buf;

/* obj's memory as a C-contiguous float64 buffer, writable when asked: a NumPy array that is
 * C-contiguous, aligned, native and float64 directly (nothing held), anything else through the
 * buffer protocol (held: released by the caller). -1 with an error set when refused. */
static int get_buf(PyObject *obj, Buf *buf, int writable) {
  buf->held = 0;
#ifdef GI_NUMPY
  if (PyArray_Check(obj)) {
    PyArrayObject *a = (PyArrayObject *)obj;
    if (PyArray_TYPE(a) == NPY_DOUBLE && PyArray_IS_C_CONTIGUOUS(a) && PyArray_ISALIGNED(a) &&
        PyArray_ISNOTSWAPPED(a) && (!writable || PyArray_ISWRITEABLE(a))) {
      buf->b.buf = PyArray_DATA(a);
      buf->b.len = PyArray_NBYTES(a);
      buf->b.format = "d";
      return 0;
    }
  }
#endif
  if (PyObject_GetBuffer(obj, &buf->b,
                         PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0)
    return -1;
  buf->held = 1;
  if (buf->b.format == NULL || strcmp(buf->b.format, "d") != 0) {
    PyBuffer_Release(&buf->b);
    buf->held = 0;
    PyErr_SetString(PyExc_TypeError, "gi_qp.solve: every array must be float64");
    return -1;
  }
  return 0;
}

static void release(Buf *buf) {
  if (buf->held) PyBuffer_Release(&buf->b);
  buf->held = 0;
}

/* (c, s, rho) with [c s; -s c](a, b) = (rho, 0) */
static void givens(double a, double b, double *c, double *s, double *rho) {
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
static inline double dot(const double *a, const double *b, int n) {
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
static void rotate(double *JT, int n, int j0, int j1, double c, double s) {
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
  for (int j = 0; j < n; j++) d[j] = dot(JT + (size_t)j * n, c, n);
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
        const double s = row < q ? dot(Jj, npv, n) : sg * Jj[row - q];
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
      const double sp = dot(npv, x, n) - beta;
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
          givens(d[j - 1], d[j], &cc, &ss, &rho);
          if (ss == 0.0) continue;
          d[j - 1] = rho;
          d[j] = 0.0;
          rotate(JT, n, j - 1, j, cc, ss);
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
        givens(R[(size_t)j * n + j], R[(size_t)(j + 1) * n + j], &cc, &ss, &rho);
        if (ss == 0.0) continue;
        R[(size_t)j * n + j] = rho;
        R[(size_t)(j + 1) * n + j] = 0.0;
        for (int k = j + 1; k < qa - 1; k++) {
          const double a = R[(size_t)j * n + k], b = R[(size_t)(j + 1) * n + k];
          R[(size_t)j * n + k] = cc * a + ss * b;
          R[(size_t)(j + 1) * n + k] = -ss * a + cc * b;
        }
        rotate(JT, n, j, j + 1, cc, ss);
      }
      for (int j = drop; j < qa; j++) u[j] = u[j + 1];
      u[qa] = 0.0;
      qa--;
    }
  }
}

PyDoc_STRVAR(solve_doc,
             "solve(J0, c, G, h_l, h_u, x_l, x_u, x, max_iter=1000, feas_tol=1e-10)\n--\n\n"
             "Goldfarb-Idnani on plain float64 arrays (gi_qp.solve's twin): J0 (n, n) = L^-T,\n"
             "c (n,), G (q, n) C-ordered, h_l, h_u (q,), x_l, x_u (n,); the solution (or the\n"
             "last iterate) is written into x (n,). Returns (exit code, iterations): 0 solved,\n"
             "1 primal infeasible, 2 iteration limit, 3 a NaN in the input or a non-finite x.");

static PyObject *solve(PyObject *self, PyObject *args) {
  (void)self;
  PyObject *o[8];
  int max_iter = 1000;
  double feas_tol = FEAS_TOL;
  if (!PyArg_ParseTuple(args, "OOOOOOOO|id", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6],
                        &o[7], &max_iter, &feas_tol))
    return NULL;
  Buf b[8];
  int got = 0;
  for (; got < 8; got++)
    if (get_buf(o[got], &b[got], got == 7) < 0) break;
  PyObject *result = NULL;
  if (got < 8) goto done;
  const Py_ssize_t nbytes = b[1].b.len;
  const int n = (int)(nbytes / (Py_ssize_t)sizeof(double));
  if (n < 1 || b[0].b.len != (Py_ssize_t)n * n * (Py_ssize_t)sizeof(double) ||
      b[5].b.len != nbytes || b[6].b.len != nbytes || b[7].b.len != nbytes) {
    PyErr_SetString(PyExc_ValueError,
                    "gi_qp.solve: J0 must be (n, n) and c, x_l, x_u, x (n,) for one n >= 1");
    goto done;
  }
  const Py_ssize_t gq = b[2].b.len / (Py_ssize_t)sizeof(double);
  const int q = (int)(gq / n);
  if ((Py_ssize_t)q * n != gq || b[3].b.len != (Py_ssize_t)q * (Py_ssize_t)sizeof(double) ||
      b[4].b.len != b[3].b.len) {
    PyErr_SetString(PyExc_ValueError,
                    "gi_qp.solve: G must be (q, n) and h_l, h_u (q,) for the n of c");
    goto done;
  }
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
    PyErr_NoMemory();
    goto done;
  }
  double *JT = w, *R = JT + (size_t)n * n, *d = R + (size_t)n * n, *z = d + n, *r = z + n,
         *npv = r + n, *u = npv + n, *v = u + n + 1, *scale = v + nc, *lo = scale + nc,
         *hi = lo + nc, *GT = hi + nc;
  const double *J0 = b[0].b.buf;
  for (int i = 0; i < n; i++)
    for (int j = 0; j < n; j++) JT[(size_t)j * n + i] = J0[(size_t)i * n + j];
  memcpy(lo, b[3].b.buf, sizeof(double) * (size_t)q);
  memcpy(lo + q, b[5].b.buf, sizeof(double) * (size_t)n);
  memcpy(hi, b[4].b.buf, sizeof(double) * (size_t)q);
  memcpy(hi + q, b[6].b.buf, sizeof(double) * (size_t)n);
  int iters = 0;
  const int code = gi_solve(n, q, JT, b[1].b.buf, b[2].b.buf, GT, lo, hi, max_iter, feas_tol,
                            b[7].b.buf, R, d, z, r, u, v, scale, npv, active, is_active, &iters);
  free(w);
  free(active);
  free(is_active);
  result = Py_BuildValue("(ii)", code, iters);
done:
  for (int i = 0; i < got; i++) release(&b[i]);
  return result;
}

static PyMethodDef methods[] = {
    {"solve", solve, METH_VARARGS, solve_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_gi_qp",
    "Goldfarb-Idnani dual active-set QP solver (the compiled twin of gi_qp.solve).", -1,
    methods};

PyMODINIT_FUNC PyInit__gi_qp(void) {
#ifdef GI_NUMPY
  import_array();
#endif
  return PyModule_Create(&module);
}
