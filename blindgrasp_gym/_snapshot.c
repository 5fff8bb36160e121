/* Compiled per-step snapshot of BlindGraspEnv: the env's hot path in C.
 *
 * This is the same computation as the Python reference path of
 * blindgrasp_gym/envs/blind_grasp.py (TactileReader.sample, task_state_floats, the termination,
 * cost, reward and privileged-info quantities). It takes plain arrays: the MuJoCo bindings'
 * public NumPy views of the simulator state (sensordata, site_xpos, ..., contact.geom, efc_vel),
 * never the mjData struct, so it needs no MuJoCo headers and works with any MuJoCo version whose
 * bindings expose those arrays. Every index is checked against the arrays' lengths. A test
 * checks both paths agree over rollouts (blindgrasp_gym/sensing/snapshot.py documents the layout
 * of the parameter and output arrays).
 *
 * Thesis references: contact force/normal conventions (3.1)-(3.2); fingertip surface
 * coordinates xi = (asin(y/R), atan2(-z, -x)) and the workspace -pi/2 < a < pi/2, -pi < b < 0 of
 * section 6.5.1; task-frame state x = (p_a, gamma_a) of (4.10)-(4.12).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>

#define CONTACT_DIM 17 /* found, force(3), torque(3), dist, pos(3), normal(3), tangent(3) */
#define ROW 15         /* tactile channels per finger (TACTILE_FIELDS) */
#define OBJ 16         /* pos(3), com(3), quat(4), linvel(3), angvel(3) */
#define HALF_PI 1.57079632679489661923
#define PI 3.14159265358979323846

/* Integer layout (int32 array), fixed header; per-finger arrays follow at I_FINGERS. */
enum {
  I_N, I_M, I_TACTILE, I_OBJ_BODY, I_OBJ_QADR, I_OBJ_DADR,
  I_FRAME0, I_FRAME1, I_FRAME2, I_WARN_ID0, I_WARN_ID1, I_WARN_ID2,
  I_WARN0_0, I_WARN0_1, I_WARN0_2,
  I_OFF_OBS, I_OFF_ROWS, I_OFF_POINT, I_OFF_MARGIN, I_OFF_BETA, I_OFF_FOUND, I_OFF_SLIP,
  I_OFF_JMARGIN, I_OFF_OBJ, I_OFF_TORQUE, I_OUT_SIZE,
  I_FINGERS /* then sensor_adr[n], tip_site[n], tip_geom[n] */
};

/* Float layout (float64 array), fixed header; per-finger/per-joint arrays follow at F_ARRAYS. */
enum {
  F_SLIP_SPEED, F_LENGTH, F_UMAX, F_DROP, F_REL0, F_R0 = F_REL0 + 3,
  F_ARRAYS = F_R0 + 9 /* then radii[n], q_lo[m], q_hi[m], q_lo0[m], q_hi0[m] */
};

static const char *layout_doc =
    "layout mismatch: rebuild the parameter arrays with blindgrasp_gym.sensing.snapshot";

typedef struct {
  Py_buffer b;
  int held;
} Buf;

static int get_buf(PyObject *obj, Buf *buf, const char *fmt, Py_ssize_t min_len,
                   const char *name, int writable) {
  buf->held = 0;
  if (PyObject_GetBuffer(obj, &buf->b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT |
                                           (writable ? PyBUF_WRITABLE : 0)) < 0)
    return -1;
  buf->held = 1;
  Py_ssize_t item = fmt[0] == 'i' ? 4 : 8;
  if (buf->b.format == NULL || strcmp(buf->b.format, fmt) != 0 || buf->b.itemsize != item ||
      buf->b.len / item < min_len) {
    PyErr_Format(PyExc_ValueError, "%s: expected a C-contiguous '%s' array of at least %zd "
                 "items; %s", name, fmt, min_len, layout_doc);
    return -1;
  }
  return 0;
}

static void release(Buf *buf) {
  if (buf->held) PyBuffer_Release(&buf->b);
  buf->held = 0;
}

/* The privileged info entries built here, as fresh arrays (interned keys made at import). */
/* In the order of the Python path's info; the scalars the caller fills in (time, failure, cost,
 * object mass, name, friction) are inserted as None so that the key order is the same. */
