/* The nominal hand's per-step terms on plain arrays: the safety filter's compiled twin of the
 * MuJoCo calls mj_kinematics, mj_comPos, mj_comVel, mj_jacSite, mj_jacDot, mj_rne, mj_crb,
 * mj_factorM and mj_solveM on a tree of hinge joints (blindgrasp_gym/models/tree_dynamics.py
 * packs the model's constants; its docstring states the algorithms and the tolerance the tests
 * hold it to against MuJoCo).
 *
 * All spatial quantities are in world coordinates about the world origin: a twist (w, v) moves a
 * point p at v + w x p; a hinge of axis a through anchor c has the motion vector S = (a, c x a).
 *
 * ints  (int32): nb, nv, ns, then body_parent[nb] (-1: the world), body_jnt_adr[nb],
 *                body_jnt_num[nb], body_last_dof[nb] (the last dof moving the body, -1: none),
 *                site_body[ns], site_row[ns] (the row of the (nsite, 3) output), dof_body[nv],
 *                dof_parent[nv] (-1: none)
 * reals (float64): body_pos[3 nb], body_quat[4 nb], body_ipos[3 nb] (the centre of mass),
 *                body_mass[nb], body_inertia[9 nb] (about the centre of mass, in the body's
 *                frame), jnt_pos[3 nv], jnt_axis[3 nv], qpos0[nv], armature[nv], site_pos[3 ns],
 *                site_quat[4 ns], gravity[3]
 * The bodies are those that joints move, each rigid body without a joint folded into the one
 * it is fixed to (tree_dynamics.py), in the order of MuJoCo's tree (parents first).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#include <math.h>
#include <string.h>

#include "_np_doubles.h"
#include "_vec3.h"

static void mat_vec(const double *R, const double *x, double *y) {
    y[0] = R[0] * x[0] + R[1] * x[1] + R[2] * x[2];
    y[1] = R[3] * x[0] + R[4] * x[1] + R[5] * x[2];
    y[2] = R[6] * x[0] + R[7] * x[1] + R[8] * x[2];
}

static void mat_mat(const double *A, const double *B, double *C) {
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            C[3 * i + j] = A[3 * i] * B[j] + A[3 * i + 1] * B[3 + j] + A[3 * i + 2] * B[6 + j];
}

static void quat_mul(const double *a, const double *b, double *r) {
    double t[4];
    t[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3];
    t[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2];
    t[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1];
    t[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0];
    memcpy(r, t, sizeof t);
}

static void quat_mat(const double *q, double *R) {
    double q00 = q[0] * q[0], q01 = q[0] * q[1], q02 = q[0] * q[2], q03 = q[0] * q[3];
    double q11 = q[1] * q[1], q12 = q[1] * q[2], q13 = q[1] * q[3];
    double q22 = q[2] * q[2], q23 = q[2] * q[3], q33 = q[3] * q[3];
    R[0] = q00 + q11 - q22 - q33; R[1] = 2 * (q12 - q03); R[2] = 2 * (q13 + q02);
    R[3] = 2 * (q12 + q03); R[4] = q00 - q11 + q22 - q33; R[5] = 2 * (q23 - q01);
    R[6] = 2 * (q13 - q02); R[7] = 2 * (q23 + q01); R[8] = q00 - q11 - q22 + q33;
}

/* (w, v) x_motion (a, b) = (w x a, w x b + v x a) */
static void motion_cross(const double *w, const double *v, const double *a, const double *b,
                         double *ra, double *rb) {
    double t[3];
    cross(w, a, ra);
    cross(w, b, rb);
    cross(v, a, t);
    rb[0] += t[0]; rb[1] += t[1]; rb[2] += t[2];
}

/* A body's spatial inertia about the world origin, (m, h = m c, I_O): applied to a twist (w, v),
 * the momentum (I_O w + h x v, m v + w x h). */
static void inertia_apply(double m, const double *h, const double *Io, const double *w,
                          const double *v, double *n, double *f) {
    double t[3];
    mat_vec(Io, w, n);
    cross(h, v, t);
    n[0] += t[0]; n[1] += t[1]; n[2] += t[2];
    cross(w, h, t);
    f[0] = m * v[0] + t[0]; f[1] = m * v[1] + t[1]; f[2] = m * v[2] + t[2];
}

