/* Compiled constraint rows of the chapter-6 safety filter (blind model), pure math on arrays.
 *
 * The same computation as the Python reference GraspConstraintFilter.constraints with
 * grasp_dynamics (blindgrasp_gym/wrappers/safety_filter.py, grasp_model.py): the blind object
 * model of section 6.4.2, the affine maps f_c = F u + f0 (6.79), qdd = Q u + q0 (6.86),
 * object accelerations X u + x0 (3.5), and the rows of (6.101): no slip (6.81), joint limits
 * (6.82)-(6.88), contact location on the fingertip (6.89)-(6.98) for a locally flat object
 * (6.106). MuJoCo is not touched here: the caller passes the nominal hand's Jacobians, mass
 * matrix inverse and Coriolis torque. blindgrasp_gym/wrappers/cbf_rows.py documents the
 * arguments; tests/test_safety_filter.py checks both paths agree.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* Built with NumPy's headers (setup.py defines CBF_NUMPY when NumPy is there at build time),
 * a NumPy array argument is read through NumPy's public C API (its data pointer, type and
 * flags) instead of the buffer protocol, whose export and release of each of the ~80 arrays a
 * filter step passes cost ~0.15 us apiece; any other object, or an array the fast test turns
 * down, goes through the buffer protocol as before (the same checks, the same errors). */
#ifdef CBF_NUMPY
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#endif

/* The rows kernel is compiled for AVX2 and for the baseline (WIDE_CLONES). */
#include "_wide_clones.h"
/* The QP solver of the fused pass (qp_pass): the same source as _gi_qp.c's. */
#include "_gi_core.h"

#define MAXN 4   /* grasping fingers */
#define MAXM 16  /* joints */
#define MAXLS 8  /* friction-pyramid faces */
#define MAXC (3 * MAXN)
#define PI 3.14159265358979323846

typedef struct {
  Py_buffer b;
  int held;
} Buf;

/* obj's memory as a C-contiguous buffer (buf->b.buf, .len in bytes, .format), writable when
 * asked: a NumPy array of float64 (kind 'd') or bool (kind '?') that is C-contiguous,
 * aligned, in native byte order (and writeable when asked) directly, with nothing held
 * (buf->held = 0); anything else by PyObject_GetBuffer (buf->held = 1: the caller releases
 * it). -1 with the buffer protocol's error set when it refuses. The caller checks the format
 * and length either way. */