enum { K_TIME, K_FAILURE, K_COST, K_POS, K_COM, K_QUAT, K_LINVEL, K_ANGVEL, K_MASS, K_NAME,
       K_FRICTION, K_FOUND, K_POINTS, K_NORMALS, K_FORCES, K_BETA, K_SLIP, K_MARGIN, K_JMARGIN,
       K_TORQUE, K_COUNT };
static const char *info_keys[K_COUNT] = {
    "time", "failure", "cost", "object_pos", "object_com", "object_quat", "object_linvel",
    "object_angvel", "object_mass", "object_name", "friction", "contact_found",
    "contact_points", "contact_normals", "contact_forces", "required_friction", "slip",
    "contact_margin", "joint_margin", "torque"};
static PyObject *info_key_obj[K_COUNT];

/* A new float64 array of shape (d0,) or (d0, d1) holding rows of `width` values taken every
 * `stride` doubles from src. */
static PyObject *new_f64(const double *src, npy_intp d0, npy_intp d1, int stride) {
  npy_intp dims[2] = {d0, d1};
  PyObject *a = PyArray_SimpleNew(d1 ? 2 : 1, dims, NPY_FLOAT64);
  if (!a) return NULL;
  double *dst = (double *)PyArray_DATA((PyArrayObject *)a);
  if (!d1) {
    memcpy(dst, src, d0 * sizeof(double));
  } else {
    for (npy_intp i = 0; i < d0; i++) memcpy(dst + i * d1, src + i * stride, d1 * sizeof(double));
  }
  return a;
}

static PyObject *new_bool(const double *src, npy_intp n) {
  npy_intp dims[1] = {n};
  PyObject *a = PyArray_SimpleNew(1, dims, NPY_BOOL);
  if (!a) return NULL;
  npy_bool *dst = (npy_bool *)PyArray_DATA((PyArrayObject *)a);
  for (npy_intp i = 0; i < n; i++) dst[i] = src[i] > 0.5;
  return a;
}

static int put_none(PyObject *dict, int key) {
  return PyDict_SetItem(dict, info_key_obj[key], Py_None);
}

static int put(PyObject *dict, int key, PyObject *value) {
  if (!value) return -1;
  int rc = PyDict_SetItem(dict, info_key_obj[key], value);
  Py_DECREF(value);
  return rc;
}

/* The observation (float32) and the info dict of arrays from the regions of `out`. */
static int make_objects(const int *IL, const double *out, PyObject **obs, PyObject **info) {
  const int n = IL[I_N], m = IL[I_M];
  npy_intp nobs = IL[I_OFF_ROWS] - IL[I_OFF_OBS];
  *obs = PyArray_SimpleNew(1, &nobs, NPY_FLOAT32);
  *info = PyDict_New();
  if (!*obs || !*info) return -1;
  float *o = (float *)PyArray_DATA((PyArrayObject *)*obs);
  const double *src = out + IL[I_OFF_OBS];
  for (npy_intp k = 0; k < nobs; k++) o[k] = (float)src[k];
  const double *ob = out + IL[I_OFF_OBJ], *rows = out + IL[I_OFF_ROWS];
  PyObject *D = *info;
  if (put_none(D, K_TIME) < 0 || put_none(D, K_FAILURE) < 0 || put_none(D, K_COST) < 0 ||
      put(D, K_POS, new_f64(ob, 3, 0, 0)) < 0 || put(D, K_COM, new_f64(ob + 3, 3, 0, 0)) < 0 ||
      put(D, K_QUAT, new_f64(ob + 6, 4, 0, 0)) < 0 ||
      put(D, K_LINVEL, new_f64(ob + 10, 3, 0, 0)) < 0 ||
      put(D, K_ANGVEL, new_f64(ob + 13, 3, 0, 0)) < 0 || put_none(D, K_MASS) < 0 ||
      put_none(D, K_NAME) < 0 || put_none(D, K_FRICTION) < 0 ||
      put(D, K_FOUND, new_bool(out + IL[I_OFF_FOUND], n)) < 0 ||
      put(D, K_POINTS, new_f64(out + IL[I_OFF_POINT], n, 3, 3)) < 0 ||
      put(D, K_NORMALS, new_f64(rows + 6, n, 3, ROW)) < 0 ||
      put(D, K_FORCES, new_f64(rows + 9, n, 3, ROW)) < 0 ||
      put(D, K_BETA, new_f64(out + IL[I_OFF_BETA], n, 0, 0)) < 0 ||
      put(D, K_SLIP, new_bool(out + IL[I_OFF_SLIP], n)) < 0 ||
      put(D, K_MARGIN, new_f64(out + IL[I_OFF_MARGIN], n, 0, 0)) < 0 ||
      put(D, K_JMARGIN, new_f64(out + IL[I_OFF_JMARGIN], m, 0, 0)) < 0 ||
      put(D, K_TORQUE, new_f64(out + IL[I_OFF_TORQUE], m, 0, 0)) < 0)
    return -1;
  return 0;
}

