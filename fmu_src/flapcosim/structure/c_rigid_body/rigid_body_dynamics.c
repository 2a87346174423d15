/* Rigid-body dynamics of the C structural FMU (see rigid_body_dynamics.h).
 *
 * The RK4 is the Lie-group form MuJoCo uses for a free joint: stage velocities are
 * combined linearly and the attitude advances by the rotation of the combined body
 * rate, q <- q * exp(h * omega_b / 2). Using the same scheme (not RK4 on the raw
 * quaternion components) makes this FMU agree with the MuJoCo one to round-off.
 */
#include "rigid_body_dynamics.h"

#include <math.h>
#include <stdio.h>

static void mat_vec(const double a[3][3], const double v[3], double out[3]) {
    for (int i = 0; i < 3; i++) out[i] = a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2];
}

static void mat_t_vec(const double a[3][3], const double v[3], double out[3]) {
    for (int i = 0; i < 3; i++) out[i] = a[0][i] * v[0] + a[1][i] * v[1] + a[2][i] * v[2];
}

static void cross(const double a[3], const double b[3], double out[3]) {
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

static void quat_normalize(double q[4]) {
    double n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    if (n > 0.0) for (int i = 0; i < 4; i++) q[i] /= n;
}

static void quat_to_matrix(const double q_in[4], double r[3][3]) {
    double q[4] = {q_in[0], q_in[1], q_in[2], q_in[3]};
    quat_normalize(q);
    double w = q[0], x = q[1], y = q[2], z = q[3];
    r[0][0] = 1 - 2 * (y * y + z * z); r[0][1] = 2 * (x * y - w * z);     r[0][2] = 2 * (x * z + w * y);
    r[1][0] = 2 * (x * y + w * z);     r[1][1] = 1 - 2 * (x * x + z * z); r[1][2] = 2 * (y * z - w * x);
    r[2][0] = 2 * (x * z - w * y);     r[2][1] = 2 * (y * z + w * x);     r[2][2] = 1 - 2 * (x * x + y * y);
}

static void quat_mul(const double a[4], const double b[4], double out[4]) {
    double r[4];
    r[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3];
    r[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2];
    r[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1];
    r[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0];
    for (int i = 0; i < 4; i++) out[i] = r[i];
}

/* q <- normalize(q) * exp(h * w / 2): rotate by |w| h about w (body axes). */
static void quat_integrate(double q[4], const double w[3], double h) {
    double norm = sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    double rot[4] = {1.0, 0.0, 0.0, 0.0};
    if (norm > 0.0) {
        double half = 0.5 * h * norm, s = sin(half) / norm;
        rot[0] = cos(half); rot[1] = w[0] * s; rot[2] = w[1] * s; rot[3] = w[2] * s;
    }
    quat_normalize(q);
    quat_mul(q, rot, q);
}

int rb_set_mass_properties(RbMassProperties *mp, double mass, const double j6[6], char *msg, int n) {
    /* j6 = (xx, yy, zz, xy, xz, yz): tensor entries. */
    double j[3][3] = {{j6[0], j6[3], j6[4]}, {j6[3], j6[1], j6[5]}, {j6[4], j6[5], j6[2]}};
    if (!(isfinite(mass) && mass > 0.0)) {
        snprintf(msg, n, "mass must be finite and > 0 kg, got %.17g", mass);
        return -1;
    }
    for (int i = 0; i < 6; i++) {
        if (!isfinite(j6[i])) {
            snprintf(msg, n, "inertia has a non-finite entry: (xx, yy, zz, xy, xz, yz) = (%.17g, %.17g, %.17g, %.17g, %.17g, %.17g)",
                     j6[0], j6[1], j6[2], j6[3], j6[4], j6[5]);
            return -1;
        }
    }
    /* Positive definite: Sylvester's leading minors. */
    double m1 = j[0][0], m2 = j[0][0] * j[1][1] - j[0][1] * j[1][0];
    double det = j[0][0] * (j[1][1] * j[2][2] - j[1][2] * j[2][1]) - j[0][1] * (j[1][0] * j[2][2] - j[1][2] * j[2][0]) +
                 j[0][2] * (j[1][0] * j[2][1] - j[1][1] * j[2][0]);
    if (!(m1 > 0.0 && m2 > 0.0 && det > 0.0)) {
        snprintf(msg, n, "inertia is not positive definite: (xx, yy, zz, xy, xz, yz) = (%.17g, %.17g, %.17g, %.17g, %.17g, %.17g)",
                 j6[0], j6[1], j6[2], j6[3], j6[4], j6[5]);
        return -1;
    }
    /* Triangle inequality A + B >= C <=> S = tr(J)/2 I - J (the second moment) is
       positive semidefinite: check all its principal minors, with a round-off margin. */
    double tr = j[0][0] + j[1][1] + j[2][2], s[3][3];
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++) s[a][b] = (a == b ? 0.5 * tr : 0.0) - j[a][b];
    double eps = 1e-12 * tr;
    int ok = s[0][0] >= -eps && s[1][1] >= -eps && s[2][2] >= -eps &&
             s[0][0] * s[1][1] - s[0][1] * s[0][1] >= -eps * tr && s[0][0] * s[2][2] - s[0][2] * s[0][2] >= -eps * tr &&
             s[1][1] * s[2][2] - s[1][2] * s[1][2] >= -eps * tr;
    double sdet = s[0][0] * (s[1][1] * s[2][2] - s[1][2] * s[2][1]) - s[0][1] * (s[1][0] * s[2][2] - s[1][2] * s[2][0]) +
                  s[0][2] * (s[1][0] * s[2][1] - s[1][1] * s[2][0]);
    if (!ok || sdet < -eps * tr * tr) {
        snprintf(msg, n, "inertia violates the triangle inequality A + B >= C of its principal moments: (xx, yy, zz, xy, xz, yz) = (%.17g, %.17g, %.17g, %.17g, %.17g, %.17g)",
                 j6[0], j6[1], j6[2], j6[3], j6[4], j6[5]);
        return -1;
    }
    mp->mass = mass;
    for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++) mp->inertia[a][b] = j[a][b];
    /* Inverse by cofactors (symmetric). */
    mp->inertia_inv[0][0] = (j[1][1] * j[2][2] - j[1][2] * j[2][1]) / det;
    mp->inertia_inv[0][1] = (j[0][2] * j[2][1] - j[0][1] * j[2][2]) / det;
    mp->inertia_inv[0][2] = (j[0][1] * j[1][2] - j[0][2] * j[1][1]) / det;
    mp->inertia_inv[1][0] = mp->inertia_inv[0][1];
    mp->inertia_inv[1][1] = (j[0][0] * j[2][2] - j[0][2] * j[2][0]) / det;
    mp->inertia_inv[1][2] = (j[0][2] * j[1][0] - j[0][0] * j[1][2]) / det;
    mp->inertia_inv[2][0] = mp->inertia_inv[0][2];
    mp->inertia_inv[2][1] = mp->inertia_inv[1][2];
    mp->inertia_inv[2][2] = (j[0][0] * j[1][1] - j[0][1] * j[1][0]) / det;
    return 0;
}