static int get_any(PyObject *obj, Buf *buf, char kind, int writable) {
  buf->held = 0;
#ifdef CBF_NUMPY
  if (PyArray_Check(obj)) {
    PyArrayObject *a = (PyArrayObject *)obj;
    const int type = PyArray_TYPE(a);
    if ((kind == 'd' ? type == NPY_DOUBLE : type == NPY_BOOL) && PyArray_IS_C_CONTIGUOUS(a) &&
        PyArray_ISALIGNED(a) && PyArray_ISNOTSWAPPED(a) && (!writable || PyArray_ISWRITEABLE(a))) {
      buf->b.buf = PyArray_DATA(a);
      buf->b.len = PyArray_NBYTES(a);
      buf->b.format = kind == 'd' ? "d" : "?";
      return 0;
    }
  }
#else
  (void)kind;
#endif
  if (PyObject_GetBuffer(obj, &buf->b,
                         PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0)
    return -1;
  buf->held = 1;
  return 0;
}

static void release(Buf *buf) {
  if (buf->held) PyBuffer_Release(&buf->b);
  buf->held = 0;
}

static int get_buf(PyObject *obj, Buf *buf, Py_ssize_t len, const char *name, int writable) {
  if (get_any(obj, buf, 'd', writable) < 0) return -1;
  if (buf->b.format == NULL || strcmp(buf->b.format, "d") != 0 || buf->b.len != 8 * len) {
    PyErr_Format(PyExc_ValueError, "%s: expected a C-contiguous float64 array of %zd items "
                 "(got %zd bytes)", name, len, buf->b.len);
    return -1;
  }
  return 0;
}

static int get_bool(PyObject *obj, Buf *buf, Py_ssize_t len, const char *name, int writable);

/* Whether every entry is finite (isfinite: the exponent bits not all ones), as an OR over the
 * entries' bits, which the compiler vectorises (a loop that stops at the first non-finite
 * entry does not). */
static int all_finite(const double *x, Py_ssize_t len) {
  uint64_t bad = 0;
  for (Py_ssize_t k = 0; k < len; k++) {
    uint64_t u;
    memcpy(&u, x + k, sizeof(u));
    bad |= (uint64_t)((u & 0x7ff0000000000000ULL) == 0x7ff0000000000000ULL);
  }
  return bad == 0;
}

#include "_vec3.h"      /* cross, dot3, unit_rate, virtual_frame */

/* out[r] = sum_j A[r * stride + j] x[j] (r < rows <= MAXC), each sum taken over j = 0..m-1 in
 * order from 0.0 as a plain loop would, the rows side by side (independent sums, so the
 * compiler may vectorise across them without changing a bit). Every product below is written
 * this way: the same additions in the same order per entry, several entries at once. */
static void matvec_s(const double *A, int rows, int stride, int m, const double *x, double *out) {
  double acc[MAXC];
  for (int r = 0; r < rows; r++) acc[r] = 0.0;
  for (int j = 0; j < m; j++) {
    const double xj = x[j];
    for (int r = 0; r < rows; r++) acc[r] += A[r * stride + j] * xj;
  }
  for (int r = 0; r < rows; r++) out[r] = acc[r];
}

static void matvec(const double *A, int rows, int m, const double *x, double *out) {
  matvec_s(A, rows, m, m, x, out);
}

/* Solve B X = Y in place (B n x n, Y n x k, row-major) by Gaussian elimination with partial
 * pivoting; returns -1 when B is singular. */
static int solve_dense(double *B, int n, double *Y, int k) {
  for (int c = 0; c < n; c++) {
    int piv = c;
    for (int r = c + 1; r < n; r++)
      if (fabs(B[r * n + c]) > fabs(B[piv * n + c])) piv = r;
    if (!(fabs(B[piv * n + c]) > 0.0) || !isfinite(B[piv * n + c])) return -1;
    if (piv != c) {
      for (int j = 0; j < n; j++) {
        double t = B[c * n + j];
        B[c * n + j] = B[piv * n + j];
        B[piv * n + j] = t;
      }
      for (int j = 0; j < k; j++) {
        double t = Y[c * k + j];
        Y[c * k + j] = Y[piv * k + j];
        Y[piv * k + j] = t;
      }
    }
    for (int r = c + 1; r < n; r++) {
      double f = B[r * n + c] / B[c * n + c];
      if (f == 0.0) continue;
      for (int j = c; j < n; j++) B[r * n + j] -= f * B[c * n + j];
      for (int j = 0; j < k; j++) Y[r * k + j] -= f * Y[c * k + j];
    }
  }
  for (int c = n - 1; c >= 0; c--) {
    double *yc = Y + c * k;   /* each entry: Y[c][j] - sum over i = c+1.. in order, then / */
    for (int i = c + 1; i < n; i++) {
      const double f = B[c * n + i], *yi = Y + i * k;
      for (int j = 0; j < k; j++) yc[j] -= f * yi[j];
    }
    const double d = B[c * n + c];
    for (int j = 0; j < k; j++) yc[j] /= d;
  }
  return 0;
}

/* phi(v): section 6.5.1 coordinates where a plane with outward normal v meets the hemisphere. */
static void phi(double x, double y, double z, double *a, double *b) {
  double n = sqrt(x * x + y * y + z * z);
  *a = asin(fmax(-1.0, fmin(1.0, -y / n)));
  *b = atan2(z, x);
}

/* Flat-object contact-coordinate rates, the flat case of (6.93)-(6.96): xi' (2), D (2x3), c (2)
 * with xi'' = D (w_o' - w_f') + c; R row-major R_pf, n_o the object's outward normal. */
static void flat_contact_rates(const double *R, const double *n, const double *wo,
                               const double *wf, double xid[2], double D[6], double c[2]) {
  double wr[3] = {wo[0] - wf[0], wo[1] - wf[1], wo[2] - wf[2]};
#define RT(a, out)                                                   \
  do {                                                               \
    for (int k_ = 0; k_ < 3; k_++)                                   \
      (out)[k_] = R[k_] * (a)[0] + R[3 + k_] * (a)[1] + R[6 + k_] * (a)[2]; \
  } while (0)
  double v[3], t[3], dv[3], t2[3], a1[3], a2[3], dd[3], drift[3];
  RT(n, v);
  cross(wr, n, t);
  RT(t, dv);
  cross(wo, n, t2);
  cross(wr, t2, a1);
  cross(wf, t, a2);
  for (int k = 0; k < 3; k++) dd[k] = a1[k] - a2[k];
  RT(dd, drift);
#undef RT
  double x = v[0], y = v[1], z = v[2];
  double nv = sqrt(x * x + y * y + z * z);
  double uy = y / nv;
  double cc = sqrt(fmax(1e-12, 1.0 - uy * uy));
  double k = -1.0 / (cc * nv);
  double ja[3] = {-uy * x / nv * k, (1.0 - uy * uy) * k, -uy * z / nv * k};
  double rxz = x * x + z * z;
  double jb[3] = {-z / rxz, 0.0, x / rxz};
  const double *jr[2] = {ja, jb};
  for (int row = 0; row < 2; row++) {
    const double *j = jr[row];
    double r[3];
    for (int a = 0; a < 3; a++) r[a] = R[3 * a] * j[0] + R[3 * a + 1] * j[1] + R[3 * a + 2] * j[2];
    cross(n, r, D + 3 * row);
  }
  double dn = sqrt(dot3(dv, dv)), sa = 0.0, sb = 0.0;
  if (!(dn < 1e-12)) {
    double h = 1e-4 / dn, p0a, p0b, ppa, ppb, pma, pmb;
    phi(x, y, z, &p0a, &p0b);
    phi(x + h * dv[0], y + h * dv[1], z + h * dv[2], &ppa, &ppb);
    phi(x - h * dv[0], y - h * dv[1], z - h * dv[2], &pma, &pmb);
    sa = (ppa - 2 * p0a + pma) / (h * h);
    sb = (ppb - 2 * p0b + pmb) / (h * h);
  }
  xid[0] = dot3(ja, dv);
  xid[1] = dot3(jb, dv);
  c[0] = dot3(ja, drift) + sa;
  c[1] = dot3(jb, drift) + sb;
}

/* Extended class-K functions: kind 0 linear k h, kind 1 cubic k h^3. */
/* Turn a contact frame's tangents t1, t2 about its normal so that an edge of the l_s-sided
 * pyramid (at pi/l_s from t1 in the frame as built) lies along the tangential part of the force
 * f: with (a, b) = (f.t1, f.t2) = r (cos psi, sin psi), the frame turns by phi = psi - pi/l_s,
 * (c0, s0) = (cos, sin)(pi/l_s). No turn when f's tangential part is not finite or r^2 is not
 * above 1e-290. The
 * operations of friction.aligned_frames, in its order (the same bits). */
static void align_tangents(double *t1, double *t2, const double *f, double c0, double s0) {
  const double a = (f[0] * t1[0] + f[1] * t1[1]) + f[2] * t1[2];
  const double b = (f[0] * t2[0] + f[1] * t2[1]) + f[2] * t2[2];
  const double r2 = a * a + b * b;
  /* (below 1e-290 the squares lose their precision to underflow: such a force has no
   * direction worth turning to) */
  if (!(r2 > 1e-290 && isfinite(r2))) return;
  const double r = sqrt(r2), cp = a / r, sp = b / r;
  const double c = cp * c0 + sp * s0, s = sp * c0 - cp * s0;
  for (int k = 0; k < 3; k++) {
    const double u = t1[k], v = t2[k];
    t1[k] = c * u + s * v;
    t2[k] = c * v - s * u;
  }
}

static double alpha(int kind, double k, double h) { return kind ? k * h * h * h : k * h; }
static double alpha_d(int kind, double k, double h) { return kind ? 3 * k * h * h : k; }

PyDoc_STRVAR(cbf_rows_doc,
"cbf_rows(n, m, ls, order, nsite, row_major, obs_q, obs_qd, touch, loc, normals, xi,\n"
"         site_xpos, site_xmat, sites, Jp, Jr, dJp, dJr, Minv, bias, gravity_torque, Lambda,\n"
"         params, q_min, q_max, At, b, H, Bv[, touched[, forces, turn[, tip_forces,\n"
"         moment]]]) -> int\n\n"
"Fill At (A itself, rows x m, when row_major, else m x rows: the transpose of A), b, H, Bv\n"
"(rows) of the safety filter's constraints\n"
"A u >= b. Returns 0, or 1 when the blind model's B matrix (6.78) is singular, 2 when A or b\n"
"holds a non-finite value (the caller then falls back). The optional touched (a bool array of\n"
"n) gets touch > 0.5, which fingers the rows take as touching, first of all. With forces (3 n,\n"
"the touched forces) and turn (cos, sin of pi / ls), each contact's pyramid is turned about\n"
"its normal so that an edge lies along its force's tangential part (FilterSettings\n"
"pyramid_align). params[18:21] is the blind model's external moment about the virtual\n"
"frame (N m, FilterSettings moment_observer_s), added to w_e of (3.5). With tip_forces (3 n,\n"
"the measured forces of the fingertips on the object) moment (4) gets -sum_i (p_c,i - p_o) x\n"
"f_i, the moment those forces put on the object about the virtual frame, negated, and 1 where\n"
"every finger touches with a non-zero force (else 0). See\n"
"blindgrasp_gym/wrappers/cbf_rows.py for the arguments.");

#define NARG 24
#define NPAR 21
WIDE_CLONES static PyObject *cbf_rows(PyObject *self, PyObject *args) {
  int n, m, ls, o0, o1, o2, nsite, row_major;
  PyObject *objs[NARG], *touched_obj = NULL, *forces_obj = NULL, *tipf_obj = NULL,
           *moment_obj = NULL;
  double turn_c = 1.0, turn_s = 0.0;
  if (!PyArg_ParseTuple(args, "iii(iii)iiOOOOOOOOOOOOOOOOOOOOOOOO|OO(dd)OO", &n, &m, &ls, &o0,
                        &o1,
                        &o2, &nsite, &row_major, &objs[0], &objs[1], &objs[2], &objs[3],
                        &objs[4], &objs[5], &objs[6], &objs[7], &objs[8], &objs[9], &objs[10],
                        &objs[11], &objs[12], &objs[13], &objs[14], &objs[15], &objs[16],
                        &objs[17], &objs[18], &objs[19], &objs[20], &objs[21], &objs[22],
                        &objs[23], &touched_obj, &forces_obj, &turn_c, &turn_s, &tipf_obj,
                        &moment_obj))
    return NULL;
  if (n < 3 || n > MAXN || m < 1 || m > MAXM || ls < 3 || ls > MAXLS || o0 < 0 || o0 >= n ||
      o1 < 0 || o1 >= n || o2 < 0 || o2 >= n || nsite < n) {
    PyErr_Format(PyExc_ValueError, "cbf_rows: n=%d (3..%d), m=%d (1..%d), ls=%d (3..%d), the "
                 "frame order or nsite=%d (>= n) is out of range", n, MAXN, m, MAXM, ls, MAXLS,
                 nsite);
    return NULL;
  }
  const int rows = ls * n + 2 * m + 4 * n, nc = 3 * n;
  enum { Q_, QD, TOUCH, LOC, NRM, XI, SXPOS, SXMAT, SITES, JP, JR, DJP, DJR, MINV, BIAS, GRAV,
         LAM, PAR, QMIN, QMAX, AT, BB, HH, BV };
  const Py_ssize_t len[NARG] = {m, m, n, 3 * n, 3 * n, 2 * n, 3 * (Py_ssize_t)nsite,
                                9 * (Py_ssize_t)nsite, n, 3 * n * m, 3 * n * m, 3 * n * m,
                                3 * n * m, m * m, m, m, 3 * ls, NPAR, m, m,
                                (Py_ssize_t)m * rows, rows, rows, rows};
  static const char *names[NARG] = {"q", "qd", "touch", "loc", "normals", "xi", "site_xpos",
                                    "site_xmat", "sites", "Jp", "Jr", "dJp", "dJr", "Minv",
                                    "bias", "gravity_torque", "Lambda", "params", "q_min",
                                    "q_max", "At", "b", "H", "Bv"};
  Buf buf[NARG], tbuf, fbuf, tfbuf, mbuf;
  memset(buf, 0, sizeof(buf));
  memset(&tbuf, 0, sizeof(tbuf));
  memset(&fbuf, 0, sizeof(fbuf));
  memset(&tfbuf, 0, sizeof(tfbuf));
  memset(&mbuf, 0, sizeof(mbuf));
  const double *tipf = NULL;     /* the measured fingertip forces (NULL: no moment wanted) */
  double *moment = NULL;
  const double *tforce = NULL;   /* the touched forces the pyramids turn to (NULL: none) */
  PyObject *result = NULL;
  const double *in[NARG];
  for (int k = 0; k < NARG; k++) {
    if (get_buf(objs[k], &buf[k], len[k], names[k], k >= AT) < 0) goto done;
    in[k] = (const double *)buf[k].b.buf;
  }
  if (touched_obj != NULL && touched_obj != Py_None) {
    if (get_bool(touched_obj, &tbuf, n, "touched", 1) < 0) goto done;
    unsigned char *touched = tbuf.b.buf;
    for (int i = 0; i < n; i++) touched[i] = in[TOUCH][i] > 0.5;   /* as touch[] below */
  }
  if (forces_obj != NULL && forces_obj != Py_None) {
    if (get_buf(forces_obj, &fbuf, 3 * n, "forces", 0) < 0) goto done;
    tforce = (const double *)fbuf.b.buf;
  }
  if (tipf_obj != NULL && tipf_obj != Py_None) {
    if (get_buf(tipf_obj, &tfbuf, 3 * n, "tip_forces", 0) < 0) goto done;
    if (moment_obj == NULL || get_buf(moment_obj, &mbuf, 4, "moment", 1) < 0) {
      if (!PyErr_Occurred())
        PyErr_SetString(PyExc_TypeError, "cbf_rows: tip_forces needs moment (4, written)");
      goto done;
    }
    tipf = (const double *)tfbuf.b.buf;
    moment = (double *)mbuf.b.buf;
  }
  {
    const double *q = in[Q_], *qd = in[QD], *touchf = in[TOUCH], *loc = in[LOC],
                 *nobs = in[NRM], *xi = in[XI], *Jp = in[JP], *Jr = in[JR], *dJp = in[DJP],
                 *dJr = in[DJR], *Minv = in[MINV], *Lam = in[LAM], *par = in[PAR],
                 *qmin = in[QMIN], *qmax = in[QMAX];
    /* the fingertip sites' rows of MuJoCo's site_xpos / site_xmat, and C qd = bias - gravity */
    double p_t[3 * MAXN], Rpf[9 * MAXN], cor[MAXM];
    for (int i = 0; i < n; i++) {
      const double id = in[SITES][i];
      if (!(id >= 0 && id < nsite && id == (double)(int)id)) {
        PyErr_Format(PyExc_ValueError, "cbf_rows: site id %g is not one of the %d sites", id,
                     nsite);
        goto done;
      }
      const int k = (int)id;
      memcpy(p_t + 3 * i, in[SXPOS] + 3 * k, 3 * sizeof(double));
      memcpy(Rpf + 9 * i, in[SXMAT] + 9 * k, 9 * sizeof(double));
    }
    for (int j = 0; j < m; j++) cor[j] = in[BIAS][j] - in[GRAV][j];
    double *Aout = (double *)buf[AT].b.buf, *b = (double *)buf[BB].b.buf,
           *H = (double *)buf[HH].b.buf, *Bv = (double *)buf[BV].b.buf;
    /* params: mass (kg), size h w d (m), gravity (3, m/s^2), joint damping, eps (N), delta_q,
     * beta_q, delta_r, beta_r, nu, alpha1 kind (0 linear, 1 cubic), alpha1 k, alpha2 kind, k */
    const double mass = par[0], sh = par[1], sw = par[2], sd = par[3], damping = par[7],
                 eps = par[8], delta_q = par[9], beta_q = par[10], delta_r = par[11],
                 beta_r = par[12], nu = par[13], a1k = par[15], a2k = par[17];
    const double *grav = par + 4;
    const int a1kind = (int)par[14], a2kind = (int)par[16];
    const int order[3] = {o0, o1, o2};

    /* Touched points p_c = p_t + R_pf l and normals; untouched fingers: towards the centroid. */
    int touch[MAXN];
    double pc[MAXN][3], nrm[MAXN][3], cen[3] = {0, 0, 0};
    for (int i = 0; i < n; i++)
      for (int a = 0; a < 3; a++) cen[a] += p_t[3 * i + a];
    for (int a = 0; a < 3; a++) cen[a] /= n;
    for (int i = 0; i < n; i++) {
      touch[i] = touchf[i] > 0.5;
      const double *R = Rpf + 9 * i, *l = loc + 3 * i;
      double t = touch[i] ? 1.0 : 0.0;
      for (int a = 0; a < 3; a++)
        pc[i][a] = p_t[3 * i + a] + (R[3 * a] * l[0] + R[3 * a + 1] * l[1] + R[3 * a + 2] * l[2]) * t;
      if (touch[i]) {
        for (int a = 0; a < 3; a++) nrm[i][a] = nobs[3 * i + a];
      } else {
        double dd[3], nn;
        for (int a = 0; a < 3; a++) dd[a] = cen[a] - p_t[3 * i + a];
        nn = sqrt(dot3(dd, dd));
        for (int a = 0; a < 3; a++) nrm[i][a] = dd[a] / nn;
      }
    }

    /* Blind object state (6.104)-(6.105): the virtual frame of the fingertips and its motion;
     * cuboid inertia (6.103). */
    double vt[MAXN][3], po[3] = {0, 0, 0}, vo[3] = {0, 0, 0}, vs[MAXC];
    matvec(Jp, nc, m, qd, vs);
    for (int i = 0; i < n; i++)
      for (int a = 0; a < 3; a++) {
        const double s = vs[3 * i + a];
        vt[i][a] = s;
        po[a] += p_t[3 * i + a];
        vo[a] += s;
      }
    for (int a = 0; a < 3; a++) {
      po[a] /= n;
      vo[a] /= n;
    }
    double Rpo[9], wo[3];
    virtual_frame(p_t + 3 * order[0], p_t + 3 * order[1], p_t + 3 * order[2], vt[order[0]],
                  vt[order[1]], vt[order[2]], Rpo, wo);
    const double Ib[3] = {(sh * sh + sd * sd) * (mass / 12), (sw * sw + sd * sd) * (mass / 12),
                          (sw * sw + sh * sh) * (mass / 12)};
    double Iw[3][3], Minv_o[6][6];
    memset(Minv_o, 0, sizeof(Minv_o));
    for (int a = 0; a < 3; a++) {
      Minv_o[a][a] = 1.0 / mass; /* (6.108) */
      for (int c = 0; c < 3; c++) {
        double s = 0.0, si = 0.0;
        for (int k = 0; k < 3; k++) {
          s += Rpo[3 * a + k] * Ib[k] * Rpo[3 * c + k];
          si += Rpo[3 * a + k] / Ib[k] * Rpo[3 * c + k];
        }
        Iw[a][c] = s;
        Minv_o[3 + a][3 + c] = si;
      }
    }
    double Co[6] = {0, 0, 0, 0, 0, 0}, Iww[3], we[6] = {0, 0, 0, 0, 0, 0}; /* (6.109) */
    for (int a = 0; a < 3; a++) Iww[a] = dot3(Iw[a], wo);
    cross(wo, Iww, Co + 3);
    for (int a = 0; a < 3; a++) {
      we[a] = mass * grav[a];
      we[3 + a] = par[18 + a]; /* the external moment's estimate (moment_observer_s) */
    }
    if (moment != NULL) { /* -sum_i (p_c,i - p_o) x f_i, finger by finger from the first */
      double acc[3] = {0.0, 0.0, 0.0};
      int valid = 1; /* every finger touching and pressing (a remembered one measures 0) */
      for (int i = 0; i < n; i++) {
        double r[3], rf[3];
        const double *f = tipf + 3 * i;
        for (int a = 0; a < 3; a++) r[a] = pc[i][a] - po[a];
        cross(r, f, rf);
        for (int a = 0; a < 3; a++) acc[a] += rf[a];
        if (!touch[i] || !(f[0] * f[0] + f[1] * f[1] + f[2] * f[2] > 0.0)) valid = 0;
      }
      for (int a = 0; a < 3; a++) moment[a] = -acc[a];
      moment[3] = valid;
    }

    /* Grasp map (6.110) about the blind COM, and the contact Jacobians at p_c (3.1): the
     * fingertip body's site Jacobian shifted by r = p_c - p_t, J = J_s - [r]x J_r,
     * Jdot qd = Jdot_s qd - (w x r) x w - r x (Jdot_r qd). */
    double G[6][MAXC], J[MAXC][MAXM], dJqd[MAXC], GdT[MAXC], wf[MAXN][3], dJrqd[MAXN][3];
    memset(G, 0, sizeof(G));
    for (int i = 0; i < n; i++) {
      const double *jr = Jr + 3 * i * m, *jp = Jp + 3 * i * m;
      double r[3], x[3], ds[3];
      for (int a = 0; a < 3; a++) {
        r[a] = pc[i][a] - po[a];
        G[a][3 * i + a] = 1.0;
      }
      G[3][3 * i + 1] = -r[2];
      G[3][3 * i + 2] = r[1];
      G[4][3 * i] = r[2];
      G[4][3 * i + 2] = -r[0];
      G[5][3 * i] = -r[1];
      G[5][3 * i + 1] = r[0];
      for (int a = 0; a < 3; a++) r[a] = pc[i][a] - p_t[3 * i + a];
      for (int j = 0; j < m; j++) {
        double c[3] = {jr[j], jr[m + j], jr[2 * m + j]}, rc[3];
        cross(r, c, rc);
        for (int a = 0; a < 3; a++) J[3 * i + a][j] = jp[a * m + j] - rc[a];
      }
      matvec(jr, 3, m, qd, wf[i]);
      matvec(dJr + 3 * i * m, 3, m, qd, dJrqd[i]);
      matvec(dJp + 3 * i * m, 3, m, qd, ds);
      double wr[3], t1[3], t2[3];
      cross(wf[i], r, wr);
      cross(wr, wf[i], t1);
      cross(r, dJrqd[i], t2);
      for (int a = 0; a < 3; a++) dJqd[3 * i + a] = ds[a] - t1[a] - t2[a];
      /* (6.111): Gdot_i^T xdot_o = w_o x (pdot_c,i - v_o) */
      double rel[3];
      matvec_s(&J[3 * i][0], 3, MAXM, m, qd, rel);   /* rows of J, MAXM apart */
      for (int a = 0; a < 3; a++) rel[a] -= vo[a];
      cross(wo, rel, x);
      for (int a = 0; a < 3; a++) GdT[3 * i + a] = x[a];
    }

    /* B f_c = J M^-1 (u + h) + Jdot qd - Gdot^T xdot_o + G^T M_o^-1 (C_o xdot_o - w_e) (6.78) */
    double h[MAXM], JMinv[MAXC][MAXM], MoG[6][MAXC], Bm[MAXC * MAXC], Y[MAXC * (MAXM + 1)];
    for (int j = 0; j < m; j++) h[j] = -cor[j] - damping * qd[j];
    for (int r = 0; r < nc; r++) {
      double *out = JMinv[r];
      for (int j = 0; j < m; j++) out[j] = 0.0;
      for (int k = 0; k < m; k++) {
        const double f = J[r][k], *row = Minv + k * m;
        for (int j = 0; j < m; j++) out[j] += f * row[j];
      }
    }
    for (int a = 0; a < 6; a++)
      for (int c = 0; c < nc; c++) {
        double s = 0.0;
        for (int k = 0; k < 6; k++) s += Minv_o[a][k] * G[k][c];
        MoG[a][c] = s;
      }
    double cw[6];
    for (int a = 0; a < 6; a++) cw[a] = Co[a] - we[a];
    const int ky = m + 1;
    double JT[MAXM][MAXC], yh[MAXC];
    for (int c = 0; c < nc; c++)
      for (int k = 0; k < m; k++) JT[k][c] = J[c][k];
    matvec_s(&JMinv[0][0], nc, MAXM, m, h, yh);
    for (int r = 0; r < nc; r++) {
      double *out = Bm + r * nc;
      for (int c = 0; c < nc; c++) out[c] = 0.0;
      for (int k = 0; k < m; k++) {
        const double f = JMinv[r][k];
        for (int c = 0; c < nc; c++) out[c] += f * JT[k][c];
      }
      for (int k = 0; k < 6; k++) {
        const double f = G[k][r];
        for (int c = 0; c < nc; c++) out[c] += f * MoG[k][c];
      }
      double s = yh[r];
      s += dJqd[r] - GdT[r];
      for (int k = 0; k < 6; k++) s += MoG[k][r] * cw[k];
      for (int j = 0; j < m; j++) Y[r * ky + j] = JMinv[r][j];
      Y[r * ky + m] = s;
    }
    if (solve_dense(Bm, nc, Y, ky) < 0) {
      result = PyLong_FromLong(1);
      goto done;
    }
    /* F = B^-1 J M^-1 (6.79) in Y[:, :m], f0 in Y[:, m]; Q, q0 (6.86); X, x0 (3.5). */
    double Q[MAXM][MAXM], q0[MAXM], X[6][MAXM], x0[6], acc[MAXM + 1], Minvh[MAXM];
    for (int a = 0; a < m; a += MAXC) { /* sum_k Minv[a][k] h[k], MAXC rows at a time */
      const int cnt = m - a < MAXC ? m - a : MAXC;
      matvec(Minv + a * m, cnt, m, h, Minvh + a);
    }
    for (int a = 0; a < m; a++) {
      for (int c = 0; c < ky; c++) acc[c] = 0.0;
      for (int k = 0; k < nc; k++) {
        const double f = JMinv[k][a], *yk = Y + k * ky;
        for (int c = 0; c < ky; c++) acc[c] += f * yk[c];
      }
      for (int c = 0; c < m; c++) Q[a][c] = Minv[a * m + c] - acc[c];
      q0[a] = Minvh[a] - acc[m];
    }
    for (int a = 0; a < 6; a++) {
      for (int c = 0; c < ky; c++) acc[c] = 0.0;
      for (int k = 0; k < nc; k++) {
        const double f = MoG[a][k], *yk = Y + k * ky;
        for (int c = 0; c < ky; c++) acc[c] += f * yk[c];
      }
      for (int c = 0; c < m; c++) X[a][c] = acc[c];
      double s = 0.0;
      for (int k = 0; k < 6; k++) s += Minv_o[a][k] * (we[k] - Co[k]);
      x0[a] = s + acc[m];
    }

    /* A row by row here (each row's entries side by side), then into the caller's layout */
    double At[(MAXLS * MAXN + 2 * MAXM + 4 * MAXN) * MAXM];
#define A_(r, j) At[(r) * m + (j)]
    /* No slip (6.81): Lambda R_cp^T (F u + f0) >= eps per touching finger. */
    for (int i = 0; i < n; i++) {
      double x = nrm[i][0], y = nrm[i][1], z = nrm[i][2];
      double k = 1.0 / sqrt(x * x + y * y + z * z);
      x *= k;
      y *= k;
      z *= k;
      double t1[3];
      if (fabs(x) < 0.9) {
        t1[0] = 0.0; t1[1] = -z; t1[2] = y;
      } else {
        t1[0] = z; t1[1] = 0.0; t1[2] = -x;
      }
      k = 1.0 / sqrt(dot3(t1, t1));
      for (int a = 0; a < 3; a++) t1[a] *= k;
      double nn[3] = {x, y, z}, t2[3];
      cross(nn, t1, t2);
      if (tforce != NULL && touch[i]) align_tangents(t1, t2, tforce + 3 * i, turn_c, turn_s);
      for (int f = 0; f < ls; f++) {
        const int r = i * ls + f;
        H[r] = NAN;
        Bv[r] = NAN;
        if (!touch[i]) {
          for (int j = 0; j < m; j++) A_(r, j) = 0.0;
          b[r] = -1.0;
          continue;
        }
        double L[3];
        for (int a = 0; a < 3; a++)
          L[a] = Lam[3 * f] * t1[a] + Lam[3 * f + 1] * t2[a] + Lam[3 * f + 2] * nn[a];
        for (int j = 0; j < m; j++)
          A_(r, j) = L[0] * Y[(3 * i) * ky + j] + L[1] * Y[(3 * i + 1) * ky + j] +
                     L[2] * Y[(3 * i + 2) * ky + j];
        b[r] = eps - (L[0] * Y[(3 * i) * ky + m] + L[1] * Y[(3 * i + 1) * ky + m] +
                      L[2] * Y[(3 * i + 2) * ky + m]);
      }
    }
    /* Joint limits (6.82)-(6.88): rows q_max then q_min, qdd = Q u + q0. */
    const int r0 = ls * n;
    for (int side = 0; side < 2; side++) {
      const double sign = side ? 1.0 : -1.0;
      for (int j = 0; j < m; j++) {
        const int r = r0 + side * m + j;
        double hv = sign * (q[j] - (side ? qmin[j] : qmax[j])) - delta_q;
        double dh = sign * qd[j];
        double Bq = dh + alpha(a1kind, a1k, hv) - beta_q;
        for (int c = 0; c < m; c++) A_(r, c) = sign * Q[j][c];
        b[r] = nu - sign * q0[j] - alpha_d(a1kind, a1k, hv) * dh - alpha(a2kind, a2k, Bq);
        H[r] = hv;
        Bv[r] = Bq;
      }
    }
    /* Contact location (6.89)-(6.98), flat object: xi = phi(R_pf^T n_o), xi'' = D (w_o' - w_f')
     * + c with the relative angular acceleration W u + w0. */
    const int r1 = r0 + 2 * m;
    static const int comp[4] = {0, 0, 1, 1};
    static const double sg[4] = {1.0, -1.0, 1.0, -1.0};
    const double off[4] = {PI / 2, PI / 2, PI, 0.0};
    for (int i = 0; i < n; i++) {
      double Xi[2][MAXM], xi0[2] = {0, 0}, dxi[2] = {0, 0};
      memset(Xi, 0, sizeof(Xi));
      if (touch[i]) {
        const double *jr = Jr + 3 * i * m;
        double W[3][MAXM], w0[3], D[6], cc[2], no[3] = {-nrm[i][0], -nrm[i][1], -nrm[i][2]};
        double jq0[3];
        matvec(jr, 3, m, q0, jq0);
        for (int a = 0; a < 3; a++) {
          for (int c = 0; c < m; c++) acc[c] = 0.0;
          for (int k = 0; k < m; k++) {
            const double f = jr[a * m + k];
            for (int c = 0; c < m; c++) acc[c] += f * Q[k][c];
          }
          for (int c = 0; c < m; c++) W[a][c] = X[3 + a][c] - acc[c];
          w0[a] = x0[3 + a] - jq0[a] - dJrqd[i][a];
        }
        flat_contact_rates(Rpf + 9 * i, no, wo, wf[i], dxi, D, cc);
        for (int row = 0; row < 2; row++) {
          for (int c = 0; c < m; c++)
            Xi[row][c] = D[3 * row] * W[0][c] + D[3 * row + 1] * W[1][c] + D[3 * row + 2] * W[2][c];
          xi0[row] = D[3 * row] * w0[0] + D[3 * row + 1] * w0[1] + D[3 * row + 2] * w0[2] + cc[row];
        }
      }
      for (int kk = 0; kk < 4; kk++) {
        const int r = r1 + 4 * i + kk, cpt = comp[kk];
        double hv = sg[kk] * xi[2 * i + cpt] + off[kk] - delta_r;
        double dh = sg[kk] * dxi[cpt];
        double Bq = dh + alpha(a1kind, a1k, hv) - beta_r;
        if (!touch[i]) {
          for (int c = 0; c < m; c++) A_(r, c) = 0.0;
          b[r] = -1.0;
          H[r] = NAN;
          Bv[r] = NAN;
          continue;
        }
        for (int c = 0; c < m; c++) A_(r, c) = sg[kk] * Xi[cpt][c];
        b[r] = nu - sg[kk] * xi0[cpt] - alpha_d(a1kind, a1k, hv) * dh - alpha(a2kind, a2k, Bq);
        H[r] = hv;
        Bv[r] = Bq;
      }
    }
#undef A_
    if (row_major)
      memcpy(Aout, At, sizeof(double) * (size_t)m * rows);
    else
      for (int r = 0; r < rows; r++)
        for (int j = 0; j < m; j++) Aout[j * rows + r] = At[r * m + j];
    const int finite = all_finite(At, (Py_ssize_t)m * rows) && all_finite(b, rows);
    result = PyLong_FromLong(finite ? 0 : 2);
  }
done:
  for (int k = 0; k < NARG; k++)
    if (buf[k].held) PyBuffer_Release(&buf[k].b);
  release(&tbuf);
  release(&fbuf);
  release(&tfbuf);
  release(&mbuf);
  return result;
}
#undef NARG


/* ------------------------------------------------------------------------------------------
 * The robust configuration's per-step ingredients on the rows (GraspConstraintFilter.solve):
 * the same arithmetic, in the same order, as the NumPy reference methods
 * _measured_location_rows (location_observer = 0), _joint_rows_with_bias, the no-slip margin
 * eps + kappa E_i, the backup trigger, _row_drift for next step's joint prediction and
 * contact_frames for next step's error envelope. Only elementwise IEEE operations are done
 * here; the cubic class-K terms k h^3 are evaluated by the ``power`` callable the caller passes
 * (numpy.power, which the reference uses: its vectorised pow is not the C library's), and the
 * products A u stay in NumPy, so both paths give the same bits. */

/* The exponent robust_terms passes to ``power``: the cube's 3 as a read-only 0-d float64 array
 * (with NumPy's headers; else the int 3), made once at import. numpy.power(x, 3) converts the
 * int to that same float64 3.0 and runs the same loop (the same bits); a ready array saves the
 * conversion (~0.5 us a call). */
static PyObject *cube_exponent = NULL;

static int get_bool(PyObject *obj, Buf *buf, Py_ssize_t len, const char *name, int writable) {
  if (get_any(obj, buf, '?', writable) < 0) return -1;
  if (buf->b.format == NULL || strcmp(buf->b.format, "?") != 0 || buf->b.len != len) {
    PyErr_Format(PyExc_ValueError, "%s: expected a C-contiguous bool array of %zd items", name,
                 len);
    return -1;
  }
  return 0;
}

PyDoc_STRVAR(robust_terms_doc,
"robust_terms(n, m, ls, flags, params, power, cube_in, cube_out, xi, touch, qd, H, Bv, b,\n"
"             xi_prev, xi_prev_touch, xi_rate, qd_prev, qdd_pred, joint_bias, E, normals,\n"
"             b_model, q0, frames[, (rolling, has_rolling_prediction, gain, h_on),\n"
"             rolling_bias,"
" rolling_dh, rolling_on, rolling_pred, rolling_c0]) -> int\n\n"
"flags (measured_rates, has_xi_prev, joint_observer, has_joint_prediction, margin, backup);\n"
"params (dt, beta_r, nu, joint gain, margin gain kappa, backup trigger, alpha2 kind, alpha2 k,\n"
"alpha1 k) with alpha1 linear. cube_in / cube_out hold 3 * 4n + m entries. The optional\n"
"rolling part is GraspConstraintFilter._rolling_rows (rolling_observer), on the location\n"
"rows' b as they came in, after the rest: its bias, last rate and on flags updated in place,\n"
"a bias that loosens a row applied only where the row's h >= h_on (-inf: everywhere),\n"
"rolling_c0 written. Updates b, the observers' state and the outputs in place;\n"
"returns 1 when a contact-location barrier is below the backup trigger, else 0.");

static PyObject *robust_terms(PyObject *self, PyObject *args) {
  int n, m, ls, f_meas, f_prev, f_joint, f_jpred, f_margin, f_backup;
  int f_roll = 0, f_rpred = 0;
  double rgain = 0.0, rgate = -INFINITY;
  PyObject *power, *objs[25] = {NULL};
  if (!PyArg_ParseTuple(args, "iii(iiiiii)OOOOOOOOOOOOOOOOOOOOO|(iidd)OOOOO", &n, &m, &ls,
                        &f_meas, &f_prev, &f_joint, &f_jpred, &f_margin, &f_backup, &objs[0],
                        &power, &objs[1], &objs[2], &objs[3], &objs[4], &objs[5], &objs[6],
                        &objs[7], &objs[8], &objs[9], &objs[10], &objs[11], &objs[12],
                        &objs[13], &objs[14], &objs[15], &objs[16], &objs[17], &objs[18],
                        &objs[19], &f_roll, &f_rpred, &rgain, &rgate, &objs[20], &objs[21], &objs[22],
                        &objs[23], &objs[24]))
    return NULL;
  if (f_roll && (objs[20] == NULL || objs[24] == NULL)) {
    PyErr_SetString(PyExc_TypeError, "robust_terms: the rolling observer needs its arrays");
    return NULL;
  }
  if (n < 1 || n > MAXN || m < 1 || m > MAXM || ls < 1 || ls > MAXLS) {
    PyErr_SetString(PyExc_ValueError, "robust_terms: sizes out of range");
    return NULL;
  }
  const int rows = ls * n + 2 * m + 4 * n, ns = ls * n, nl = 4 * n, ncube = 3 * nl + m;
  enum { PAR, CIN, COUT, XI, TOUCH, QD, HH, BV, BB, XIP, XIPT, XIR, QDP, QDDP, JB, EE, NRM, BM,
         Q0, FR, RB, RDH, RON, RPR, RC0 };
  const Py_ssize_t len[25] = {9, ncube, ncube, 2 * n, n, m, rows, rows, rows, 2 * n, n, 2 * n,
                              m, m, m, n, 3 * n, ns, m, 9 * n, nl, nl, nl, nl, nl};
  static const char *names[25] = {"params", "cube_in", "cube_out", "xi", "touch", "qd", "H",
                                  "Bv", "b", "xi_prev", "xi_prev_touch", "xi_rate", "qd_prev",
                                  "qdd_pred", "joint_bias", "E", "normals", "b_model", "q0",
                                  "frames", "rolling_bias", "rolling_dh", "rolling_on",
                                  "rolling_pred", "rolling_c0"};
  /* written: cube_in, cube_out, b, xi_prev, xi_prev_touch, xi_rate, qd_prev, joint_bias,
   * b_model, q0, frames, and the rolling observer's bias, rate, on flags and c0 */
  static const int writable[25] = {0, 1, 1, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 0, 1, 0, 0, 1, 1, 1,
                                   1, 1, 1, 0, 1};
  Buf buf[25];
  memset(buf, 0, sizeof(buf));
  PyObject *result = NULL;
  void *p[25] = {NULL};
  const int nobj = f_roll ? 25 : 20;
  for (int k = 0; k < nobj; k++) {
    if (k == RPR && !f_rpred) continue;        /* no last prediction: unused */
    int rc = (k == TOUCH || k == XIPT || k == RON)
                 ? get_bool(objs[k], &buf[k], len[k], names[k], writable[k])
                 : get_buf(objs[k], &buf[k], len[k], names[k], writable[k]);
    if (rc < 0) goto done;
    p[k] = buf[k].b.buf;
  }
  {
    const double *par = p[PAR], *xi = p[XI], *qd = p[QD], *H = p[HH], *Bv = p[BV],
                 *qddp = p[QDDP], *E = p[EE], *nrm = p[NRM];
    const unsigned char *touch = p[TOUCH];
    unsigned char *xipt = p[XIPT];
    double *cin = p[CIN], *cout = p[COUT], *b = p[BB], *xip = p[XIP], *xir = p[XIR],
           *qdp = p[QDP], *jb = p[JB], *bm = p[BM], *q0 = p[Q0], *fr = p[FR];
    const double dt = par[0], beta_r = par[1], nu = par[2], jgain = par[3], kappa = par[4],
                 trigger = par[5], a2k = par[7], a1k = par[8];
    const int a2cubic = (int)par[6] != 0;
    static const int comp[4] = {0, 0, 1, 1};
    static const double sg[4] = {1.0, -1.0, 1.0, -1.0};
    const int r0 = ns + 2 * m;          /* the contact-location rows */
    double a1h[4 * MAXN], dhm[4 * MAXN], dhs[4 * MAXN], Bm[4 * MAXN], bloc[4 * MAXN];
    int on[4 * MAXN], any_on = 0, loc = 0;
    for (int r = 0; r < nl; r++) bloc[r] = b[r0 + r];         /* as the rows kernel built them */
    /* the rolling observer's rows (_rolling_rows): on, h and B there (1 and 0 where off) */
    int ron[4 * MAXN];
    double rh[4 * MAXN], rB[4 * MAXN];
    if (f_roll)
      for (int r = 0; r < nl; r++) {
        ron[r] = isfinite(H[r0 + r]) && touch[r / 4];
        rh[r] = ron[r] ? H[r0 + r] : 1.0;
        rB[r] = ron[r] ? Bv[r0 + r] : 0.0;
        cin[2 * nl + m + r] = rB[r];
      }

    for (int r = 0; r < ns; r++) bm[r] = b[r];                  /* b_model: before the margin */
    /* measured contact-location rates (_measured_location_rows) */
    if (f_meas) {
      if (f_prev) {
        for (int i = 0; i < n; i++)
          for (int c = 0; c < 2; c++) {
            const int k = 2 * i + c;
            double rate = (xi[k] - xip[k]) / dt;
            xir[k] = (touch[i] && xipt[i]) ? xir[k] + 0.35 * (rate - xir[k]) : 0.0;
          }
      }
      for (int k = 0; k < 2 * n; k++) xip[k] = xi[k];
      for (int i = 0; i < n; i++) xipt[i] = touch[i];
      if (f_prev) {
        for (int r = 0; r < nl; r++) {
          const double h = H[r0 + r];
          on[r] = touch[r / 4] && isfinite(h);
          any_on |= on[r];
        }
      }
      if (any_on) {
        loc = 1;
        for (int r = 0; r < nl; r++) {
          const double h = H[r0 + r], B = Bv[r0 + r];
          a1h[r] = a1k * h;
          dhm[r] = B - a1h[r] + beta_r;
          dhs[r] = sg[r % 4] * xir[2 * (r / 4) + comp[r % 4]];
          Bm[r] = dhs[r] + a1h[r] - beta_r;
          cin[r] = B;
          cin[nl + r] = Bm[r];
        }
      }
    }
    /* joint-acceleration bias observer (_joint_rows_with_bias) and last step's q0 rows */
    double bj[MAXM];
    if (f_joint) {
      for (int j = 0; j < m; j++) bj[j] = b[ns + j];           /* the model's own q_max rows */
      if (f_jpred)
        for (int j = 0; j < m; j++) {
          double meas = (qd[j] - qdp[j]) / dt;
          jb[j] = jb[j] + jgain * (meas - qddp[j] - jb[j]);
        }
      for (int j = 0; j < m; j++) qdp[j] = qd[j];
      for (int j = 0; j < m; j++) b[ns + j] = b[ns + j] + jb[j];
      for (int j = 0; j < m; j++) b[ns + m + j] = b[ns + m + j] - jb[j];
      for (int j = 0; j < m; j++) cin[2 * nl + j] = Bv[ns + j];
    }
    /* alpha2 of B (location rows, measured location rows, q_max rows) */
    if (a2cubic && (loc || f_joint || f_roll)) {
      PyObject *r = PyObject_CallFunctionObjArgs(power, objs[CIN], cube_exponent, objs[COUT],
                                                 NULL);
      if (r == NULL) goto done;
      Py_DECREF(r);
      for (int k = 0; k < ncube; k++) cout[k] = a2k * cout[k];
    } else {
      for (int k = 0; k < ncube; k++) cout[k] = a2k * cin[k];
    }
    if (loc)
      for (int r = 0; r < nl; r++) {
        if (!on[r]) continue;
        double bb = b[r0 + r];
        double bmeas = bb + a1k * (dhm[r] - dhs[r]) + cout[r] - cout[nl + r];
        b[r0 + r] = (bb >= bmeas || isnan(bb)) ? bb : bmeas;   /* np.maximum */
      }
    if (f_joint) /* _row_drift(b_joint, h, -qd, B): the model's q0 of the q_max rows */
      for (int j = 0; j < m; j++) q0[j] = bj[j] - nu + a1k * -qd[j] + cout[2 * nl + j];
    /* the no-slip margin eps + kappa E_i on finger i's rows, and its contact frames */
    if (f_margin) {
      for (int i = 0; i < n; i++) {
        const double add = kappa * E[i] * (touch[i] ? 1.0 : 0.0);
        for (int f = 0; f < ls; f++) b[i * ls + f] = b[i * ls + f] + add;
      }
      for (int i = 0; i < n; i++) { /* contact_frames of the normals (e_z where no touch) */
        double x = touch[i] ? nrm[3 * i] : 0.0, y = touch[i] ? nrm[3 * i + 1] : 0.0,
               z = touch[i] ? nrm[3 * i + 2] : 1.0;
        double k = 1.0 / sqrt(x * x + y * y + z * z);
        x = x * k;
        y = y * k;
        z = z * k;
        double t1[3];
        if (fabs(x) < 0.9) {
          t1[0] = 0.0; t1[1] = -z; t1[2] = y;
        } else {
          t1[0] = z; t1[1] = 0.0; t1[2] = -x;
        }
        k = 1.0 / sqrt(t1[0] * t1[0] + t1[1] * t1[1] + t1[2] * t1[2]);
        t1[0] = t1[0] * k;
        t1[1] = t1[1] * k;
        t1[2] = t1[2] * k;
        double t2[3] = {y * t1[2] - z * t1[1], z * t1[0] - x * t1[2], x * t1[1] - y * t1[0]};
        double *F = fr + 9 * i;
        F[0] = t1[0]; F[1] = t2[0]; F[2] = x;
        F[3] = t1[1]; F[4] = t2[1]; F[5] = y;
        F[6] = t1[2]; F[7] = t2[2]; F[8] = z;
      }
    }
    if (f_roll) { /* _rolling_rows: the bias of the rows' second derivative, measured by the
                   * model's own rate at the measured q, qd */
      double *rb = p[RB], *rdh = p[RDH], *rc0 = p[RC0];
      unsigned char *rpon = p[RON];
      const double *rpr = p[RPR];
      for (int r = 0; r < nl; r++) {
        const double dh = rB[r] - a1k * rh[r] + beta_r;
        /* c0 = -_row_drift(b_loc, h, dh, B) = -(b_loc - nu + alpha1'(h) dh + alpha2(B)) */
        const double c0 = -(bloc[r] - nu + a1k * dh + cout[2 * nl + m + r]);
        if (f_rpred) {
          const double ddh = (dh - rdh[r]) / dt;
          rb[r] = (ron[r] && rpon[r]) ? rb[r] + rgain * (ddh - rpr[r] - rb[r]) : 0.0;
        } else {
          rb[r] = 0.0;
        }
        rdh[r] = dh;
        rpon[r] = (unsigned char)ron[r];
        rc0[r] = c0;
        /* a loosening bias (> 0) only where h >= h_on; a tightening one everywhere */
        b[r0 + r] = b[r0 + r] - ((ron[r] && (rb[r] <= 0.0 || rh[r] >= rgate)) ? rb[r] : 0.0);
      }
    }
    int low = 0;
    if (f_backup)
      for (int r = 0; r < nl; r++) low |= H[r0 + r] < trigger;      /* NaN rows do not */
    result = PyLong_FromLong(low);
  }
done:
  for (int k = 0; k < 25; k++)
    if (buf[k].held) PyBuffer_Release(&buf[k].b);
  return result;
}

/* Touch flags (obs contact > 0.5) with the index checks of the rows touch memory keeps
 * (icontact, itouchrow: n and n x w observation indices as floats; a NaN index fails too).
 * -1 with IndexError set (naming fn) on an index out of range, else 0. */
static int read_touch(int n, int w, Py_ssize_t nobs, const double *obs, const double *ic,
                      const double *itr, unsigned char *touch, const char *fn) {
  for (int i = 0; i < n; i++) {
    int bad = !(ic[i] >= 0 && ic[i] < nobs);
    for (int k = 0; k < w && !bad; k++)
      bad = !(itr[i * w + k] >= 0 && itr[i * w + k] < nobs);
    if (bad) {
      PyErr_Format(PyExc_IndexError, "%s: index out of range", fn);
      return -1;
    }
    touch[i] = obs[(Py_ssize_t)ic[i]] > 0.5;
  }
  return 0;
}

/* Touch memory (GraspConstraintFilter._remember_touch): keep each touching finger's rows,
 * count the time since touch was lost, and restore the rows of the fingers lost for at most
 * hold s into orows (a copy of obs, written only when one is). Off (f_hold 0): none is
 * remembered. Returns how many fingers are only remembered. */
static int remember_touch(int f_hold, int n, int w, Py_ssize_t nobs, const double *obs,
                          const double *itr, const unsigned char *touch, double dt, double hold,
                          double *trows, double *lost, unsigned char *rem, double *orows) {
  int nrem = 0;
  if (!f_hold) {
    for (int i = 0; i < n; i++) rem[i] = 0;
    return 0;
  }
  for (int i = 0; i < n; i++) {
    if (touch[i])
      for (int k = 0; k < w; k++) trows[i * w + k] = obs[(Py_ssize_t)itr[i * w + k]];
    lost[i] = touch[i] ? 0.0 : lost[i] + dt;
    rem[i] = !touch[i] && lost[i] <= hold;
    nrem += rem[i];
  }
  if (nrem) {
    memcpy(orows, obs, sizeof(double) * nobs);
    for (int i = 0; i < n; i++)
      if (rem[i])
        for (int k = 0; k < w; k++) orows[(Py_ssize_t)itr[i * w + k]] = trows[i * w + k];
  }
  return nrem;
}

PyDoc_STRVAR(robust_pre_doc,
"robust_pre(n, w, ls, flags, params, obs, icontact, itouchrow, touch, remembered, o_rows,\n"
"           touch_rows, lost_s, E, pred_rows, measured, pred_on) -> int\n\n"
"Touch memory and the no-slip error envelope (GraspConstraintFilter._remember_touch,\n"
"_update_error_envelope) in place. flags (touch_hold, envelope, has_prediction); params\n"
"(dt, touch_hold_s + 1e-12, decay). touch: obs contact > 0.5. Returns how many fingers are\n"
"only remembered (o_rows then holds obs with their rows restored).");

static PyObject *robust_pre(PyObject *self, PyObject *args) {
  int n, w, ls, f_hold, f_env, f_pred;
  PyObject *objs[13];
  if (!PyArg_ParseTuple(args, "iii(iii)OOOOOOOOOOOOO", &n, &w, &ls, &f_hold, &f_env, &f_pred,
                        &objs[0], &objs[1], &objs[2], &objs[3], &objs[4], &objs[5], &objs[6],
                        &objs[7], &objs[8], &objs[9], &objs[10], &objs[11], &objs[12]))
    return NULL;
  if (n < 1 || n > MAXN || w < 1 || w > 16 || ls < 1 || ls > MAXLS) {
    PyErr_SetString(PyExc_ValueError, "robust_pre: sizes out of range");
    return NULL;
  }
  Py_ssize_t nobs = PyObject_Length(objs[1]);
  if (nobs < 0) return NULL;
  enum { PAR, OBS, IC, ITR, TOUCH, REM, OROWS, TROWS, LOST, EE, PR, ME, PON };
  const Py_ssize_t len[13] = {3, nobs, n, n * w, n, n, nobs, n * w, n, n, n * ls, n * ls, n};
  static const char *names[13] = {"params", "obs", "icontact", "itouchrow", "touch",
                                  "remembered", "o_rows", "touch_rows", "lost_s", "E",
                                  "pred_rows", "measured", "pred_on"};
  static const int writable[13] = {0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 0, 0, 0};
  Buf buf[13];
  memset(buf, 0, sizeof(buf));
  PyObject *result = NULL;
  void *p[13];
  for (int k = 0; k < 13; k++) {
    p[k] = NULL;
    if (!f_pred && (k == PR || k == ME || k == PON)) continue;   /* no prediction: unused */
    int rc = (k == TOUCH || k == REM || k == PON)
                 ? get_bool(objs[k], &buf[k], len[k], names[k], writable[k])
                 : get_buf(objs[k], &buf[k], len[k], names[k], writable[k]);
    if (rc < 0) goto done;
    p[k] = buf[k].b.buf;
  }
  {
    const double *par = p[PAR], *obs = p[OBS], *ic = p[IC], *itr = p[ITR], *pr = p[PR],
                 *me = p[ME];
    unsigned char *touch = p[TOUCH], *rem = p[REM];
    const unsigned char *pon = p[PON];
    double *orows = p[OROWS], *trows = p[TROWS], *lost = p[LOST], *E = p[EE];
    const double dt = par[0], hold = par[1], decay = par[2];
    if (read_touch(n, w, nobs, obs, ic, itr, touch, "robust_pre") < 0) goto done;
    const int nrem = remember_touch(f_hold, n, w, nobs, obs, itr, touch, dt, hold, trows, lost,
                                    rem, orows);
    if (f_env) {  /* _update_error_envelope, with measured = L f of this step's force */
      for (int i = 0; i < n; i++) {
        double Ei = E[i] * decay;
        if (f_pred) {
          double e = pr[i * ls] - me[i * ls];
          for (Py_ssize_t k = 1; k < ls; k++) {
            double d = pr[i * ls + k] - me[i * ls + k];
            e = (e >= d || isnan(e)) ? e : d;                 /* np.max */
          }
          if (pon[i]) Ei = (Ei >= e || isnan(Ei)) ? Ei : e;    /* np.maximum */
        }
        E[i] = (Ei >= 0.0 || isnan(Ei)) ? Ei : 0.0;
      }
    }
    result = PyLong_FromLong(nrem);
  }
done:
  for (int k = 0; k < 13; k++)
    if (buf[k].held) PyBuffer_Release(&buf[k].b);
  return result;
}

PyDoc_STRVAR(robust_pre_step_doc,
"robust_pre_step(n, w, ls, flags, params, obs, icontact, itouchrow, iforce, Lambda, touch,\n"
"                remembered, o_rows, touch_rows, lost_s, E, pred_rows, pred_frames, pred_on,\n"
"                mass) -> int\n\n"
"What robust_pre does, with the envelope's measured rows L f formed here, and the mass\n"
"observer. flags (touch_hold, envelope, has_prediction, mass_observer); params (dt,\n"
"touch_hold_s + 1e-12, decay, g (3), |g|^2, k, the mass guess). L = Lambda R^T of the last\n"
"step's contact frames pred_frames (n x 3 x 3) and f = obs[iforce] * touch: L[k][j] =\n"
"(Lam[k][0] R[j][0] + Lam[k][1] R[j][1]) + Lam[k][2] R[j][2] and (L f)[k] = (L[k][0] f[0] +\n"
"L[k][1] f[1]) + L[k][2] f[2], the order of GraspConstraintFilter._pyramid_rows and\n"
"_rows_times_force. Mass observer (every finger touching, |g|^2 > 0): the summed force t\n"
"(finger by finger), m = -((t0 g0 + t1 g1) + t2 g2) / |g|^2 held in [0.2, 5] x the guess,\n"
"mass[0] += k (m - mass[0]). Returns how many fingers are only remembered.");

static PyObject *robust_pre_step(PyObject *self, PyObject *args) {
  int n, w, ls, f_hold, f_env, f_pred, f_mass;
  PyObject *objs[16];
  if (!PyArg_ParseTuple(args, "iii(iiii)OOOOOOOOOOOOOOOO", &n, &w, &ls, &f_hold, &f_env,
                        &f_pred, &f_mass, &objs[0], &objs[1], &objs[2], &objs[3], &objs[4],
                        &objs[5], &objs[6], &objs[7], &objs[8], &objs[9], &objs[10],
                        &objs[11], &objs[12], &objs[13], &objs[14], &objs[15]))
    return NULL;
  if (n < 1 || n > MAXN || w < 1 || w > 16 || ls < 1 || ls > MAXLS) {
    PyErr_SetString(PyExc_ValueError, "robust_pre_step: sizes out of range");
    return NULL;
  }
  Py_ssize_t nobs = PyObject_Length(objs[1]);
  if (nobs < 0) return NULL;
  enum { PAR, OBS, IC, ITR, IFO, LAM, TOUCH, REM, OROWS, TROWS, LOST, EE, PR, PFR, PON, MASS };
  const Py_ssize_t len[16] = {9, nobs, n, n * w, 3 * n, 3 * ls, n, n, nobs, n * w, n, n,
                              n * ls, 9 * n, n, 1};
  static const char *names[16] = {"params", "obs", "icontact", "itouchrow", "iforce",
                                  "Lambda", "touch", "remembered", "o_rows", "touch_rows",
                                  "lost_s", "E", "pred_rows", "pred_frames", "pred_on",
                                  "mass"};
  static const int writable[16] = {0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 0, 0, 0, 1};
  Buf buf[16];
  memset(buf, 0, sizeof(buf));
  PyObject *result = NULL;
  void *p[16];
  for (int k = 0; k < 16; k++) {
    p[k] = NULL;
    /* no prediction (or no envelope): unused */
    if (!(f_env && f_pred) && (k == PR || k == PFR || k == PON || k == LAM)) continue;
    if (!f_mass && k == MASS) continue;
    int rc = (k == TOUCH || k == REM || k == PON)
                 ? get_bool(objs[k], &buf[k], len[k], names[k], writable[k])
                 : get_buf(objs[k], &buf[k], len[k], names[k], writable[k]);
    if (rc < 0) goto done;
    p[k] = buf[k].b.buf;
  }
  {
    const double *par = p[PAR], *obs = p[OBS], *ic = p[IC], *itr = p[ITR], *ifo = p[IFO],
                 *lam = p[LAM], *pr = p[PR], *pfr = p[PFR];
    unsigned char *touch = p[TOUCH], *rem = p[REM];
    const unsigned char *pon = p[PON];
    double *orows = p[OROWS], *trows = p[TROWS], *lost = p[LOST], *E = p[EE],
           *mass = p[MASS];
    const double dt = par[0], hold = par[1], decay = par[2];
    if (read_touch(n, w, nobs, obs, ic, itr, touch, "robust_pre_step") < 0) goto done;
    for (int i = 0; i < n; i++) {
      for (int a = 0; a < 3; a++)
        if (!(ifo[3 * i + a] >= 0 && ifo[3 * i + a] < nobs)) {
          PyErr_SetString(PyExc_IndexError, "robust_pre_step: index out of range");
          goto done;
        }
    }
    const int nrem = remember_touch(f_hold, n, w, nobs, obs, itr, touch, dt, hold, trows, lost,
                                    rem, orows);
    if (f_env) {  /* _update_error_envelope, with measured = L f of this step's force */
      for (int i = 0; i < n; i++) {
        double Ei = E[i] * decay;
        if (f_pred) {
          const double t = touch[i] ? 1.0 : 0.0, *R = pfr + 9 * i;
          double f[3], e = 0.0;
          for (int a = 0; a < 3; a++) f[a] = obs[(Py_ssize_t)ifo[3 * i + a]] * t;
          for (int k = 0; k < ls; k++) {
            const double *lk = lam + 3 * k;
            double L[3];
            for (int j = 0; j < 3; j++)
              L[j] = (lk[0] * R[3 * j] + lk[1] * R[3 * j + 1]) + lk[2] * R[3 * j + 2];
            const double me = (L[0] * f[0] + L[1] * f[1]) + L[2] * f[2];
            const double d = pr[i * ls + k] - me;
            if (k == 0)
              e = d;
            else
              e = (e >= d || isnan(e)) ? e : d;                 /* np.max */
          }
          if (pon[i]) Ei = (Ei >= e || isnan(Ei)) ? Ei : e;    /* np.maximum */
        }
        E[i] = (Ei >= 0.0 || isnan(Ei)) ? Ei : 0.0;
      }
    }
    if (f_mass) {  /* _observe_mass with touch: every finger touching */
      int all = 1;
      for (int i = 0; i < n; i++) all = all && touch[i];
      const double *g = par + 3, gg = par[6], k = par[7], guess = par[8];
      if (all && gg != 0.0) {
        double t[3];
        for (int a = 0; a < 3; a++) t[a] = obs[(Py_ssize_t)ifo[a]];
        for (int i = 1; i < n; i++)
          for (int a = 0; a < 3; a++) t[a] += obs[(Py_ssize_t)ifo[3 * i + a]];
        double m = -((t[0] * g[0] + t[1] * g[1]) + t[2] * g[2]) / gg;
        const double lo = 0.2 * guess, hi = 5.0 * guess;
        if (lo > m) m = lo;   /* Python's max(m, lo), then min(., hi) */
        if (hi < m) m = hi;
        mass[0] += k * (m - mass[0]);
      }
    }
    result = PyLong_FromLong(nrem);
  }
done:
  for (int k = 0; k < 16; k++)
    if (buf[k].held) PyBuffer_Release(&buf[k].b);
  return result;
}

PyDoc_STRVAR(robust_post_doc,
"robust_post(rows, ns, m, flags, eps, names, Au, b, slack, Aslip_u, b_model, pred_rows,\n"
"            Ajoint_u, q0, qdd_pred) -> list\n\n"
"After the solve (GraspConstraintFilter.solve), flags (active, prediction, joint): slack =\n"
"Au - b and the names of the rows with slack < 1e-6 (1 + |b|) (returned), the next step's\n"
"pyramid prediction Aslip_u - b_model + eps and joint prediction -Ajoint_u + q0. The products\n"
"A u are NumPy's; this is the elementwise rest, in the reference's order.");

static PyObject *robust_post(PyObject *self, PyObject *args) {
  int rows, ns, m, f_active, f_pred, f_joint;
  double eps;
  PyObject *names, *objs[9];
  if (!PyArg_ParseTuple(args, "iii(iii)dOOOOOOOOOO", &rows, &ns, &m, &f_active, &f_pred,
                        &f_joint, &eps,
                        &names, &objs[0], &objs[1], &objs[2], &objs[3], &objs[4], &objs[5],
                        &objs[6], &objs[7], &objs[8]))
    return NULL;
  if (!PyTuple_Check(names) || PyTuple_GET_SIZE(names) != rows || rows < 1 || ns < 0 ||
      ns > rows || m < 1 || m > MAXM) {
    PyErr_SetString(PyExc_ValueError, "robust_post: names must be a tuple of the rows' names");
    return NULL;
  }
  enum { AU, BB, SL, ASU, BM, PR, AJU, Q0, QDD };
  const Py_ssize_t len[9] = {rows, rows, rows, ns, ns, ns, m, m, m};
  static const char *bn[9] = {"Au", "b", "slack", "Aslip_u", "b_model", "pred_rows",
                              "Ajoint_u", "q0", "qdd_pred"};
  static const int writable[9] = {0, 0, 1, 0, 0, 1, 0, 0, 1};
  Buf buf[9];
  memset(buf, 0, sizeof(buf));
  PyObject *result = NULL;
  double *p[9];
  for (int k = 0; k < 9; k++) {
    p[k] = NULL;
    if ((k <= SL && !f_active) || (k >= ASU && k <= PR && !f_pred) || (k >= AJU && !f_joint))
      continue;
    if (get_buf(objs[k], &buf[k], len[k], bn[k], writable[k]) < 0) goto done;
    p[k] = (double *)buf[k].b.buf;
  }
  {
    const double *Au = p[AU], *b = p[BB];
    double *sl = p[SL];
    PyObject *active = PyList_New(0);
    if (active == NULL) goto done;
    for (int r = 0; r < rows && f_active; r++) {
      sl[r] = Au[r] - b[r];
      if (sl[r] < 1e-6 * (1.0 + fabs(b[r]))) {
        if (PyList_Append(active, PyTuple_GET_ITEM(names, r)) < 0) {
          Py_DECREF(active);
          goto done;
        }
      }
    }
    if (f_pred)
      for (int r = 0; r < ns; r++) p[PR][r] = p[ASU][r] - p[BM][r] + eps;
    if (f_joint)
      for (int j = 0; j < m; j++) p[QDD][j] = -p[AJU][j] + p[Q0][j];
    result = active;
  }
done:
  for (int k = 0; k < 9; k++)
    if (buf[k].held) PyBuffer_Release(&buf[k].b);
  return result;
}

static int get_vec(PyObject *obj, Buf *g, int writable, const char *name);

PyDoc_STRVAR(workspace_row_doc,
"workspace_row(n, m, ns, a_rows_major, params, site_xpos, site_ids, jp, djp, qd, q0, bias, A,\n"
"              r_p, state, a_out, out) -> None\n\n"
"The workspace row of GraspConstraintFilter._with_workspace (its NumPy reference, whose\n"
"operations this does in the same order): the fingertip centroid p = k sum_i tips_i (k = 1/n,\n"
"tips = site_xpos[site_ids]), J_a and its rate the same sums of jp, djp (n x 3 x m), e = p - r_p,\n"
"h = d - |e|, B = -e^T v / |e| + k1 h with v = J_a qd - dr, and the row\n"
"a_out = (e^T J_a / |e|) A[ns:ns+m] (A row-major, or its transpose m x rows when a_rows_major\n"
"is 0), out = (b_row, h, B). params = (k1, k2, nu, workspace_radius, dt); state = (d, whether\n"
"r_prev is set, r_prev (3)), updated in place: d = workspace_radius + |e| at the first call\n"
"(d NaN), dr = (r_p - r_prev) / dt. At |e| < 1e-12: a_out = 0, out = (-1, h, NaN).");

static PyObject *workspace_row(PyObject *self, PyObject *args) {
  int n, m, ns, rows_major;
  PyObject *o[12];
  if (!PyArg_ParseTuple(args, "iiiiOOOOOOOOOOOO", &n, &m, &ns, &rows_major, &o[0], &o[1],
                        &o[2], &o[3], &o[4], &o[5], &o[6], &o[7], &o[8], &o[9], &o[10], &o[11]))
    return NULL;
  if (n < 1 || n > MAXN || m < 1 || m > MAXM || ns < 0) {
    PyErr_SetString(PyExc_ValueError, "workspace_row: n, m or ns out of range");
    return NULL;
  }
  enum { PAR, XPOS, SID, JP, DJP, QD, Q0, BIAS, AA, RP, ST, AOUT };
  static const char *bn[12] = {"params", "site_xpos", "site_ids", "jp", "djp", "qd", "q0",
                               "bias", "A", "r_p", "state", "a_out"};
  Buf g[12];
  int got = 0;
  PyObject *result = NULL;
  PyObject *out = NULL;
  double *p[12];
  for (; got < 12; got++) {
    if (get_vec(o[got], &g[got], got == ST || got == AOUT, bn[got]) < 0) goto done;
    p[got] = (double *)g[got].b.buf;
  }
  {
    const Py_ssize_t len[12] = {5, -1, n, 3 * n * m, 3 * n * m, m, m, m, -1, 3, 5, m};
    for (int k = 0; k < 12; k++)
      if (len[k] >= 0 && g[k].b.len != 8 * len[k]) {
        PyErr_Format(PyExc_ValueError, "workspace_row: %s must have %zd items", bn[k], len[k]);
        goto done;
      }
    const Py_ssize_t nx = g[XPOS].b.len / 24, na = g[AA].b.len / 8;
    const Py_ssize_t rows = na / m;
    if (na % m != 0 || ns + m > rows) {
      PyErr_SetString(PyExc_ValueError, "workspace_row: A must be rows x m with rows >= ns + m");
      goto done;
    }
    for (int i = 0; i < n; i++)
      if (!(p[SID][i] >= 0 && p[SID][i] < (double)nx)) {
        PyErr_SetString(PyExc_ValueError, "workspace_row: a site id out of range");
        goto done;
      }
    const double k1 = p[PAR][0], k2 = p[PAR][1], nu = p[PAR][2], radius = p[PAR][3],
                 dt = p[PAR][4];
    const double k = 1.0 / n;
    double *st = p[ST], *aout = p[AOUT];
    double pc[3], e[3], Ja[3][MAXM], dJa[3][MAXM];
    for (int c = 0; c < 3; c++) {
      pc[c] = p[XPOS][3 * (Py_ssize_t)p[SID][0] + c];
      for (int i = 1; i < n; i++) pc[c] = pc[c] + p[XPOS][3 * (Py_ssize_t)p[SID][i] + c];
      pc[c] = pc[c] * k;
      for (int j = 0; j < m; j++) {
        double s = p[JP][c * m + j], sd = p[DJP][c * m + j];
        for (int i = 1; i < n; i++) {
          s = s + p[JP][(i * 3 + c) * m + j];
          sd = sd + p[DJP][(i * 3 + c) * m + j];
        }
        Ja[c][j] = s * k;
        dJa[c][j] = sd * k;
      }
      e[c] = pc[c] - p[RP][c];
    }
    const double ne = sqrt((e[0] * e[0] + e[1] * e[1]) + e[2] * e[2]);
    if (isnan(st[0])) st[0] = radius + ne;
    double dr[3] = {0.0, 0.0, 0.0};
    if (st[1] != 0.0)
      for (int c = 0; c < 3; c++) dr[c] = (p[RP][c] - st[2 + c]) / dt;
    st[1] = 1.0;
    for (int c = 0; c < 3; c++) st[2 + c] = p[RP][c];
    const double h = st[0] - ne;
    double b_row, B;
    if (ne < 1e-12) {
      for (int j = 0; j < m; j++) aout[j] = 0.0;
      b_row = -1.0;
      B = NAN;
    } else {
      const double inv = 1.0 / ne;
      double eh[3], v[3], dq[3];
      for (int c = 0; c < 3; c++) {
        eh[c] = e[c] * inv;
        double s = Ja[c][0] * p[QD][0], sd = dJa[c][0] * p[QD][0];
        for (int j = 1; j < m; j++) {
          s = s + Ja[c][j] * p[QD][j];
          sd = sd + dJa[c][j] * p[QD][j];
        }
        v[c] = s - dr[c];
        dq[c] = sd;
      }
      const double ev = (eh[0] * v[0] + eh[1] * v[1]) + eh[2] * v[2];
      const double dh = -ev;
      B = dh + k1 * h;
      double eJ[MAXM] = {0.0};
      for (int j = 0; j < m; j++) eJ[j] = (eh[0] * Ja[0][j] + eh[1] * Ja[1][j]) + eh[2] * Ja[2][j];
      const double *A = p[AA];
      for (int c = 0; c < m; c++) {
        /* A[ns + j][c]: row-major A[(ns + j) * m + c]; its transpose At[c * rows + ns + j] */
        double s = eJ[0] * (rows_major ? A[(Py_ssize_t)ns * m + c] : A[(Py_ssize_t)c * rows + ns]);
        for (int j = 1; j < m; j++)
          s = s + eJ[j] * (rows_major ? A[(Py_ssize_t)(ns + j) * m + c]
                                      : A[(Py_ssize_t)c * rows + ns + j]);
        aout[c] = s;
      }
      double t1 = eJ[0] * (p[Q0][0] + p[BIAS][0]);
      for (int j = 1; j < m; j++) t1 = t1 + eJ[j] * (p[Q0][j] + p[BIAS][j]);
      const double t2 = (eh[0] * dq[0] + eh[1] * dq[1]) + eh[2] * dq[2];
      const double vv = (v[0] * v[0] + v[1] * v[1]) + v[2] * v[2];
      b_row = (((nu + t1) + t2) + (vv - ev * ev) / ne - k1 * dh) - k2 * B;
    }
    out = Py_BuildValue("(ddd)", b_row, h, B);
    result = out;
  }
done:
  for (int k = 0; k < got; k++) release(&g[k]);
  return result;
}

/* ------------------------------------------------------------------------------------------
 * Elementwise helpers of the filter step (GraspConstraintFilter.solve): each does what a short
 * NumPy expression does (named in its doc string), with the same IEEE operations, without the
 * temporary arrays and the calls. */

PyDoc_STRVAR(all_ge_doc,
"all_ge(x, lo) -> bool\n\n"
"Whether x[k] >= lo[k] for every k (two float64 arrays of one length; False at a NaN), what\n"
"bool(numpy.all(x >= lo)) says, without the temporary array: the safety filter's test that\n"
"u_nom meets every row and bound.");

static PyObject *all_ge(PyObject *self, PyObject *args) {
  PyObject *xo, *lo;
  if (!PyArg_ParseTuple(args, "OO", &xo, &lo)) return NULL;
  Buf gx, gl;
  if (get_any(xo, &gx, 'd', 0) < 0) return NULL;
  if (get_any(lo, &gl, 'd', 0) < 0) {
    release(&gx);
    return NULL;
  }
  const Py_buffer bx = gx.b, bl = gl.b;
  PyObject *result = NULL;
  if (bx.format == NULL || strcmp(bx.format, "d") != 0 || bl.format == NULL ||
      strcmp(bl.format, "d") != 0 || bx.len != bl.len) {
    PyErr_SetString(PyExc_ValueError, "all_ge: two C-contiguous float64 arrays of one length");
  } else {
    const double *x = (const double *)bx.buf, *l = (const double *)bl.buf;
    int ok = 1;
    for (Py_ssize_t k = 0; k < bx.len / 8 && ok; k++) ok = x[k] >= l[k];
    result = PyBool_FromLong(ok);
  }
  release(&gx);
  release(&gl);
  return result;
}

PyDoc_STRVAR(touch_forces_doc,
"touch_forces(n, obs, icontact, iforce, out[, k]) -> None\n\n"
"out (n x 3) = obs[iforce] * (obs[icontact] > 0.5)[:, None]: the force touch measures, zero\n"
"for a finger that does not touch (the indices as float64, exact small integers). The same\n"
"products as NumPy's (a float times 1.0 or 0.0). With k, that force f low-passed into out\n"
"instead: out = out + k * (f - out), entry by entry (pyramid_align_s).");

static PyObject *touch_forces(PyObject *self, PyObject *args) {
  int n;
  PyObject *objs[4], *gain = NULL;
  if (!PyArg_ParseTuple(args, "iOOOO|O", &n, &objs[0], &objs[1], &objs[2], &objs[3], &gain))
    return NULL;
  double k = 0.0;
  const int lowpass = gain != NULL && gain != Py_None;
  if (lowpass) {
    k = PyFloat_AsDouble(gain);
    if (k == -1.0 && PyErr_Occurred()) return NULL;
  }
  if (n < 1 || n > MAXN) {
    PyErr_SetString(PyExc_ValueError, "touch_forces: n out of range");
    return NULL;
  }
  Buf buf[4];
  memset(buf, 0, sizeof(buf));
  PyObject *result = NULL;
  if (get_any(objs[0], &buf[0], 'd', 0) < 0) goto done;
  if (buf[0].b.format == NULL || strcmp(buf[0].b.format, "d") != 0) {
    PyErr_SetString(PyExc_ValueError, "touch_forces: obs must be float64");
    goto done;
  }
  if (get_buf(objs[1], &buf[1], n, "icontact", 0) < 0 ||
      get_buf(objs[2], &buf[2], 3 * n, "iforce", 0) < 0 ||
      get_buf(objs[3], &buf[3], 3 * n, "out", 1) < 0)
    goto done;
  {
    const double *obs = (const double *)buf[0].b.buf, *ic = (const double *)buf[1].b.buf,
                 *ifo = (const double *)buf[2].b.buf;
    double *out = (double *)buf[3].b.buf;
    const Py_ssize_t nobs = buf[0].b.len / 8;
    for (int k = 0; k < n; k++)
      if (!(ic[k] >= 0 && ic[k] < nobs)) {
        PyErr_SetString(PyExc_IndexError, "touch_forces: a contact index is out of range");
        goto done;
      }
    for (int k = 0; k < 3 * n; k++)
      if (!(ifo[k] >= 0 && ifo[k] < nobs)) {
        PyErr_SetString(PyExc_IndexError, "touch_forces: a force index is out of range");
        goto done;
      }
    for (int i = 0; i < n; i++) {
      const double t = obs[(Py_ssize_t)ic[i]] > 0.5 ? 1.0 : 0.0;
      for (int a = 0; a < 3; a++) {
        const double f = obs[(Py_ssize_t)ifo[3 * i + a]] * t;
        double *o = out + 3 * i + a;
        *o = lowpass ? *o + k * (f - *o) : f;
      }
    }
    Py_INCREF(Py_None);
    result = Py_None;
  }
done:
  for (int k = 0; k < 4; k++)
    if (buf[k].held) PyBuffer_Release(&buf[k].b);
  return result;
}

PyDoc_STRVAR(force_sum_doc,
"force_sum(n, obs, icontact, iforce, out) -> bool\n\n"
"Whether every finger touches (obs[icontact] > 0.5), and then out (3) = obs[iforce].sum(axis=0),\n"
"the summed measured forces of the mass observer, added finger by finger from the first as\n"
"NumPy's reduction over the first axis does (out is not written when a finger does not\n"
"touch). The indices as float64, exact small integers.");

static PyObject *force_sum(PyObject *self, PyObject *args) {
  int n;
  PyObject *objs[4];
  if (!PyArg_ParseTuple(args, "iOOOO", &n, &objs[0], &objs[1], &objs[2], &objs[3])) return NULL;
  if (n < 1 || n > MAXN) {
    PyErr_SetString(PyExc_ValueError, "force_sum: n out of range");
    return NULL;
  }
  Buf buf[4];
  memset(buf, 0, sizeof(buf));
  PyObject *result = NULL;
  if (get_any(objs[0], &buf[0], 'd', 0) < 0) goto done;
  if (buf[0].b.format == NULL || strcmp(buf[0].b.format, "d") != 0) {
    PyErr_SetString(PyExc_ValueError, "force_sum: obs must be float64");
    goto done;
  }
  if (get_buf(objs[1], &buf[1], n, "icontact", 0) < 0 ||
      get_buf(objs[2], &buf[2], 3 * n, "iforce", 0) < 0 ||
      get_buf(objs[3], &buf[3], 3, "out", 1) < 0)
    goto done;
  {
    const double *obs = (const double *)buf[0].b.buf, *ic = (const double *)buf[1].b.buf,
                 *ifo = (const double *)buf[2].b.buf;
    double *out = (double *)buf[3].b.buf;
    const Py_ssize_t nobs = buf[0].b.len / 8;
    int all = 1;
    for (int k = 0; k < 3 * n; k++)
      if (!(ifo[k] >= 0 && ifo[k] < nobs)) {
        PyErr_SetString(PyExc_IndexError, "force_sum: a force index is out of range");
        goto done;
      }
    for (int i = 0; i < n; i++) {
      if (!(ic[i] >= 0 && ic[i] < nobs)) {
        PyErr_SetString(PyExc_IndexError, "force_sum: a contact index is out of range");
        goto done;
      }
      all = all && obs[(Py_ssize_t)ic[i]] > 0.5;
    }
    if (all) {
      double s[3];
      for (int a = 0; a < 3; a++) s[a] = obs[(Py_ssize_t)ifo[a]];
      for (int i = 1; i < n; i++)
        for (int a = 0; a < 3; a++) s[a] += obs[(Py_ssize_t)ifo[3 * i + a]];
      for (int a = 0; a < 3; a++) out[a] = s[a];
    }
    result = PyBool_FromLong(all);
  }
done:
  for (int k = 0; k < 4; k++)
    if (buf[k].held) PyBuffer_Release(&buf[k].b);
  return result;
}

/* A float64 C-contiguous array's buffer (any length), or -1 with the error set. */
static int get_vec(PyObject *obj, Buf *g, int writable, const char *name) {
  if (get_any(obj, g, 'd', writable) < 0) return -1;
  if (g->b.format == NULL || strcmp(g->b.format, "d") != 0) {
    PyErr_Format(PyExc_ValueError, "%s: expected a C-contiguous float64 array", name);
    release(g);
    return -1;
  }
  return 0;
}

PyDoc_STRVAR(align_frames_doc,
"align_frames(n, c0, s0, frames, forces, touch) -> None\n\n"
"Turn each touching contact's frame (frames: n x 3 x 3, columns t1, t2, normal; in place) about\n"
"its normal so that an edge of the pyramid lies along the tangential part of its force\n"
"(forces: n x 3), (c0, s0) = (cos, sin)(pi / l_s): friction.aligned_frames, the same bits.");

static PyObject *align_frames(PyObject *self, PyObject *args) {
  int n;
  double c0, s0;
  PyObject *o[3];
  if (!PyArg_ParseTuple(args, "iddOOO", &n, &c0, &s0, &o[0], &o[1], &o[2])) return NULL;
  if (n < 1 || n > MAXN) {
    PyErr_Format(PyExc_ValueError, "align_frames: n=%d (1..%d)", n, MAXN);
    return NULL;
  }
  Buf g[3];
  memset(g, 0, sizeof(g));
  PyObject *result = NULL;
  if (get_buf(o[0], &g[0], 9 * n, "frames", 1) < 0 || get_buf(o[1], &g[1], 3 * n, "forces", 0) < 0
      || get_bool(o[2], &g[2], n, "touch", 0) < 0)
    goto done;
  {
    double *F = (double *)g[0].b.buf;
    const double *f = (const double *)g[1].b.buf;
    const unsigned char *touch = (const unsigned char *)g[2].b.buf;
    for (int i = 0; i < n; i++) {
      if (!touch[i]) continue;
      double *R = F + 9 * i, t1[3] = {R[0], R[3], R[6]}, t2[3] = {R[1], R[4], R[7]};
      align_tangents(t1, t2, f + 3 * i, c0, s0);
      for (int k = 0; k < 3; k++) {
        R[3 * k] = t1[k];
        R[3 * k + 1] = t2[k];
      }
    }
    Py_INCREF(Py_None);
    result = Py_None;
  }
done:
  for (int k = 0; k < 3; k++) release(&g[k]);
  return result;
}

PyDoc_STRVAR(finite_sum_doc,
"finite_sum(x) -> int\n\n"
"What math.isfinite(x.sum()) says, where it can be told without the sum: 0 when an entry is\n"
"not finite, 1 when every entry is finite and len(x) * max|x| is below the largest double (no\n"
"partial sum, in any order, can overflow), -1 otherwise (the caller then sums).");

static PyObject *finite_sum(PyObject *self, PyObject *arg) {
  Buf g;
  if (get_vec(arg, &g, 0, "finite_sum") < 0) return NULL;
  const double *x = (const double *)g.b.buf;
  const Py_ssize_t len = g.b.len / 8;
  double big = 0.0;
  int finite = 1;
  for (Py_ssize_t k = 0; k < len; k++) {
    const double a = fabs(x[k]);
    if (!isfinite(a)) {
      finite = 0;
      break;
    }
    if (a > big) big = a;
  }
  release(&g);
  if (!finite) return PyLong_FromLong(0);
  return PyLong_FromLong(big < DBL_MAX / (double)(len > 0 ? len : 1) / 2 ? 1 : -1);
}

PyDoc_STRVAR(box_doc,
"box(lo, hi, centre, half, out_lo, out_hi) -> None\n\n"
"out_lo = numpy.maximum(lo, centre - half), out_hi = numpy.minimum(hi, centre + half) (the\n"
"rate-limited torque box; NaN as NumPy's: it propagates).");

static PyObject *box(PyObject *self, PyObject *args) {
  PyObject *o[5];
  double half;
  if (!PyArg_ParseTuple(args, "OOOdOO", &o[0], &o[1], &o[2], &half, &o[3], &o[4])) return NULL;
  Buf g[5];
  Py_buffer b[5];
  int got = 0;
  PyObject *result = NULL;
  for (; got < 5; got++) {
    if (get_vec(o[got], &g[got], got >= 3, "box") < 0) goto done;
    b[got] = g[got].b;
  }
  {
    const Py_ssize_t len = b[0].len;
    for (int k = 1; k < 5; k++)
      if (b[k].len != len) {
        PyErr_SetString(PyExc_ValueError, "box: arrays of one length");
        goto done;
      }
    const double *lo = b[0].buf, *hi = b[1].buf, *c = b[2].buf;
    double *ol = b[3].buf, *oh = b[4].buf;
    for (Py_ssize_t k = 0; k < len / 8; k++) {
      const double l = c[k] - half, h = c[k] + half;
      ol[k] = (lo[k] >= l || isnan(lo[k])) ? lo[k] : l;   /* numpy.maximum */
      oh[k] = (hi[k] <= h || isnan(hi[k])) ? hi[k] : h;   /* numpy.minimum */
    }
    Py_INCREF(Py_None);
    result = Py_None;
  }
done:
  for (int k = 0; k < got; k++) release(&g[k]);
  return result;
}

PyDoc_STRVAR(clip_doc,
"clip(x, lo, hi, out) -> None\n\n"
"out = numpy.minimum(numpy.maximum(x, lo), hi) for scalars lo, hi (NaN as NumPy's).");

static PyObject *clip(PyObject *self, PyObject *args) {
  PyObject *xo, *oo;
  double lo, hi;
  if (!PyArg_ParseTuple(args, "OddO", &xo, &lo, &hi, &oo)) return NULL;
  Buf gx, go;
  if (get_vec(xo, &gx, 0, "clip") < 0) return NULL;
  if (get_vec(oo, &go, 1, "clip") < 0) {
    release(&gx);
    return NULL;
  }
  const Py_buffer bx = gx.b, bo = go.b;
  PyObject *result = NULL;
  if (bx.len != bo.len) {
    PyErr_SetString(PyExc_ValueError, "clip: x and out of one length");
  } else {
    const double *x = bx.buf;
    double *out = bo.buf;
    for (Py_ssize_t k = 0; k < bx.len / 8; k++) {
      const double a = (x[k] >= lo || isnan(x[k])) ? x[k] : lo;
      out[k] = (a <= hi || isnan(a)) ? a : hi;
    }
    Py_INCREF(Py_None);
    result = Py_None;
  }
  release(&gx);
  release(&go);
  return result;
}

PyDoc_STRVAR(qp_pass_doc,
"qp_pass(flags, eps, half, u_max, names, J0, u_nom, x_l, x_u, centre, A, b, h_u, b_model, q0,\n"
"        u, slack, pred_rows, qdd_pred) -> (kind, code, Au, active)\n\n"
"GraspConstraintFilter.solve's QP half in one call, the default's steps in their order, each\n"
"as its own kernel does it: with flags[0] (the rate limit) the box x_l, x_u tightened around\n"
"centre by half (box); u_nom kept when it meets the box and every row A u >= b (the skip test:\n"
"all_ge, with A u by A.dot, NumPy's own product); else min |u - u_nom|^2 s.t. A u >= b, the box,\n"
"by Goldfarb-Idnani from J0 (gi_qp's solve on the same arrays: c = -2 u_nom, P = J0^-T J0^-1),\n"
"again over the full box x_l, x_u when the tightened one is infeasible, the solution clipped to\n"
"+-u_max (clip) and A u by A.dot; then robust_post with flags[1] (the pyramid prediction) and\n"
"flags[2] (the joint one). Writes u, slack (fresh arrays from the caller) and the predictions.\n"
"kind: 0 skipped (u = u_nom), 1 solved, 2 solved over the full box, 3 infeasible over both\n"
"boxes, 4 infeasible (no tightened box); code: the last solve's gi_qp exit code (0 when none\n"
"ran). Au and active (the names with slack < 1e-6 (1 + |b|)) are None when kind >= 3.");

static PyObject *qp_pass(PyObject *self, PyObject *args) {
  (void)self;
  int f_box, f_pred, f_joint;
  double eps, half, u_max;
  PyObject *names, *o[14];
  if (!PyArg_ParseTuple(args, "(iii)dddOOOOOOOOOOOOOOO", &f_box, &f_pred, &f_joint, &eps, &half,
                        &u_max, &names, &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6], &o[7],
                        &o[8], &o[9], &o[10], &o[11], &o[12], &o[13]))
    return NULL;
  enum { J0, UN, XL, XU, CE, AA, BB, HU, BM, Q0, UU, SL, PR, QDD };
  static const char *bn[14] = {"J0", "u_nom", "x_l", "x_u", "centre", "A", "b", "h_u",
                               "b_model", "q0", "u", "slack", "pred_rows", "qdd_pred"};
  static const int writable[14] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1};
  Buf buf[14];
  memset(buf, 0, sizeof(buf));
  int got = 0;
  PyObject *result = NULL, *Au_obj = NULL;
  for (; got < 14; got++)
    if (get_vec(o[got], &buf[got], writable[got], bn[got]) < 0) goto done;
  {
    const Py_ssize_t m = buf[UN].b.len / 8, rows = buf[BB].b.len / 8, ns = buf[BM].b.len / 8;
    const Py_ssize_t len[14] = {m * m, m, m, m, m, rows * m, rows, rows, ns, m, m, rows, ns, m};
    for (int k = 0; k < 14; k++)
      if (buf[k].b.len != 8 * len[k]) {
        PyErr_Format(PyExc_ValueError, "qp_pass: %s has %zd items, expected %zd", bn[k],
                     buf[k].b.len / 8, len[k]);
        goto done;
      }
    if (m < 1 || m > MAXM || rows < 1 || ns + m > rows || !PyTuple_Check(names) ||
        PyTuple_GET_SIZE(names) != rows) {
      PyErr_SetString(PyExc_ValueError,
                      "qp_pass: 1 <= m <= 16 joints, b_model's rows and the q_max rows within "
                      "A's, and a tuple of the rows' names");
      goto done;
    }
    const double *un = buf[UN].b.buf, *xl0 = buf[XL].b.buf, *xu0 = buf[XU].b.buf,
                 *ce = buf[CE].b.buf, *b = buf[BB].b.buf;
    double *u = buf[UU].b.buf;
    double xl[MAXM], xu[MAXM], c[MAXM], x[MAXM];
    for (Py_ssize_t k = 0; k < m; k++) {
      xl[k] = xl0[k];
      xu[k] = xu0[k];
    }
    if (f_box)       /* box: numpy.maximum(lo, centre - half), numpy.minimum(hi, centre + half) */
      for (Py_ssize_t k = 0; k < m; k++) {
        const double l = ce[k] - half, h = ce[k] + half;
        xl[k] = (xl0[k] >= l || isnan(xl0[k])) ? xl0[k] : l;
        xu[k] = (xu0[k] <= h || isnan(xu0[k])) ? xu0[k] : h;
      }
    int kind = -1, code = 0, ok = 1;
    for (Py_ssize_t k = 0; k < m && ok; k++) ok = un[k] >= xl[k];    /* all_ge(u, xl) */
    for (Py_ssize_t k = 0; k < m && ok; k++) ok = xu[k] >= un[k];    /* all_ge(xu, u) */
    if (ok) {
      Au_obj = PyObject_CallMethod(o[AA], "dot", "O", o[UN]);
      if (Au_obj == NULL) goto done;
      Buf ga;
      if (get_vec(Au_obj, &ga, 0, "A.dot(u)") < 0) goto done;
      const double *Au = ga.b.buf;
      for (Py_ssize_t r = 0; r < rows && ok; r++) ok = Au[r] >= b[r];
      release(&ga);
      if (ok) {
        kind = 0;
        for (Py_ssize_t k = 0; k < m; k++) u[k] = un[k];
      } else {
        Py_CLEAR(Au_obj);
      }
    }
    if (kind < 0) {
      for (Py_ssize_t k = 0; k < m; k++) c[k] = -2.0 * un[k];
      int iters = 0;
      code = gi_run((int)m, (int)rows, buf[J0].b.buf, c, buf[AA].b.buf, b, buf[HU].b.buf, xl,
                    xu, 1000, FEAS_TOL, x, &iters);
      kind = 1;
      if (code > 0 && f_box) {     /* infeasible within the rate limit: the full torque range */
        code = gi_run((int)m, (int)rows, buf[J0].b.buf, c, buf[AA].b.buf, b, buf[HU].b.buf,
                      xl0, xu0, 1000, FEAS_TOL, x, &iters);
        kind = 2;
      }
      if (code < 0) {
        PyErr_NoMemory();
        goto done;
      }
      if (code > 0) {
        result = Py_BuildValue("(iiOO)", f_box ? 3 : 4, code, Py_None, Py_None);
        goto done;
      }
      for (Py_ssize_t k = 0; k < m; k++) {       /* clip: minimum(maximum(x, -u_max), u_max) */
        const double a = (x[k] >= -u_max || isnan(x[k])) ? x[k] : -u_max;
        u[k] = (a <= u_max || isnan(a)) ? a : u_max;
      }
      Au_obj = PyObject_CallMethod(o[AA], "dot", "O", o[UU]);
      if (Au_obj == NULL) goto done;
    }
    /* robust_post: slack, the active names, the next step's predictions */
    Buf ga;
    if (get_vec(Au_obj, &ga, 0, "A.dot(u)") < 0) goto done;
    if (ga.b.len != 8 * rows) {
      release(&ga);
      PyErr_SetString(PyExc_ValueError, "qp_pass: A.dot(u) is not of A's rows");
      goto done;
    }
    const double *Au = ga.b.buf;
    double *sl = buf[SL].b.buf;
    PyObject *active = PyList_New(0);
    if (active == NULL) {
      release(&ga);
      goto done;
    }
    for (Py_ssize_t r = 0; r < rows; r++) {
      sl[r] = Au[r] - b[r];
      if (sl[r] < 1e-6 * (1.0 + fabs(b[r])) &&
          PyList_Append(active, PyTuple_GET_ITEM(names, r)) < 0) {
        Py_DECREF(active);
        release(&ga);
        goto done;
      }
    }
    if (f_pred) {
      const double *bm = buf[BM].b.buf;
      double *pr = buf[PR].b.buf;
      for (Py_ssize_t r = 0; r < ns; r++) pr[r] = Au[r] - bm[r] + eps;
    }
    if (f_joint) {
      const double *q0 = buf[Q0].b.buf;
      double *qdd = buf[QDD].b.buf;
      for (Py_ssize_t j = 0; j < m; j++) qdd[j] = -Au[ns + j] + q0[j];
    }
    release(&ga);
    result = Py_BuildValue("(iiON)", kind, code, Au_obj, active);
  }
