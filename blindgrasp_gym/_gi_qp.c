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

#include "_gi_core.h"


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
  int iters = 0;
  const int code = gi_run(n, q, b[0].b.buf, b[1].b.buf, b[2].b.buf, b[3].b.buf, b[4].b.buf,
                          b[5].b.buf, b[6].b.buf, max_iter, feas_tol, b[7].b.buf, &iters);
  if (code < 0) {
    PyErr_NoMemory();
    goto done;
  }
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