/* Accelerations: a (Earth axes) and d(omega_b)/dt (body axes, Euler's equations). */
static void accelerations(const RbMassProperties *mp, const double quat[4], const double omega_b[3],
                          const double wrench[6], double acc[3], double omega_dot[3]) {
    double r[3][3], m_b[3], jw[3], gyro[3], rhs[3];
    for (int i = 0; i < 3; i++) acc[i] = wrench[i] / mp->mass;
    acc[2] += RB_GRAVITY;
    quat_to_matrix(quat, r);
    mat_t_vec(r, wrench + 3, m_b);
    mat_vec(mp->inertia, omega_b, jw);
    cross(omega_b, jw, gyro);
    for (int i = 0; i < 3; i++) rhs[i] = m_b[i] - gyro[i];
    mat_vec(mp->inertia_inv, rhs, omega_dot);
}

/* Derivative of the state: (vel, omega_b | acc, omega_dot), 12 numbers. */
static void derivative(const RbMassProperties *mp, const RbState *s, const double wrench[6], double f[12]) {
    for (int i = 0; i < 3; i++) { f[i] = s->vel[i]; f[3 + i] = s->omega_b[i]; }
    accelerations(mp, s->quat, s->omega_b, wrench, f + 6, f + 9);
}

/* x0 '+' h * dx: positions along dx's velocity part, velocities along its acceleration part. */
static void advance(const RbState *x0, const double dx[12], double h, RbState *out) {
    *out = *x0;
    for (int i = 0; i < 3; i++) {
        out->pos[i] += dx[i] * h;
        out->vel[i] += dx[6 + i] * h;
        out->omega_b[i] += dx[9 + i] * h;
    }
    quat_integrate(out->quat, dx + 3, h);
}