done:
  Py_XDECREF(Au_obj);
  for (int k = 0; k < got; k++) release(&buf[k]);
  return result;
}

static PyMethodDef methods[] = {
    {"finite_sum", finite_sum, METH_O, finite_sum_doc},
    {"box", box, METH_VARARGS, box_doc},
    {"clip", clip, METH_VARARGS, clip_doc},
    {"force_sum", force_sum, METH_VARARGS, force_sum_doc},
    {"all_ge", all_ge, METH_VARARGS, all_ge_doc},
    {"touch_forces", touch_forces, METH_VARARGS, touch_forces_doc},
    {"cbf_rows", cbf_rows, METH_VARARGS, cbf_rows_doc},
    {"robust_terms", robust_terms, METH_VARARGS, robust_terms_doc},
    {"robust_pre", robust_pre, METH_VARARGS, robust_pre_doc},
    {"robust_pre_step", robust_pre_step, METH_VARARGS, robust_pre_step_doc},
    {"robust_post", robust_post, METH_VARARGS, robust_post_doc},
    {"workspace_row", workspace_row, METH_VARARGS, workspace_row_doc},
    {"qp_pass", qp_pass, METH_VARARGS, qp_pass_doc},
    {"align_frames", align_frames, METH_VARARGS, align_frames_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_cbf_rows",
    "Compiled constraint rows of the safety filter (see blindgrasp_gym.wrappers.cbf_rows).", -1,
    methods};

PyMODINIT_FUNC PyInit__cbf_rows(void) {
#ifdef CBF_NUMPY
  import_array();
  if (cube_exponent == NULL) {
    PyObject *three = PyArray_SimpleNew(0, NULL, NPY_DOUBLE);
    if (three == NULL) return NULL;
    *(double *)PyArray_DATA((PyArrayObject *)three) = 3.0;
    PyArray_CLEARFLAGS((PyArrayObject *)three, NPY_ARRAY_WRITEABLE);
    cube_exponent = three;
  }
#else
  if (cube_exponent == NULL && (cube_exponent = PyLong_FromLong(3)) == NULL) return NULL;
#endif
  return PyModule_Create(&module);
}