/* The regions of `out` fit in it and the observation has its documented size. */
static int layout_ok(const int *IL, int n, int m) {
  const int size = IL[I_OUT_SIZE];
  const int region[][2] = {{I_OFF_ROWS, ROW * n}, {I_OFF_POINT, 3 * n}, {I_OFF_MARGIN, n},
                           {I_OFF_BETA, n},       {I_OFF_FOUND, n},     {I_OFF_SLIP, n},
                           {I_OFF_JMARGIN, m},    {I_OFF_OBJ, OBJ},     {I_OFF_TORQUE, m}};
  if (m < 1 || m > 64 || IL[I_OFF_OBS] < 0) return 0;
  if (IL[I_OFF_ROWS] - IL[I_OFF_OBS] != 2 * m + (IL[I_TACTILE] ? ROW * n : 0) + 18) return 0;
  for (size_t k = 0; k < sizeof(region) / sizeof(region[0]); k++) {
    const int off = IL[region[k][0]];
    if (off < 0 || off + region[k][1] > size) return 0;
  }
  return 1;
}

/* (4.11) axes rho_x, rho_y, rho_z of the virtual frame from three fingertip points. */
static void frame_axes(const double *p1, const double *p2, const double *p3, double *rx,
                       double *ry, double *rz) {
  double uy[3] = {p1[0] - p2[0], p1[1] - p2[1], p1[2] - p2[2]};
  double k = 1.0 / sqrt(uy[0] * uy[0] + uy[1] * uy[1] + uy[2] * uy[2]);
  for (int i = 0; i < 3; i++) ry[i] = uy[i] * k;
  double a[3] = {p3[0] - p1[0], p3[1] - p1[1], p3[2] - p1[2]};
  double b[3] = {p2[0] - p1[0], p2[1] - p1[1], p2[2] - p1[2]};
  double uz[3] = {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                  a[0] * b[1] - a[1] * b[0]};
  k = 1.0 / sqrt(uz[0] * uz[0] + uz[1] * uz[1] + uz[2] * uz[2]);
  for (int i = 0; i < 3; i++) rz[i] = uz[i] * k;
  rx[0] = ry[1] * rz[2] - ry[2] * rz[1];
  rx[1] = ry[2] * rz[0] - ry[0] * rz[2];
  rx[2] = ry[0] * rz[1] - ry[1] * rz[0];
}

/* (4.10)-(4.12) x = (p_a, gamma_a), gamma_a parameterising R0^T R_pa (R0 row-major). */
static void task_state(const double *p1, const double *p2, const double *p3, const double *R0,
                       double *x) {
  double rx[3], ry[3], rz[3];
  frame_axes(p1, p2, p3, rx, ry, rz);
  double c[3][3]; /* column i of R0 */
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++) c[i][j] = R0[3 * j + i];
#define DOT(u, v) ((u)[0] * (v)[0] + (u)[1] * (v)[1] + (u)[2] * (v)[2])
  double m00 = DOT(c[0], rx), m01 = DOT(c[0], ry), m02 = DOT(c[0], rz);
  double m12 = DOT(c[1], rz), m22 = DOT(c[2], rz);
#undef DOT
  x[0] = (p1[0] + p2[0] + p3[0]) / 3.0;
  x[1] = (p1[1] + p2[1] + p3[1]) / 3.0;
  x[2] = (p1[2] + p2[2] + p3[2]) / 3.0;
  x[3] = atan2(-m12, m22);
  x[4] = asin(fmin(1.0, fmax(-1.0, m02)));
  x[5] = atan2(-m01, m00);
}

/* The simulator arrays of one step, from the bindings' public views (read(arrays, ...)). */
enum { A_SENSORDATA, A_SITE_XPOS, A_SITE_XMAT, A_XPOS, A_XIPOS, A_XMAT, A_QPOS, A_QVEL, A_CTRL,
       A_WARNING, A_CONTACT_GEOM, A_CONTACT_EFC, A_EFC_VEL, A_COUNT };
