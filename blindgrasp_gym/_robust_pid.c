/* The robust PID law of thesis §4.3 on plain arrays: the compiled twin of
 * RobustPIDPolicy._law (blindgrasp_gym/agents/robust_pid.py, the reference, whose docstring
 * states the equations), for the safety filter's backup, which has the nominal hand's fingertip
 * centres and Jacobians at the measured q already (its own nominal terms of the step).
 *
 *   x, xdot   (4.10)-(4.14) from the frame-defining fingertips (task_state_and_rate_floats)
 *   e         x - r, its orientation part wrapped to (-pi, pi], then scaled to the error limit
 *   T_s sum e (5.14) while outside the tolerance, clipped to the integral limit
 *   u_m       -K_p e - K_i T_s sum e - K_d xdot                                 (4.17)
 *   f         (P^T G)^+ (u_m + m_o g) + k_f (p_a - p_t,i)                      (4.16), (4.21)
 *   u         sum_i J_i^T f_i
 *
 * (P^T G)^+ b = A^T (A A^T)^-1 b with A = P^T G (6 x 3n) solved by Cholesky (the reference uses
 * LU): the same torque to rounding, which the tests hold to 1e-10 relative.
 *
 * consts (float64): K_p[36], K_i[36], K_d[36], weight[6], R0[9], k_f, dt, p_max, g_max
 *                   (<= 0: no error limit), i_lim (<= 0: none), tol_mode (0 none, 1 the norm
 *                   of e, 2 per component), tol[6], has_R0
 * ints (int32): n, m, order[3]
 * law(ints, consts, p[n*3], J[n*3*m], qd[m], r[6], integral[6] (updated), u[m] (written))
 *   -> True when outside the tolerance (the integrator ran), None when A A^T is singular
 *      (u and the integral then untouched).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#include <math.h>

#define MAX_FINGERS 8
#define MAX_JOINTS 64
#define PI_ 3.14159265358979323846  /* np.pi */
#define N_CONSTS (3 * 36 + 6 + 9 + 6 + 6 + 1)

#include "_np_doubles.h"
#include "_vec3.h"

/* Python's float modulo (the sign of the divisor), as NumPy's remainder */
static double py_mod(double a, double b) {
    double m = fmod(a, b);
    if (m != 0.0) {
        if ((b < 0) != (m < 0))
            m += b;
    } else {
        m = copysign(0.0, b);
    }
    return m;
}

