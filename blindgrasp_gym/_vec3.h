/* 3-vectors and the virtual frame (4.11) of three fingertips, shared by the C extensions
 * (_cbf_rows.c, _tree_dynamics.c, _robust_pid.c): plain C, the same additions in the same
 * order wherever they are compiled (ISO C, no FMA contraction). */
#ifndef BLINDGRASP_VEC3_H
#define BLINDGRASP_VEC3_H

#include <math.h>

/* c = a x b (c may be a or b) */
static inline void cross(const double *a, const double *b, double *c) {
  double x = a[1] * b[2] - a[2] * b[1], y = a[2] * b[0] - a[0] * b[2],
         z = a[0] * b[1] - a[1] * b[0];
  c[0] = x;
  c[1] = y;
  c[2] = z;
}

static inline double dot3(const double *a, const double *b) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

/* r = u / |u| and its rate dr = (du - r (r . du)) / |u| */
static inline void unit_rate(const double *u, const double *du, double *r, double *dr) {
  double n = sqrt(dot3(u, u));
  for (int k = 0; k < 3; k++) r[k] = u[k] / n;
  double s = dot3(r, du);
  for (int k = 0; k < 3; k++) dr[k] = (du[k] - r[k] * s) / n;
}

/* (4.11) the virtual frame of p1, p2, p3 moving with v1, v2, v3: R = [rho_x, rho_y, rho_z]
 * (columns, each axis u / |u|) and omega_a = 1/2 sum_k rho_k x rho_k' (w), as
 * grasp.task_frame.virtual_frame_angular_velocity_floats forms it. */
static inline void virtual_frame(const double *p1, const double *p2, const double *p3,
                                 const double *v1, const double *v2, const double *v3,
                                 double R[9], double w[3]) {
  double u[3], du[3], ry[3], dry[3], rz[3], drz[3], ea[3], eb[3], dea[3], deb[3], p[3], q[3];
  for (int k = 0; k < 3; k++) {
    u[k] = p1[k] - p2[k];
    du[k] = v1[k] - v2[k];
    ea[k] = p3[k] - p1[k];
    eb[k] = p2[k] - p1[k];
    dea[k] = v3[k] - v1[k];
    deb[k] = v2[k] - v1[k];
  }
  unit_rate(u, du, ry, dry);
  cross(dea, eb, p);
  cross(ea, deb, q);
  double uz[3], duz[3] = {p[0] + q[0], p[1] + q[1], p[2] + q[2]};
  cross(ea, eb, uz);
  unit_rate(uz, duz, rz, drz);
  double rx[3], a[3], b[3], drx[3], wx[3], wy[3], wz[3];
  cross(ry, rz, rx);
  cross(dry, rz, a);
  cross(ry, drz, b);
  for (int k = 0; k < 3; k++) drx[k] = a[k] + b[k];
  cross(rx, drx, wx);
  cross(ry, dry, wy);
  cross(rz, drz, wz);
  for (int k = 0; k < 3; k++) w[k] = 0.5 * (wx[k] + wy[k] + wz[k]);
  for (int k = 0; k < 3; k++) {
    R[3 * k] = rx[k];
    R[3 * k + 1] = ry[k];
    R[3 * k + 2] = rz[k];
  }
}

#endif