static const char *array_names[A_COUNT] = {
    "sensordata", "site_xpos", "site_xmat", "xpos", "xipos", "xmat", "qpos", "qvel", "ctrl",
    "warning.number", "contact.geom", "contact.efc_address", "efc_vel"};

typedef struct {
  Py_buffer b[A_COUNT];
  int held[A_COUNT];
  const double *f[A_COUNT]; /* float64 arrays (C-contiguous) */
  Py_ssize_t len[A_COUNT];  /* items (float arrays) or rows (int arrays) */
} Sim;

static void sim_release(Sim *S) {
  for (int k = 0; k < A_COUNT; k++)
    if (S->held[k]) PyBuffer_Release(&S->b[k]);
  memset(S->held, 0, sizeof(S->held));
}

/* The int32 item (row, col) of a strided 1-D or 2-D view. */
static int ival(const Sim *S, int k, Py_ssize_t row, Py_ssize_t col) {
  const Py_buffer *b = &S->b[k];
  const char *p = (const char *)b->buf + row * b->strides[0];
  if (b->ndim == 2) p += col * b->strides[1];
  return *(const int *)p;
}

/* Fill S from the tuple `arrays` (float64 C-contiguous views for the state arrays; int32 views,
 * possibly strided, for warning.number, contact.geom and contact.efc_address). */
static int sim_from(PyObject *arrays, Sim *S) {
  memset(S, 0, sizeof(*S));
  if (!PyTuple_Check(arrays) || PyTuple_GET_SIZE(arrays) != A_COUNT) {
    PyErr_Format(PyExc_TypeError, "arrays: expected a tuple of the %d simulator arrays built by "
                 "blindgrasp_gym.sensing.snapshot.StepSnapshot", A_COUNT);
    return -1;
  }
  for (int k = 0; k < A_COUNT; k++) {
    const int is_int = k == A_WARNING || k == A_CONTACT_GEOM || k == A_CONTACT_EFC;
    const int flags = is_int ? PyBUF_STRIDES | PyBUF_FORMAT
                             : PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (k == A_CTRL ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(PyTuple_GET_ITEM(arrays, k), &S->b[k], flags) < 0) {
      PyErr_Clear();
      PyErr_Format(PyExc_ValueError, "simulator array %s: not a %s buffer", array_names[k],
                   is_int ? "int32" : (k == A_CTRL ? "writable C-contiguous float64"
                                                   : "C-contiguous float64"));
      return -1;
    }
    S->held[k] = 1;
    Py_buffer *b = &S->b[k];
    const char *fmt = b->format ? b->format : "B";
    if (is_int) {
      int ok = (strcmp(fmt, "i") == 0 || strcmp(fmt, "=i") == 0 || strcmp(fmt, "<i") == 0) &&
               b->itemsize == 4 && (b->ndim == 1 || (b->ndim == 2 && k == A_CONTACT_GEOM &&
                                                    b->shape[1] == 2));
      if (!ok) {
        PyErr_Format(PyExc_ValueError, "simulator array %s: expected int32%s, got format '%s' "
                     "with %d dimensions", array_names[k], k == A_CONTACT_GEOM ? " (ncon, 2)" : "",
                     fmt, b->ndim);
        return -1;
      }
      S->len[k] = b->shape[0];
    } else {
      if (strcmp(fmt, "d") != 0 || b->itemsize != 8) {
        PyErr_Format(PyExc_ValueError, "simulator array %s: expected float64, got format '%s'",
                     array_names[k], fmt);
        return -1;
      }
      S->f[k] = (const double *)b->buf;
      S->len[k] = b->len / 8;
    }
  }
  if (S->len[A_CONTACT_EFC] != S->len[A_CONTACT_GEOM]) {
    PyErr_SetString(PyExc_ValueError, "simulator arrays contact.geom and contact.efc_address "
                    "have different lengths (take both from the same data.contact)");
    return -1;
  }
  return 0;
}