static PyObject *law(PyObject *self, PyObject *args) {
    PyObject *o_ints, *o_c, *o_p, *o_J, *o_qd, *o_r, *o_int, *o_u;
    if (!PyArg_ParseTuple(args, "OOOOOOOO", &o_ints, &o_c, &o_p, &o_J, &o_qd, &o_r, &o_int, &o_u))
        return NULL;
    if (!PyArray_Check(o_ints) || PyArray_TYPE((PyArrayObject *)o_ints) != NPY_INT32
        || !PyArray_IS_C_CONTIGUOUS((PyArrayObject *)o_ints)
        || PyArray_SIZE((PyArrayObject *)o_ints) != 5) {
        PyErr_SetString(PyExc_ValueError, "ints: expected a C-contiguous int32 array (n, m, order[3])");
        return NULL;
    }
    const int *iv = (const int *)PyArray_DATA((PyArrayObject *)o_ints);
    const int n = iv[0], m = iv[1];
    if (n < 3 || n > MAX_FINGERS || m < 1 || m > MAX_JOINTS) {
        PyErr_Format(PyExc_ValueError, "ints: n = %d fingers (3..%d), m = %d joints (1..%d)", n,
                     MAX_FINGERS, m, MAX_JOINTS);
        return NULL;
    }
    for (int k = 0; k < 3; k++)
        if (iv[2 + k] < 0 || iv[2 + k] >= n) {
            PyErr_SetString(PyExc_ValueError, "ints: order must index the fingers");
            return NULL;
        }
    const double *c = get_doubles(o_c, N_CONSTS, "consts", 0);
    const double *p = c ? get_doubles(o_p, 3 * n, "p", 0) : NULL;
    const double *J = p ? get_doubles(o_J, 3 * n * m, "J", 0) : NULL;
    const double *qd = J ? get_doubles(o_qd, m, "qd", 0) : NULL;
    const double *r = qd ? get_doubles(o_r, 6, "r", 0) : NULL;
    double *integral = r ? get_doubles(o_int, 6, "integral", 1) : NULL;
    double *u = integral ? get_doubles(o_u, m, "u", 1) : NULL;
    if (!u)
        return NULL;
    const double *Kp = c, *Ki = c + 36, *Kd = c + 72, *weight = c + 108, *R0 = c + 114;
    const double k_f = c[123], dt = c[124], p_max = c[125], g_max = c[126], i_lim = c[127];
    const int tol_mode = (int)c[128];
    const double *tol = c + 129;
    const int has_R0 = c[135] != 0.0;

    /* fingertip velocities v_i = J_i qd (m/s), then x and xdot of the frame fingers */
    double v[MAX_FINGERS][3];
    for (int i = 0; i < n; i++)
        for (int k = 0; k < 3; k++) {
            const double *row = J + (i * 3 + k) * m;
            double s = 0.0;
            for (int j = 0; j < m; j++)
                s += row[j] * qd[j];
            v[i][k] = s;
        }
    const double *p1 = p + 3 * iv[2], *p2 = p + 3 * iv[3], *p3 = p + 3 * iv[4];
    const double *v1 = v[iv[2]], *v2 = v[iv[3]], *v3 = v[iv[4]];
    /* omega_a = 1/2 sum_k rho_k x rho_k' (virtual_frame_angular_velocity_floats) */
    double R_unused[9], w[3];
    virtual_frame(p1, p2, p3, v1, v2, v3, R_unused, w);
    if (has_R0) {
        double w0[3] = {w[0], w[1], w[2]};
        for (int k = 0; k < 3; k++)
            w[k] = R0[0 * 3 + k] * w0[0] + R0[1 * 3 + k] * w0[1] + R0[2 * 3 + k] * w0[2];
    }
    /* the frame's axes as task_state_floats forms them (_frame_axes_floats: u * (1 / |u|)) */
    double uy[3], uz[3], ea[3], eb[3], rx[3], ry[3], rz[3];
    for (int k = 0; k < 3; k++) {
        uy[k] = p1[k] - p2[k];
        ea[k] = p3[k] - p1[k];
        eb[k] = p2[k] - p1[k];
    }
    cross(ea, eb, uz);
    {
        double kk = 1.0 / sqrt(uy[0] * uy[0] + uy[1] * uy[1] + uy[2] * uy[2]);
        for (int k = 0; k < 3; k++)
            ry[k] = uy[k] * kk;
        kk = 1.0 / sqrt(uz[0] * uz[0] + uz[1] * uz[1] + uz[2] * uz[2]);
        for (int k = 0; k < 3; k++)
            rz[k] = uz[k] * kk;
        cross(ry, rz, rx);
    }
    double m00, m01, m02, m12, m22;
    if (has_R0) {   /* M = R0^T R_pa: M[i][j] = (column i of R0) . (column j of R_pa) */
        double c0[3] = {R0[0], R0[3], R0[6]}, c1[3] = {R0[1], R0[4], R0[7]},
               c2[3] = {R0[2], R0[5], R0[8]};
        m00 = dot3(c0, rx);
        m01 = dot3(c0, ry);
        m02 = dot3(c0, rz);
        m12 = dot3(c1, rz);
        m22 = dot3(c2, rz);
    } else {
        m00 = rx[0];
        m01 = ry[0];
        m02 = rz[0];
        m12 = rz[1];
        m22 = rz[2];
    }
    double x[6], dx[6];
    for (int k = 0; k < 3; k++) {
        x[k] = (p1[k] + p2[k] + p3[k]) / 3.0;
        dx[k] = (v1[k] + v2[k] + v3[k]) / 3.0;
    }
    x[3] = atan2(-m12, m22);
    x[4] = asin(fmin(1.0, fmax(-1.0, m02)));
    x[5] = atan2(-m01, m00);
    const double ca = cos(x[3]), sa = sin(x[3]), cb = cos(x[4]), sb = sin(x[4]);
    dx[4] = ca * w[1] + sa * w[2];
    dx[5] = (-sa * w[1] + ca * w[2]) / cb;
    dx[3] = w[0] - sb * dx[5];

    /* the error, its limit, the integrator (5.14) */
    double e[6];
    for (int k = 0; k < 6; k++)
        e[k] = x[k] - r[k];
    for (int k = 3; k < 6; k++)
        e[k] = py_mod(e[k] + PI_, 2 * PI_) - PI_;
    if (p_max > 0) {
        const double lims[2] = {p_max, g_max};
        for (int part = 0; part < 2; part++) {
            double *ep = e + 3 * part;
            double nrm = sqrt(dot3(ep, ep));
            if (nrm > lims[part])
                for (int k = 0; k < 3; k++)
                    ep[k] *= lims[part] / nrm;
        }
    }
    int outside = 1;
    if (tol_mode == 1) {
        double s = 0.0;
        for (int k = 0; k < 6; k++)
            s += e[k] * e[k];
        outside = sqrt(s) >= tol[0];
    } else if (tol_mode == 2) {
        outside = 0;
        for (int k = 0; k < 6; k++)
            outside |= fabs(e[k]) >= tol[k];
    }
    double integ[6];
    for (int k = 0; k < 6; k++) {
        integ[k] = outside ? integral[k] + e[k] * dt : integral[k];
        if (i_lim > 0)
            integ[k] = fmin(fmax(integ[k], -i_lim), i_lim);
    }
    /* u_m + m_o g (4.17), (4.46) */
    double b[6];
    for (int a = 0; a < 6; a++) {
        double sp = 0.0, si = 0.0, sd = 0.0;
        for (int k = 0; k < 6; k++) {
            sp += Kp[a * 6 + k] * e[k];
            si += Ki[a * 6 + k] * integ[k];
            sd += Kd[a * 6 + k] * dx[k];
        }
        b[a] = -sp - si - sd + weight[a];
    }
    /* A = P^T G (6 x 3n): G of (4.19) about p_a, its moment rows through (R0 S(gamma))^T */
    double S[9] = {1.0, 0.0, sin(x[4]), 0.0, ca, -sa * cb, 0.0, sa, ca * cb}, RS[9];
    if (has_R0) {
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++)
                RS[i * 3 + j] = R0[i * 3] * S[j] + R0[i * 3 + 1] * S[3 + j] + R0[i * 3 + 2] * S[6 + j];
    } else {
        for (int k = 0; k < 9; k++)
            RS[k] = S[k];
    }
    const int nc = 3 * n;
    double A[6][3 * MAX_FINGERS];
    for (int i = 0; i < n; i++) {
        const double d0 = p[3 * i] - x[0], d1 = p[3 * i + 1] - x[1], d2 = p[3 * i + 2] - x[2];
        /* the moment block (d)x, then (R0 S)^T (d)x */
        const double Dx[9] = {0.0, -d2, d1, d2, 0.0, -d0, -d1, d0, 0.0};
        for (int a = 0; a < 3; a++)
            for (int k = 0; k < 3; k++) {
                A[a][3 * i + k] = a == k ? 1.0 : 0.0;
                A[3 + a][3 * i + k] = RS[0 * 3 + a] * Dx[0 * 3 + k] + RS[1 * 3 + a] * Dx[1 * 3 + k]
                                      + RS[2 * 3 + a] * Dx[2 * 3 + k];
            }
    }
    /* (A A^T) y = b by Cholesky, f_m = A^T y */
    double L[6][6];
    for (int i = 0; i < 6; i++)
        for (int j = 0; j <= i; j++) {
            double s = 0.0;
            for (int k = 0; k < nc; k++)
                s += A[i][k] * A[j][k];
            for (int k = 0; k < j; k++)
                s -= L[i][k] * L[j][k];
            if (i == j) {
                if (!(s > 1e-300) || !isfinite(s))
                    Py_RETURN_NONE;
                L[i][i] = sqrt(s);
            } else {
                L[i][j] = s / L[j][j];
            }
        }
    double y[6];
    for (int i = 0; i < 6; i++) {
        double s = b[i];
        for (int k = 0; k < i; k++)
            s -= L[i][k] * y[k];
        y[i] = s / L[i][i];
    }
    for (int i = 5; i >= 0; i--) {
        double s = y[i];
        for (int k = i + 1; k < 6; k++)
            s -= L[k][i] * y[k];
        y[i] = s / L[i][i];
    }
    /* f_i = f_m,i + k_f (p_a - p_i), u = sum_i J_i^T f_i */
    for (int j = 0; j < m; j++)
        u[j] = 0.0;
    for (int i = 0; i < n; i++)
        for (int k = 0; k < 3; k++) {
            double f = 0.0;
            for (int a = 0; a < 6; a++)
                f += A[a][3 * i + k] * y[a];
            f += k_f * (x[k] - p[3 * i + k]);
            const double *row = J + (i * 3 + k) * m;
            for (int j = 0; j < m; j++)
                u[j] += row[j] * f;
        }
    for (int k = 0; k < 6; k++)
        integral[k] = integ[k];
    return PyBool_FromLong(outside);
}

static PyMethodDef methods[] = {
    {"law", law, METH_VARARGS,
     "law(ints, consts, p, J, qd, r, integral, u): the robust PID torque, written into u; "
     "True when the integrator ran, None when (P^T G)(P^T G)^T is singular."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_robust_pid",
                                    "The robust PID law of thesis section 4.3 on plain arrays.",
                                    -1, methods};

PyMODINIT_FUNC PyInit__robust_pid(void) {
    import_array();
    return PyModule_Create(&module);
}