void rb_rk4_step(const RbMassProperties *mp, RbState *s, const double wrench[6], double h) {
    static const double a[3] = {0.5, 0.5, 1.0};
    static const double b[4] = {1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0};
    double f[4][12], dx[12];
    RbState stage;
    derivative(mp, s, wrench, f[0]);
    for (int i = 1; i < 4; i++) {
        for (int k = 0; k < 12; k++) dx[k] = a[i - 1] * f[i - 1][k];
        advance(s, dx, h, &stage);
        derivative(mp, &stage, wrench, f[i]);
    }
    for (int k = 0; k < 12; k++) dx[k] = b[0] * f[0][k] + b[1] * f[1][k] + b[2] * f[2][k] + b[3] * f[3][k];
    advance(s, dx, h, &stage);
    quat_normalize(stage.quat);
    *s = stage;
}

void rb_to_state12(const RbState *s, double x[12]) {
    double r[3][3];
    quat_to_matrix(s->quat, r);
    /* z-y-x Euler angles, the formulas of flapcosim.conventions.euler_from_matrix. */
    double sin_theta = -r[2][0];
    if (sin_theta > 1.0) sin_theta = 1.0;
    if (sin_theta < -1.0) sin_theta = -1.0;
    double theta = asin(sin_theta), phi, psi;
    if (fabs(sin_theta) < 1.0 - 1e-12) {
        phi = atan2(r[2][1], r[2][2]);
        psi = atan2(r[1][0], r[0][0]);
    } else {
        phi = 0.0;
        psi = atan2(-r[0][1], r[1][1]);
    }
    for (int i = 0; i < 3; i++) { x[i] = s->pos[i]; x[6 + i] = s->vel[i]; }
    x[3] = phi; x[4] = theta; x[5] = psi;
    mat_vec(r, s->omega_b, x + 9);
}

void rb_from_state12(RbState *s, const double x[12]) {
    double hp = 0.5 * x[3], ht = 0.5 * x[4], hy = 0.5 * x[5];
    double cp = cos(hp), sp = sin(hp), ct = cos(ht), st = sin(ht), cy = cos(hy), sy = sin(hy);
    /* q = qz(psi) * qy(theta) * qx(phi), w >= 0 as in conventions.quat_from_matrix. */
    s->quat[0] = cy * ct * cp + sy * st * sp;
    s->quat[1] = cy * ct * sp - sy * st * cp;
    s->quat[2] = cy * st * cp + sy * ct * sp;
    s->quat[3] = sy * ct * cp - cy * st * sp;
    quat_normalize(s->quat);
    if (s->quat[0] < 0.0) for (int i = 0; i < 4; i++) s->quat[i] = -s->quat[i];
    double r[3][3];
    quat_to_matrix(s->quat, r);
    for (int i = 0; i < 3; i++) { s->pos[i] = x[i]; s->vel[i] = x[6 + i]; }
    mat_t_vec(r, x + 9, s->omega_b);
}