/* Every index the layout uses lies inside the simulator arrays. */
static int indices_ok(const Sim *S, const int *IL, int n, int m) {
  const int *sensor_adr = IL + I_FINGERS, *tip_site = sensor_adr + n;
  const Py_ssize_t nsite = S->len[A_SITE_XPOS] / 3, nbody = S->len[A_XPOS] / 3;
  if (S->len[A_SITE_XMAT] != 9 * nsite || S->len[A_XIPOS] != 3 * nbody ||
      S->len[A_XMAT] != 9 * nbody)
    return 0;
  if (2 * m > S->len[A_SENSORDATA] || m > S->len[A_CTRL]) return 0;
  for (int i = 0; i < n; i++)
    if (sensor_adr[i] < 0 || sensor_adr[i] + CONTACT_DIM > S->len[A_SENSORDATA] ||
        tip_site[i] < 0 || tip_site[i] >= nsite)
      return 0;
  for (int k = 0; k < 3; k++) {
    if (IL[I_FRAME0 + k] < 0 || IL[I_FRAME0 + k] >= nsite) return 0;
    if (IL[I_WARN_ID0 + k] < 0 || IL[I_WARN_ID0 + k] >= S->len[A_WARNING]) return 0;
  }
  const int b = IL[I_OBJ_BODY], qa = IL[I_OBJ_QADR], da = IL[I_OBJ_DADR];
  return b >= 0 && b < nbody && qa >= 0 && qa + 7 <= S->len[A_QPOS] && da >= 0 &&
         da + 6 <= S->len[A_QVEL];
}

/* Tangential sliding speed per fingertip from the contact-constraint velocity efc_vel (normal
 * row first for elliptic cones); the last contact of each fingertip geom wins. */
static void slip_speeds(const Sim *S, int n, const int *tip_geom, double *slip) {
  const double *efc_vel = S->f[A_EFC_VEL];
  const Py_ssize_t nefc = S->len[A_EFC_VEL];
  for (int i = 0; i < n; i++) slip[i] = 0.0;
  for (Py_ssize_t k = 0; k < S->len[A_CONTACT_GEOM]; k++) {
    const int g0 = ival(S, A_CONTACT_GEOM, k, 0), g1 = ival(S, A_CONTACT_GEOM, k, 1);
    int finger = -1;
    for (int i = 0; i < n && finger < 0; i++)
      if (g0 == tip_geom[i]) finger = i;
    for (int i = 0; i < n && finger < 0; i++)
      if (g1 == tip_geom[i]) finger = i;
    const int a = ival(S, A_CONTACT_EFC, k, 0);
    if (finger >= 0 && a >= 0 && a + 2 < nefc)
      slip[finger] = hypot(efc_vel[a + 1], efc_vel[a + 2]);
  }
}

PyDoc_STRVAR(apply_action_doc,
"apply_action(ctrl, action, u_max, nu) -> float\n\n"
"Write the torques ``action`` (1-D float32/float64 buffer of length nu) clipped to +-u_max into\n"
"``ctrl`` (data.ctrl: a writable float64 array of at least nu items) and return max|action_j|. Returns -1.0 without touching ctrl when the action is\n"
"not such a buffer, and NaN when it holds a non-finite value: the caller then validates it\n"
"in Python, which raises the descriptive error.");