/* Newton-Euler force of body k, I A + V x* (I V); (w, v) x* (n, f) = (w x n + v x f, w x f). */
static void body_force(double m, const double *h, const double *Io, const double *w,
                       const double *v, const double *aw, const double *av, double *n, double *f) {
    double ln[3], lf[3], t[3];
    inertia_apply(m, h, Io, aw, av, n, f);
    inertia_apply(m, h, Io, w, v, ln, lf);
    cross(w, ln, t); n[0] += t[0]; n[1] += t[1]; n[2] += t[2];
    cross(v, lf, t); n[0] += t[0]; n[1] += t[1]; n[2] += t[2];
    cross(w, lf, t); f[0] += t[0]; f[1] += t[1]; f[2] += t[2];
}

#define MAXB 64
#define MAXV 32
#define MAXS 8

static PyObject *terms(PyObject *self, PyObject *args) {
    PyObject *o_ints, *o_reals, *o_q, *o_qd, *o_xpos, *o_xmat, *o_jp, *o_jr, *o_djp, *o_djr;
    PyObject *o_minv, *o_bias, *o_grav;
    int with_grav, nsite_out;
    if (!PyArg_ParseTuple(args, "OOOOiiOOOOOOOOO", &o_ints, &o_reals, &o_q, &o_qd, &with_grav,
                          &nsite_out, &o_xpos, &o_xmat, &o_jp, &o_jr, &o_djp, &o_djr, &o_minv,
                          &o_bias, &o_grav))
        return NULL;
    if (!PyArray_Check(o_ints) || PyArray_TYPE((PyArrayObject *)o_ints) != NPY_INT32
        || !PyArray_IS_C_CONTIGUOUS((PyArrayObject *)o_ints) || PyArray_SIZE((PyArrayObject *)o_ints) < 3) {
        PyErr_SetString(PyExc_TypeError, "ints: expected a C-contiguous int32 array (TreeDynamics)");
        return NULL;
    }
    const int *iv = (const int *)PyArray_DATA((PyArrayObject *)o_ints);
    int nb = iv[0], nv = iv[1], ns = iv[2];
    if (nb < 1 || nb > MAXB || nv < 1 || nv > MAXV || ns < 0 || ns > MAXS
        || PyArray_SIZE((PyArrayObject *)o_ints) != 3 + 4 * nb + 2 * ns + 2 * nv) {
        PyErr_SetString(PyExc_ValueError, "ints: not a TreeDynamics layout (sizes out of range)");
        return NULL;
    }
    const int *parent = iv + 3, *jadr = parent + nb, *jnum = jadr + nb, *last = jnum + nb;
    const int *sbody = last + nb, *srow = sbody + ns, *dbody = srow + ns, *dpar = dbody + nv;
    npy_intp nreal = 3 * nb + 4 * nb + 3 * nb + nb + 9 * nb + 3 * nv + 3 * nv + nv + nv
                     + 3 * ns + 4 * ns + 3;
    const double *R = get_doubles(o_reals, nreal, "reals", 0);
    const double *q = R ? get_doubles(o_q, nv, "q", 0) : NULL;
    const double *qd = q ? get_doubles(o_qd, nv, "qd", 0) : NULL;
    double *xpos_o = qd ? get_doubles(o_xpos, 3 * (npy_intp)nsite_out, "site_xpos", 1) : NULL;
    double *xmat_o = xpos_o ? get_doubles(o_xmat, 9 * (npy_intp)nsite_out, "site_xmat", 1) : NULL;
    npy_intp nj = 3 * (npy_intp)ns * nv;
    double *Jp = xmat_o ? get_doubles(o_jp, nj, "jacp", 1) : NULL;
    double *Jr = Jp ? get_doubles(o_jr, nj, "jacr", 1) : NULL;
    double *dJp = Jr ? get_doubles(o_djp, nj, "jacp_dot", 1) : NULL;
    double *dJr = dJp ? get_doubles(o_djr, nj, "jacr_dot", 1) : NULL;
    double *Minv = dJr ? get_doubles(o_minv, (npy_intp)nv * nv, "minv", 1) : NULL;
    double *bias = Minv ? get_doubles(o_bias, nv, "bias", 1) : NULL;
    double *grav = bias ? get_doubles(o_grav, nv, "grav", 1) : NULL;
    if (!grav)
        return NULL;
    for (int s = 0; s < ns; s++)
        if (srow[s] < 0 || srow[s] >= nsite_out || sbody[s] < 0 || sbody[s] >= nb) {
            PyErr_SetString(PyExc_ValueError, "ints: a site row or body out of range");
            return NULL;
        }
    const double *bpos = R, *bquat = bpos + 3 * nb, *bipos = bquat + 4 * nb;
    const double *bmass = bipos + 3 * nb, *binert = bmass + nb;
    const double *jpos = binert + 9 * nb, *jaxis = jpos + 3 * nv, *qpos0 = jaxis + 3 * nv;
    const double *arm = qpos0 + nv, *spos = arm + nv, *squat = spos + 3 * ns;
    const double *g = squat + 4 * ns;

    /* forward kinematics (mj_kinematics' order of operations), the joints' world axes and
     * anchors, the bodies' inertias about the origin, the twists and bias accelerations */
    double X[MAXB][3], Q[MAXB][4], Rm[MAXB][9];
    double ax[MAXV][3], an[MAXV][3], Sb[MAXV][3];     /* a, c, and b = c x a */
    double Wb[MAXV][3], Vb[MAXV][3];                  /* the twist before each joint */
    double bm[MAXB], bh[MAXB][3], bI[MAXB][9];        /* spatial inertia about the origin */
    double W[MAXB][3], V[MAXB][3], AW[MAXB][3], AV[MAXB][3];
    for (int k = 0; k < nb; k++) {
        int p = parent[k];
        double xq[4], xp[3], Rc[9], t[3];
        static const double unit[4] = {1, 0, 0, 0};
        const double *pq = p < 0 ? unit : Q[p];
        if (p < 0) {
            memcpy(xp, bpos + 3 * k, sizeof xp);
        } else {
            mat_vec(Rm[p], bpos + 3 * k, xp);
            xp[0] += X[p][0]; xp[1] += X[p][1]; xp[2] += X[p][2];
        }
        quat_mul(pq, bquat + 4 * k, xq);
        quat_mat(xq, Rc);
        double w[3] = {0, 0, 0}, v[3] = {0, 0, 0}, aw[3] = {0, 0, 0}, av[3] = {0, 0, 0};
        if (p >= 0) {
            memcpy(w, W[p], sizeof w); memcpy(v, V[p], sizeof v);
            memcpy(aw, AW[p], sizeof aw); memcpy(av, AV[p], sizeof av);
        }
        for (int j = jadr[k]; j < jadr[k] + jnum[k]; j++) {
            double ql[4], ang = q[j] - qpos0[j], sa = sin(0.5 * ang), rw[3], rv[3];
            mat_vec(Rc, jaxis + 3 * j, ax[j]);
            mat_vec(Rc, jpos + 3 * j, an[j]);
            an[j][0] += xp[0]; an[j][1] += xp[1]; an[j][2] += xp[2];
            ql[0] = cos(0.5 * ang);
            ql[1] = sa * jaxis[3 * j]; ql[2] = sa * jaxis[3 * j + 1]; ql[3] = sa * jaxis[3 * j + 2];
            quat_mul(xq, ql, xq);
            quat_mat(xq, Rc);
            mat_vec(Rc, jpos + 3 * j, t);
            xp[0] = an[j][0] - t[0]; xp[1] = an[j][1] - t[1]; xp[2] = an[j][2] - t[2];
            cross(an[j], ax[j], Sb[j]);
            memcpy(Wb[j], w, sizeof w); memcpy(Vb[j], v, sizeof v);
            /* the bias acceleration: S_dot q_dot with S_dot = V_before x S */
            motion_cross(w, v, ax[j], Sb[j], rw, rv);
            for (int i = 0; i < 3; i++) {
                aw[i] += rw[i] * qd[j]; av[i] += rv[i] * qd[j];
                w[i] += ax[j][i] * qd[j]; v[i] += Sb[j][i] * qd[j];
            }
        }
        double nq = sqrt(xq[0] * xq[0] + xq[1] * xq[1] + xq[2] * xq[2] + xq[3] * xq[3]);
        if (nq < 1e-15) {
            xq[0] = 1; xq[1] = xq[2] = xq[3] = 0;
        } else if (fabs(nq - 1) > 1e-15) {
            xq[0] /= nq; xq[1] /= nq; xq[2] /= nq; xq[3] /= nq;
        }
        memcpy(Q[k], xq, sizeof xq); memcpy(X[k], xp, sizeof xp);
        quat_mat(xq, Rm[k]);
        memcpy(W[k], w, sizeof w); memcpy(V[k], v, sizeof v);
        memcpy(AW[k], aw, sizeof aw); memcpy(AV[k], av, sizeof av);
        /* inertia: c = x + R ipos; I_c = R I_b R^T; I_O = I_c + m (|c|^2 1 - c c^T) */
        double c[3], RI[9], m = bmass[k];
        const double *Rk = Rm[k], *Ib = binert + 9 * k;
        mat_vec(Rk, bipos + 3 * k, c);
        c[0] += xp[0]; c[1] += xp[1]; c[2] += xp[2];
        mat_mat(Rk, Ib, RI);
        double cc = dot3(c, c);
        for (int i = 0; i < 3; i++)
            for (int l = i; l < 3; l++) {
                double s = RI[3 * i] * Rk[3 * l] + RI[3 * i + 1] * Rk[3 * l + 1]
                           + RI[3 * i + 2] * Rk[3 * l + 2];
                bI[k][3 * i + l] = bI[k][3 * l + i] = s + m * ((i == l ? cc : 0.0) - c[i] * c[l]);
            }
        bm[k] = m;
        bh[k][0] = m * c[0]; bh[k][1] = m * c[1]; bh[k][2] = m * c[2];
    }

    /* the sites: positions, frames, Jacobians and their time derivatives */
    for (int s = 0; s < ns; s++) {
        int k = sbody[s], r = srow[s];
        double *p = xpos_o + 3 * r, Rq[9], pv[3] = {0, 0, 0};
        mat_vec(Rm[k], spos + 3 * s, p);
        p[0] += X[k][0]; p[1] += X[k][1]; p[2] += X[k][2];
        quat_mat(squat + 4 * s, Rq);
        mat_mat(Rm[k], Rq, xmat_o + 9 * r);
        double *jp = Jp + 3 * s * nv, *jr = Jr + 3 * s * nv;
        double *djp = dJp + 3 * s * nv, *djr = dJr + 3 * s * nv;
        memset(jp, 0, 3 * nv * sizeof(double)); memset(jr, 0, 3 * nv * sizeof(double));
        memset(djp, 0, 3 * nv * sizeof(double)); memset(djr, 0, 3 * nv * sizeof(double));
        for (int j = last[k]; j >= 0; j = dpar[j]) {
            double rel[3] = {p[0] - an[j][0], p[1] - an[j][1], p[2] - an[j][2]}, col[3];
            cross(ax[j], rel, col);
            for (int i = 0; i < 3; i++) {
                jp[i * nv + j] = col[i]; jr[i * nv + j] = ax[j][i];
                pv[i] += col[i] * qd[j];
            }
        }
        for (int j = last[k]; j >= 0; j = dpar[j]) {
            /* d/dt a = w_b x a; d/dt [a x (p - c)] = a_dot x (p - c) + a x (p_dot - c_dot),
             * c_dot = v_b + w_b x c (c moves with the frame before the joint) */
            double adot[3], rel[3] = {p[0] - an[j][0], p[1] - an[j][1], p[2] - an[j][2]};
            double cdot[3], t[3], u[3], rv[3];
            cross(Wb[j], ax[j], adot);
            cross(Wb[j], an[j], cdot);
            cdot[0] += Vb[j][0]; cdot[1] += Vb[j][1]; cdot[2] += Vb[j][2];
            rv[0] = pv[0] - cdot[0]; rv[1] = pv[1] - cdot[1]; rv[2] = pv[2] - cdot[2];
            cross(adot, rel, t);
            cross(ax[j], rv, u);
            for (int i = 0; i < 3; i++) {
                djp[i * nv + j] = t[i] + u[i]; djr[i * nv + j] = adot[i];
            }
        }
    }

    /* the bias force (recursive Newton-Euler at q_ddot = 0, gravity as the base's upward
     * acceleration) and, asked for, the gravity torque alone (the same at q_dot = 0) */
    double Fn[MAXB][3], Ff[MAXB][3];
    for (int pass = 0; pass < 1 + (with_grav != 0); pass++) {
        double *out = pass == 0 ? bias : grav;
        int still = pass == 1;
        for (int k = 0; k < nb; k++) {
            static const double zero[3] = {0, 0, 0};
            double gv[3] = {-g[0], -g[1], -g[2]}, av[3];
            if (still) {
                memcpy(av, gv, sizeof av);
                body_force(bm[k], bh[k], bI[k], zero, zero, zero, av, Fn[k], Ff[k]);
            } else {
                for (int i = 0; i < 3; i++) av[i] = AV[k][i] + gv[i];
                body_force(bm[k], bh[k], bI[k], W[k], V[k], AW[k], av, Fn[k], Ff[k]);
            }
        }
        for (int k = nb - 1; k >= 0; k--) {
            int p = parent[k];
            if (p >= 0)
                for (int i = 0; i < 3; i++) { Fn[p][i] += Fn[k][i]; Ff[p][i] += Ff[k][i]; }
        }
        for (int j = 0; j < nv; j++) {
            int k = dbody[j];
            out[j] = dot3(ax[j], Fn[k]) + dot3(Sb[j], Ff[k]);
        }
    }
    if (!with_grav)
        memset(grav, 0, nv * sizeof(double));

    /* the mass matrix (composite rigid bodies, plus the armature) */
    double M[MAXV * MAXV];
    memset(M, 0, sizeof(double) * nv * nv);
    for (int k = nb - 1; k >= 0; k--) {
        int p = parent[k];
        if (p >= 0) {
            bm[p] += bm[k];
            for (int i = 0; i < 3; i++) bh[p][i] += bh[k][i];
            for (int i = 0; i < 9; i++) bI[p][i] += bI[k][i];
        }
    }
    for (int i = 0; i < nv; i++) {
        int k = dbody[i];
        double fn[3], ff[3];
        inertia_apply(bm[k], bh[k], bI[k], ax[i], Sb[i], fn, ff);
        for (int j = i; j >= 0; j = dpar[j]) {
            double mij = dot3(ax[j], fn) + dot3(Sb[j], ff);
            M[i * nv + j] = mij;
            M[j * nv + i] = mij;
        }
        M[i * nv + i] += arm[i];
    }

    /* M = L^T D L along the tree (mj_factorM's elimination, no fill-in), then M^-1 column by
     * column (mj_solveM on the identity) */
    for (int k = nv - 1; k >= 0; k--) {
        if (!(M[k * nv + k] > 0)) {
            PyErr_SetString(PyExc_FloatingPointError, "the nominal mass matrix is not positive definite");
            return NULL;
        }
        for (int i = dpar[k]; i >= 0; i = dpar[i]) {
            double tmp = M[k * nv + i] / M[k * nv + k];
            for (int j = i; j >= 0; j = dpar[j])
                M[i * nv + j] -= tmp * M[k * nv + j];
            M[k * nv + i] = tmp;
        }
    }
    for (int c = 0; c < nv; c++) {
        double x[MAXV];
        memset(x, 0, sizeof(double) * nv);
        x[c] = 1.0;
        for (int k = nv - 1; k >= 0; k--)
            for (int i = dpar[k]; i >= 0; i = dpar[i])
                x[i] -= M[k * nv + i] * x[k];
        for (int k = 0; k < nv; k++)
            x[k] /= M[k * nv + k];
        for (int k = 0; k < nv; k++)
            for (int i = dpar[k]; i >= 0; i = dpar[i])
                x[k] -= M[k * nv + i] * x[i];
        for (int k = 0; k < nv; k++)
            Minv[c * nv + k] = x[k];
    }
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"terms", terms, METH_VARARGS,
     "terms(ints, reals, q, qd, with_grav, nsite, site_xpos, site_xmat, jacp, jacr, jacp_dot, "
     "jacr_dot, minv, bias, grav): the nominal hand's terms at (q, qd), written in place."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_tree_dynamics",
                                    "The nominal hand's per-step terms on plain arrays.", -1,
                                    methods};

PyMODINIT_FUNC PyInit__tree_dynamics(void) {
    import_array();
    return PyModule_Create(&module);
}