static PyObject *snapshot_apply_action(PyObject *self, PyObject *args) {
  PyObject *ctrl_obj, *act_obj;
  double umax;
  Py_ssize_t nu;
  if (!PyArg_ParseTuple(args, "OOdn", &ctrl_obj, &act_obj, &umax, &nu)) return NULL;
  Buf ctrl = {0};
  if (get_buf(ctrl_obj, &ctrl, "d", nu, "ctrl", 1) < 0) return NULL;
  double *dctrl = (double *)ctrl.b.buf;
  Py_buffer b;
  if (PyObject_GetBuffer(act_obj, &b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
    PyErr_Clear();
    release(&ctrl);
    return PyFloat_FromDouble(-1.0);
  }
  int is_f = b.format && strcmp(b.format, "f") == 0 && b.itemsize == 4;
  int is_d = b.format && strcmp(b.format, "d") == 0 && b.itemsize == 8;
  /* The caller passes nu (the model knows it; ctrl may be longer). */
  if (!(is_f || is_d) || b.ndim != 1 || b.shape[0] != nu || nu > 64) {
    PyBuffer_Release(&b);
    release(&ctrl);
    return PyFloat_FromDouble(-1.0);
  }
  double peak = 0.0, v[64];
  for (Py_ssize_t j = 0; j < nu; j++) {
    double x = is_f ? (double)((const float *)b.buf)[j] : ((const double *)b.buf)[j];
    if (!isfinite(x)) {
      PyBuffer_Release(&b);
      release(&ctrl);
      return PyFloat_FromDouble(NAN);
    }
    v[j] = x;
    double ax = fabs(x);
    if (ax > peak) peak = ax;
  }
  PyBuffer_Release(&b);
  /* NumPy clips a float32 array in float32 (the limit rounded to float32): do the same. */
  const double lim = is_f ? (double)(float)umax : umax;
  for (Py_ssize_t j = 0; j < nu; j++) dctrl[j] = fmin(lim, fmax(-lim, v[j]));
  release(&ctrl);
  return PyFloat_FromDouble(peak);
}

PyDoc_STRVAR(read_doc,
"read(arrays, ilayout, fparams, r, lost, dt, out) -> tuple\n\n"
"One coherent snapshot of the simulator after a control period, written into ``out``.\n"
"``arrays`` is the tuple (sensordata, site_xpos, site_xmat, xpos, xipos, xmat, qpos, qvel, ctrl,\n"
"warning.number, contact.geom, contact.efc_address, efc_vel) of the MuJoCo bindings' views\n"
"(StepSnapshot builds it)\n"
"(observation, raw tactile rows, contact points, surface margins, required friction, found\n"
"and slip flags (exactly 0.0 / 1.0, adjacent), joint margins, object state, torques; offsets in ``ilayout``). Updates the per-finger\n"
"contact-loss timers ``lost`` by ``dt`` (s). Returns (unstable, tracking, control, min_margin,\n"
"slipping, joint_violation, all_found, dropped, max_lost, obs, info): obs the float32\n"
"observation, info a new dict of the privileged arrays (fresh arrays each call). When\n"
"unstable is True nothing else is computed and obs, info are None.");

static PyObject *snapshot_read(PyObject *self, PyObject *args) {
  PyObject *arrays, *io, *fo, *ro, *lo, *oo;
  double dt;
  if (!PyArg_ParseTuple(args, "OOOOOdO", &arrays, &io, &fo, &ro, &lo, &dt, &oo)) return NULL;
  Sim sim;
  Buf bi = {0}, bf = {0}, br = {0}, bl = {0}, bo = {0};
  PyObject *result = NULL;
  if (sim_from(arrays, &sim) < 0) goto done;
  if (get_buf(io, &bi, "i", I_FINGERS, "ilayout", 0) < 0) goto done;
  const int *IL = (const int *)bi.b.buf;
  const int n = IL[I_N], m = IL[I_M];
  if (n != 3 && n != 4) {
    PyErr_Format(PyExc_ValueError, "ilayout: %d grasping fingers; 3 or 4 expected", n);
    goto done;
  }
  if (bi.b.len / 4 < I_FINGERS + 3 * n) {
    PyErr_Format(PyExc_ValueError, "ilayout: too short for %d fingers; %s", n, layout_doc);
    goto done;
  }
  if (!layout_ok(IL, n, m)) {
    PyErr_Format(PyExc_ValueError, "ilayout: regions do not fit the output; %s", layout_doc);
    goto done;
  }
  if (get_buf(fo, &bf, "d", F_ARRAYS + n + 4 * m, "fparams", 0) < 0) goto done;
  if (get_buf(ro, &br, "d", 6, "r", 0) < 0) goto done;
  if (get_buf(lo, &bl, "d", n, "lost", 1) < 0) goto done;
  if (get_buf(oo, &bo, "d", IL[I_OUT_SIZE], "out", 1) < 0) goto done;
  if (!indices_ok(&sim, IL, n, m)) {
    PyErr_Format(PyExc_ValueError, "ilayout: an index lies outside the simulator arrays (another "
                 "model's layout?); %s", layout_doc);
    goto done;
  }
  {
    const double *sensordata = sim.f[A_SENSORDATA], *site_xpos = sim.f[A_SITE_XPOS],
                 *site_xmat = sim.f[A_SITE_XMAT], *ctrl = sim.f[A_CTRL];
    const double *F = (const double *)bf.b.buf, *r = (const double *)br.b.buf;
    double *lost = (double *)bl.b.buf, *out = (double *)bo.b.buf;
    const int *sensor_adr = IL + I_FINGERS, *tip_site = sensor_adr + n, *tip_geom = tip_site + n;
    const double *radii = F + F_ARRAYS, *q_lo = radii + n, *q_hi = q_lo + m,
                 *q_lo0 = q_hi + m, *q_hi0 = q_lo0 + m;
    const double thr = F[F_SLIP_SPEED];

    /* MuJoCo flags non-finite or huge qpos/qvel/qacc with these warnings (and resets). */
    for (int w = 0; w < 3; w++)
      if (ival(&sim, A_WARNING, IL[I_WARN_ID0 + w], 0) > IL[I_WARN0_0 + w]) {
        result = Py_BuildValue("(OdddOOOOdOO)", Py_True, 0.0, 0.0, 0.0, Py_False, Py_False,
                               Py_False, Py_False, 0.0, Py_None, Py_None);
        goto done;
      }

    double slip[4];
    slip_speeds(&sim, n, tip_geom, slip);
    double *rows = out + IL[I_OFF_ROWS], *point = out + IL[I_OFF_POINT];
    double *margin = out + IL[I_OFF_MARGIN], *beta = out + IL[I_OFF_BETA];
    double *slipf = out + IL[I_OFF_SLIP], *found = out + IL[I_OFF_FOUND];
    int all_found = 1, slipping = 0;
    double min_margin = INFINITY, max_lost = 0.0;
    for (int i = 0; i < n; i++) {
      const double *S = sensordata + sensor_adr[i];
      double *row = rows + ROW * i;
      if (S[0] < 0.5) {
        memset(row, 0, ROW * sizeof(double));
        point[3 * i] = point[3 * i + 1] = point[3 * i + 2] = 0.0;
        margin[i] = PI;
        beta[i] = 0.0;
        slip[i] = 0.0;
        all_found = 0;
      } else {
        double fn = S[1], f1 = S[2], f2 = S[3];
        const double *p = S + 8, *nrm = S + 11, *t1 = S + 14;
        /* Second tangent t2 = n x t1; force of the fingertip on the object in P. */
        double t2[3] = {nrm[1] * t1[2] - nrm[2] * t1[1], nrm[2] * t1[0] - nrm[0] * t1[2],
                        nrm[0] * t1[1] - nrm[1] * t1[0]};
        double f[3];
        for (int k = 0; k < 3; k++) f[k] = fn * nrm[k] + f1 * t1[k] + f2 * t2[k];
        /* Contact point in F_i, R_pf^T (p - p_f), projected radially onto the sphere. */
        const double *R = site_xmat + 9 * tip_site[i], *pf = site_xpos + 3 * tip_site[i];
        double dp[3] = {p[0] - pf[0], p[1] - pf[1], p[2] - pf[2]};
        double v[3];
        for (int k = 0; k < 3; k++) v[k] = R[k] * dp[0] + R[3 + k] * dp[1] + R[6 + k] * dp[2];
        double vn = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        if (vn == 0.0) vn = 1.0;
        double s = radii[i] / vn;
        double xa = asin(fmax(-1.0, fmin(1.0, v[1] / vn))); /* section 6.5.1 */
        double xb = atan2(-v[2], -v[0]);
        double ft = hypot(f1, f2);
        double vals[ROW] = {1.0, v[0] * s, v[1] * s, v[2] * s, xa, xb, nrm[0], nrm[1], nrm[2],
                            f[0], f[1], f[2], fn, ft, slip[i]};
        memcpy(row, vals, sizeof(vals));
        memcpy(point + 3 * i, p, 3 * sizeof(double));
        margin[i] = fmin(HALF_PI - fabs(xa), fmin(-xb, xb + PI));
        beta[i] = fn > 0 ? ft / fn : (ft > 0 ? INFINITY : 0.0); /* (3.2) */
      }
      found[i] = S[0] < 0.5 ? 0.0 : 1.0;
      slipf[i] = slip[i] > thr ? 1.0 : 0.0;
      if (slip[i] > thr) slipping = 1;
      if (margin[i] < min_margin) min_margin = margin[i];
      lost[i] = S[0] < 0.5 ? lost[i] + dt : 0.0;
      if (lost[i] > max_lost) max_lost = lost[i];
    }

    /* Observation: q, qdot, tactile rows (slip as a 0/1 flag), x, r, e = x - r. */
    double *obs = out + IL[I_OFF_OBS];
    memcpy(obs, sensordata, 2 * m * sizeof(double));
    double *o = obs + 2 * m;
    if (IL[I_TACTILE]) {
      for (int i = 0; i < n; i++) {
        memcpy(o, rows + ROW * i, ROW * sizeof(double));
        o[ROW - 1] = slipf[i];
        o += ROW;
      }
    }
    double x[6];
    task_state(site_xpos + 3 * IL[I_FRAME0], site_xpos + 3 * IL[I_FRAME1],
               site_xpos + 3 * IL[I_FRAME2], F + F_R0, x);
    double e[6];
    for (int k = 0; k < 6; k++) {
      e[k] = x[k] - r[k];
      o[k] = x[k];
      o[6 + k] = r[k];
      o[12 + k] = e[k];
    }

    /* Joint limits (violation beyond MuJoCo's soft-limit penetration) and margins. */
    int joint_violation = 0;
    double *jm = out + IL[I_OFF_JMARGIN];
    for (int j = 0; j < m; j++) {
      double q = sensordata[j];
      if (q < q_lo[j] || q > q_hi[j]) joint_violation = 1;
      jm[j] = fmin(q - q_lo0[j], q_hi0[j] - q);
    }

    /* Privileged object state; free joint: qvel angular part is in the body frame. */
    const int b = IL[I_OBJ_BODY], qa = IL[I_OBJ_QADR], da = IL[I_OBJ_DADR];
    double *ob = out + IL[I_OFF_OBJ];
    const double *xipos = sim.f[A_XIPOS], *qvel = sim.f[A_QVEL];
    memcpy(ob, sim.f[A_XPOS] + 3 * b, 3 * sizeof(double));
    memcpy(ob + 3, xipos + 3 * b, 3 * sizeof(double));
    memcpy(ob + 6, sim.f[A_QPOS] + qa + 3, 4 * sizeof(double));
    memcpy(ob + 10, qvel + da, 3 * sizeof(double));
    const double *Rb = sim.f[A_XMAT] + 9 * b, *w = qvel + da + 3;
    for (int k = 0; k < 3; k++) ob[13 + k] = Rb[3 * k] * w[0] + Rb[3 * k + 1] * w[1] + Rb[3 * k + 2] * w[2];
    const double *c = xipos + 3 * b, *rel0 = F + F_REL0;
    double dx = c[0] - x[0] - rel0[0], dy = c[1] - x[1] - rel0[1], dz = c[2] - x[2] - rel0[2];
    int dropped = sqrt(dx * dx + dy * dy + dz * dz) > F[F_DROP];

    /* Reward terms: tracking -(|e_p| / L + 0.25 |e_gamma|), control -1e-3 |u / u_max|^2. */
    double tracking = -(sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) / F[F_LENGTH] +
                        0.25 * sqrt(e[3] * e[3] + e[4] * e[4] + e[5] * e[5]));
    double control = 0.0, *tq = out + IL[I_OFF_TORQUE];
    for (int j = 0; j < m; j++) {
      tq[j] = ctrl[j];
      double un = ctrl[j] / F[F_UMAX];
      control += un * un;
    }
    control *= -1e-3;
    PyObject *obs_obj = NULL, *info = NULL;
    if (make_objects(IL, out, &obs_obj, &info) < 0) {
      Py_XDECREF(obs_obj);
      Py_XDECREF(info);
      goto done;
    }
    result = Py_BuildValue("(OdddOOOOdNN)", Py_False, tracking, control, min_margin,
                           slipping ? Py_True : Py_False, joint_violation ? Py_True : Py_False,
                           all_found ? Py_True : Py_False, dropped ? Py_True : Py_False,
                           max_lost, obs_obj, info);
  }
done:
  sim_release(&sim);
  release(&bi);
  release(&bf);
  release(&br);
  release(&bl);
  release(&bo);
  return result;
}

static PyMethodDef methods[] = {
    {"apply_action", snapshot_apply_action, METH_VARARGS, apply_action_doc},
    {"read", snapshot_read, METH_VARARGS, read_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_snapshot",
    "Compiled per-step snapshot of BlindGraspEnv (see blindgrasp_gym.sensing.snapshot).", -1,
    methods};

PyMODINIT_FUNC PyInit__snapshot(void) {
  import_array();
  for (int k = 0; k < K_COUNT; k++) {
    info_key_obj[k] = PyUnicode_InternFromString(info_keys[k]);
    if (!info_key_obj[k]) return NULL;
  }
  return PyModule_Create(&module);
}
