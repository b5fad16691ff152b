/*
 * chain3d.c -- compiled dynamics kernel of the 3-D flexible chain (flexrobot).
 *
 * A plain C library with a C ABI, loaded by flexrobot.kernel.chain3d through ctypes (no
 * Python.h: any CPython 3 host on the platform can load it), like planar.c.
 *
 * It evaluates the equations of flexrobot.robot3d.model.ChainModel, from the constants that
 * model precomputes (one source for the geometry, the Gram factors and the maps):
 *
 *     q' = B(q) v                                  (paper 3, Eqs. 41b, 76a-d)
 *     M(q) v' + h(q, v) + K q_e = Q*(q) u          (paper 3, Eqs. 57, 76e-l, 78)
 *
 * The kinematic recursion along the chain (paper 3, Eqs. 3, 7, 10, 13; ChainModel.frames)
 * gives each body's origin O, rotation R (body -> inertial), the inertial Jacobians J_O, J_W
 * (3 x nv) and, with v, the angular velocity W and the velocity-product accelerations a_O,
 * alpha. Each virtual point c of body i (ChainModel._virtual) has the body-axes velocity
 * Jacobian and velocity-product acceleration
 *
 *     C_c = L0_c R^T J_O + (R^T J_W) x rho_c  (column-wise)  + Pe_c  (own elastic columns),
 *     gamma_c = L0_c R^T a_O + al x rho_c + Om x (Om x rho_c) + 2 Om x (Pe_c v_e),
 *
 * with rho_c = R0_c + Pe_c q_e, Om = R^T W, al = R^T alpha, and then exactly
 * M = sum_c C_c^T C_c, h = sum_c C_c^T gamma_c. M is accumulated point by point over the
 * columns that can move body i (the base, the hinges before it, the elastic coordinates of the
 * flexible bodies before it, its own): the other columns of C_c are exact zeros.
 *
 * Not here (the model then runs on numpy): foreshortening (geometric stiffening) and
 * prescribed hinge motion. Locked velocities are held at zero (the solve runs on the free ones).
 *
 * Entry points (all return 0 on success):
 *   fr3_new / fr3_free       copy the model's constants into one block / free it
 *   fr3_mass_h               M (nv x nv, full) and, given v, h
 *   fr3_vdot                 v' by a Cholesky factorization of M over the free velocities
 *   fr3_qdot                 q' = B(q) v
 *   fr3_rhs                  x' = [q', v'] for x = [q, v]
 *   fr3_outputs              the plant outputs (ChainModel.outputs without q, v)
 *   fr3_ee                   the end-effector point, rotation, Jacobian and velocity-product
 *                            accelerations (ChainModel.ee_kinematics; the trackers' hot path)
 *   fr3_step                 n fixed sub-steps of RK4 or of an explicit tableau (A, B, C
 *                            passed in: DOP853-fixed uses scipy's), as planar.c
 * Failure codes: FR3_NOT_SPD + pivot (a mass matrix not positive definite) and FR3_EULER (an
 * Euler-type D matrix at its singularity, paper 3 Eq. 76b). The Python side then re-evaluates
 * with the numpy reference, which raises the reference's error with its message.
 *
 * A model block is read-only after fr3_new; every scratch array lives on the stack, so the
 * functions are reentrant. Compile with -ffp-contract=off (setup.py does).
 */

#include <math.h>
#include <stdlib.h>
#include <string.h>

#if defined(_WIN32)
#define FR_API __declspec(dllexport)
#else
#define FR_API __attribute__((visibility("default")))
#endif

#define FR3_ABI_VERSION 1
#define FR3_MAX_NB 8
#define FR3_MAX_NV 96
#define FR3_MAX_NQ (FR3_MAX_NV + 1)
#define FR3_MAX_NE 48
#define FR3_MAX_U 96
#define FR3_MAX_STAGES 16

#ifndef FR3_SOURCE_SHA256
#define FR3_SOURCE_SHA256 "unknown"
#endif

#define FR3_EULER 1
#define FR3_NOT_SPD 1000                   /* + the 1-based Cholesky pivot */

/* fr3_step failure codes */
#define FR3_STEP_OK 0
#define FR3_STEP_NONFINITE_DERIVATIVE 1
#define FR3_STEP_NONFINITE_STATE 2
#define FR3_STEP_FAILED 3                  /* not SPD or Euler singular: fail[1] has the code */
#define FR3_STEP_BAD_ARGUMENT 4

/* header of the int layout written by flexrobot.kernel.chain3d (offsets into the double block) */
enum {
    H_FORMAT, H_NB, H_NQ, H_NV, H_NU, H_NA, H_BASE_INERTIAL, H_BAX0, H_BAX1, H_BAX2,
    H_NFREE, H_OFF_FREE, H_NTORQ, H_OFF_TORQ, H_NBP, H_OFF_K, H_OFF_EE, H_OFF_SIGN,
    H_NST, H_OFF_TORQPSI, H_SIZE = 24
};
/* per body (12 ints) */
enum { B_FLEX, B_EQ0, B_EV0, B_NE, B_P, B_L0, B_R0, B_PE, B_FT, B_ST, B_COM, B_LEN, B_SIZE = 12 };
/* per hinge (16 ints) */
enum { G_DOF, G_AX0, G_AX1, G_AX2, G_QUASI, G_HQ0, G_HV0, G_OFFSET, G_SIGN, G_NTIP,
       G_TAX0, G_TAX1, G_TAX2, G_TROW0, G_TROW1, G_TROW2, G_SIZE = 16 };
#define FORMAT 1

typedef struct {
    int abi;
    int nb, nq, nv, nu, na, base_inertial, bax[3], nfree, ntorq, nbp, nst;
    int *ints;
    double *d;
    const int *free, *torq;                /* free velocities; torquers (body, input column) */
    const double *K, *ee, *sign, *E0, *torqpsi;
    int ncols[FR3_MAX_NB];                  /* columns that move body i */
    int cols[FR3_MAX_NB][FR3_MAX_NV];
} fr3;

typedef struct {
    double O[3], R[9], JO[3 * FR3_MAX_NV], JW[3 * FR3_MAX_NV], W[3], aO[3], al[3];
} fr3_frame;

static const int *body(const fr3 *m, int i) { return m->ints + H_SIZE + B_SIZE * i; }
static const int *hinge(const fr3 *m, int k) { return m->ints + H_SIZE + B_SIZE * m->nb + G_SIZE * k; }

FR_API int fr3_abi_version(void) { return FR3_ABI_VERSION; }
FR_API const char *fr3_source_sha256(void) { return FR3_SOURCE_SHA256; }
FR_API int fr3_max_nv(void) { return FR3_MAX_NV; }

FR_API void fr3_free(fr3 *m) { if (m) { free(m->ints); free(m->d); free(m); } }

/* ints: the layout (header, bodies, hinges, free list, torquers); d: the doubles it points
 * into, with E0 (nv x nu, the constant part of the input matrix) at H_OFF_K + nv * nv */
FR_API fr3 *fr3_new(int n_ints, const int *ints, int n_d, const double *d)
{
    fr3 *m;
    int i, k, j;
    if (n_ints < H_SIZE || ints[H_FORMAT] != FORMAT) return NULL;
    if (ints[H_NB] < 1 || ints[H_NB] > FR3_MAX_NB || ints[H_NV] > FR3_MAX_NV || ints[H_NQ] > FR3_MAX_NQ
        || ints[H_NU] > FR3_MAX_U || ints[H_NV] < 6)
        return NULL;
    m = (fr3 *)calloc(1, sizeof(fr3));
    if (!m) return NULL;
    m->ints = (int *)malloc(sizeof(int) * (size_t)n_ints);
    m->d = (double *)malloc(sizeof(double) * (size_t)(n_d > 0 ? n_d : 1));
    if (!m->ints || !m->d) { fr3_free(m); return NULL; }
    memcpy(m->ints, ints, sizeof(int) * (size_t)n_ints);
    memcpy(m->d, d, sizeof(double) * (size_t)n_d);
    m->abi = FR3_ABI_VERSION;
    m->nb = ints[H_NB]; m->nq = ints[H_NQ]; m->nv = ints[H_NV]; m->nu = ints[H_NU]; m->na = ints[H_NA];
    m->base_inertial = ints[H_BASE_INERTIAL];
    for (j = 0; j < 3; j++) m->bax[j] = ints[H_BAX0 + j];
    m->nfree = ints[H_NFREE]; m->ntorq = ints[H_NTORQ]; m->nbp = ints[H_NBP]; m->nst = ints[H_NST];
    m->free = m->ints + ints[H_OFF_FREE];
    m->torq = m->ints + ints[H_OFF_TORQ];
    m->K = m->d + ints[H_OFF_K];
    m->E0 = m->K + m->nv * m->nv;
    m->ee = m->d + ints[H_OFF_EE];
    m->sign = m->d + ints[H_OFF_SIGN];
    m->torqpsi = m->d + ints[H_OFF_TORQPSI];
    for (i = 0; i < m->nb; i++)
        if (body(m, i)[B_NE] > FR3_MAX_NE) { fr3_free(m); return NULL; }
    /* the columns that move body i: base, hinges 0..i-1, elastic of bodies 0..i-1, its own */
    for (i = 0; i < m->nb; i++) {
        char on[FR3_MAX_NV];
        memset(on, 0, sizeof(on));
        for (j = 0; j < 6; j++) on[j] = 1;
        for (k = 0; k < i; k++) {
            const int *g = hinge(m, k), *b = body(m, k);
            for (j = 0; j < g[G_DOF]; j++) on[g[G_HV0] + j] = 1;
            if (b[B_FLEX]) for (j = 0; j < b[B_NE]; j++) on[b[B_EV0] + j] = 1;
        }
        if (body(m, i)[B_FLEX]) for (j = 0; j < body(m, i)[B_NE]; j++) on[body(m, i)[B_EV0] + j] = 1;
        m->ncols[i] = 0;
        for (j = 0; j < m->nv; j++) if (on[j]) m->cols[i][m->ncols[i]++] = j;
    }
    return m;
}

/* ------------------------------------------------------------------ rotations */
static void rot(int ax, double a, double *Rm)
{
    const double c = cos(a), s = sin(a);
    memset(Rm, 0, 9 * sizeof(double));
    if (ax == 0) { Rm[0] = 1; Rm[4] = c; Rm[5] = -s; Rm[7] = s; Rm[8] = c; }
    else if (ax == 1) { Rm[0] = c; Rm[2] = s; Rm[4] = 1; Rm[6] = -s; Rm[8] = c; }
    else { Rm[0] = c; Rm[1] = -s; Rm[3] = s; Rm[4] = c; Rm[8] = 1; }
}

static void matmul3(const double *A, const double *B, double *C)
{
    int i, j;
    double T[9];
    for (i = 0; i < 3; i++)
        for (j = 0; j < 3; j++) T[3 * i + j] = A[3 * i] * B[j] + A[3 * i + 1] * B[3 + j] + A[3 * i + 2] * B[6 + j];
    memcpy(C, T, sizeof(T));
}

static void euler_matrix(int k, const int *axes, const double *th, double *Rm)
{
    double Ra[9];
    int j;
    memset(Rm, 0, 9 * sizeof(double));
    Rm[0] = Rm[4] = Rm[8] = 1.0;
    for (j = 0; j < k; j++) { rot(axes[j], th[j], Ra); matmul3(Rm, Ra, Rm); }
}

static void quat_matrix(const double *qq, double *Rm)
{
    const double nrm = sqrt(qq[0] * qq[0] + qq[1] * qq[1] + qq[2] * qq[2] + qq[3] * qq[3]);
    const double w = qq[0] / nrm, x = qq[1] / nrm, y = qq[2] / nrm, z = qq[3] / nrm;
    Rm[0] = 1 - 2 * (y * y + z * z); Rm[1] = 2 * (x * y - w * z); Rm[2] = 2 * (x * z + w * y);
    Rm[3] = 2 * (x * y + w * z); Rm[4] = 1 - 2 * (x * x + z * z); Rm[5] = 2 * (y * z - w * x);
    Rm[6] = 2 * (x * z - w * y); Rm[7] = 2 * (y * z + w * x); Rm[8] = 1 - 2 * (x * x + y * y);
}

static void base_rotation(const fr3 *m, const double *q, double *Rm)
{
    if (m->na == 4) quat_matrix(q + 3, Rm);
    else euler_matrix(3, m->bax, q + 3, Rm);
}

static void cross(const double *a, const double *b, double *c)
{
    const double c0 = a[1] * b[2] - a[2] * b[1], c1 = a[2] * b[0] - a[0] * b[2], c2 = a[0] * b[1] - a[1] * b[0];
    c[0] = c0; c[1] = c1; c[2] = c2;
}

static void mv3(const double *A, const double *x, double *y)
{
    const double y0 = A[0] * x[0] + A[1] * x[1] + A[2] * x[2], y1 = A[3] * x[0] + A[4] * x[1] + A[5] * x[2],
                 y2 = A[6] * x[0] + A[7] * x[1] + A[8] * x[2];
    y[0] = y0; y[1] = y1; y[2] = y2;
}

static void mtv3(const double *A, const double *x, double *y)   /* A^T x */
{
    const double y0 = A[0] * x[0] + A[3] * x[1] + A[6] * x[2], y1 = A[1] * x[0] + A[4] * x[1] + A[7] * x[2],
                 y2 = A[2] * x[0] + A[5] * x[1] + A[8] * x[2];
    y[0] = y0; y[1] = y1; y[2] = y2;
}

/* theta' = D^-1 omega for an intrinsic sequence (rotations.euler_D), with the chart check of
 * ChainModel._solve_D: signed det D >= singular_tol */
static int solve_D(const int *axes, const double *th, const double *w, double sign0, double tol, double *out)
{
    double D[9], Rb[9], Ra[9], det, inv[9];
    int j, r;
    memset(Rb, 0, sizeof(Rb));
    Rb[0] = Rb[4] = Rb[8] = 1.0;
    for (j = 2; j >= 0; j--) {
        for (r = 0; r < 3; r++) D[3 * r + j] = Rb[3 * r + axes[j]];
        rot(axes[j], th[j], Ra);
        {   /* Rb := Rb Ra^T */
            double T[9];
            int a, b;
            for (a = 0; a < 3; a++)
                for (b = 0; b < 3; b++) T[3 * a + b] = Rb[3 * a] * Ra[3 * b] + Rb[3 * a + 1] * Ra[3 * b + 1] + Rb[3 * a + 2] * Ra[3 * b + 2];
            memcpy(Rb, T, sizeof(T));
        }
    }
    det = D[0] * (D[4] * D[8] - D[5] * D[7]) - D[1] * (D[3] * D[8] - D[5] * D[6]) + D[2] * (D[3] * D[7] - D[4] * D[6]);
    if (!(det * sign0 >= tol)) return FR3_EULER;
    inv[0] = D[4] * D[8] - D[5] * D[7]; inv[1] = D[2] * D[7] - D[1] * D[8]; inv[2] = D[1] * D[5] - D[2] * D[4];
    inv[3] = D[5] * D[6] - D[3] * D[8]; inv[4] = D[0] * D[8] - D[2] * D[6]; inv[5] = D[2] * D[3] - D[0] * D[5];
    inv[6] = D[3] * D[7] - D[4] * D[6]; inv[7] = D[1] * D[6] - D[0] * D[7]; inv[8] = D[0] * D[4] - D[1] * D[3];
    for (r = 0; r < 3; r++) out[r] = (inv[3 * r] * w[0] + inv[3 * r + 1] * w[1] + inv[3 * r + 2] * w[2]) / det;
    return 0;
}

/* ------------------------------------------------------------------ kinematics */
/* ChainModel.frames: fr[0..nb-1]; v may be NULL (no W, aO, alpha) */
static void frames(const fr3 *m, const double *q, const double *v, fr3_frame *fr)
{
    const int nv = m->nv;
    int k, j, c, s;
    fr3_frame *f = fr;
    memset(f->JO, 0, sizeof(double) * 3 * (size_t)nv);
    memset(f->JW, 0, sizeof(double) * 3 * (size_t)nv);
    base_rotation(m, q, f->R);
    for (c = 0; c < 3; c++)
        for (j = 0; j < 3; j++) {
            f->JO[c * nv + j] = f->R[3 * c + j];
            f->JW[c * nv + 3 + j] = f->R[3 * c + j];
        }
    for (c = 0; c < 3; c++) f->O[c] = q[c];
    if (v) {
        double t[3];
        mv3(f->R, v + 3, f->W);
        cross(v + 3, v, t);
        mv3(f->R, t, f->aO);
        f->al[0] = f->al[1] = f->al[2] = 0.0;
    }
    for (k = 0; k < m->nb - 1; k++) {
        const int *g = hinge(m, k), *bp = body(m, k);
        const fr3_frame *P = fr + k;
        fr3_frame *F = fr + k + 1;
        const double *Rp = P->R;
        const int tip = bp[B_FLEX];            /* the predecessor's deformed tip */
        const int ne = bp[B_NE], ev0 = bp[B_EV0];
        const double *Ft = tip ? m->d + bp[B_FT] : NULL, *qe = tip ? q + bp[B_EQ0] : NULL;
        double sv[3], Rs[3], Rc[9];
        if (tip) {
            sv[0] = m->d[bp[B_LEN]];
            sv[1] = sv[2] = 0.0;
            for (j = 0; j < ne; j++) { sv[1] += Ft[j] * qe[j]; sv[2] += Ft[ne + j] * qe[j]; }
        } else {
            memcpy(sv, m->d + g[G_OFFSET], sizeof(sv));
        }
        mv3(Rp, sv, Rs);
        for (c = 0; c < 3; c++) F->O[c] = P->O[c] + Rs[c];
        /* JO = JO_p - Rs x JW_p (column-wise); JW = JW_p */
        for (j = 0; j < nv; j++) {
            const double w0 = P->JW[j], w1 = P->JW[nv + j], w2 = P->JW[2 * nv + j];
            F->JO[j] = P->JO[j] - (Rs[1] * w2 - Rs[2] * w1);
            F->JO[nv + j] = P->JO[nv + j] - (Rs[2] * w0 - Rs[0] * w2);
            F->JO[2 * nv + j] = P->JO[2 * nv + j] - (Rs[0] * w1 - Rs[1] * w0);
        }
        memcpy(F->JW, P->JW, sizeof(double) * 3 * (size_t)nv);
        if (tip)
            for (c = 0; c < 3; c++)
                for (j = 0; j < ne; j++) F->JO[c * nv + ev0 + j] += Rp[3 * c + 1] * Ft[j] + Rp[3 * c + 2] * Ft[ne + j];
        if (v) {
            double t1[3], t2[3];
            const double *Wp = P->W;
            cross(P->al, Rs, t1);
            cross(Wp, Rs, t2);
            cross(Wp, t2, t2);
            for (c = 0; c < 3; c++) F->aO[c] = P->aO[c] + t1[c] + t2[c];
            if (tip) {
                double a1 = 0.0, a2 = 0.0, r[3];
                const double *ve = v + ev0;
                for (j = 0; j < ne; j++) { a1 += Ft[j] * ve[j]; a2 += Ft[ne + j] * ve[j]; }
                for (c = 0; c < 3; c++) r[c] = Rp[3 * c + 1] * a1 + Rp[3 * c + 2] * a2;
                cross(Wp, r, t1);
                for (c = 0; c < 3; c++) F->aO[c] += 2.0 * t1[c];
            }
            memcpy(F->W, Wp, sizeof(F->W));
            memcpy(F->al, P->al, sizeof(F->al));
        }
        memcpy(Rc, Rp, sizeof(Rc));
        /* elementary rotations: the tip's small rotations (psi_z, psi_y, psi_x at l), then the
         * hinge's rotations (rates hinges) */
        for (s = 0; s < g[G_NTIP] + (g[G_QUASI] ? 0 : g[G_DOF]); s++) {
            int ax, col = -1;
            const double *coef = NULL;
            double ang, rate = 0.0, nvec[3], Ra[9];
            if (s < g[G_NTIP]) {
                ax = g[G_TAX0 + s];
                coef = Ft + g[G_TROW0 + s] * ne;
                ang = 0.0;
                for (j = 0; j < ne; j++) ang += coef[j] * qe[j];
            } else {
                const int jj = s - g[G_NTIP];
                ax = g[G_AX0 + jj];
                col = g[G_HV0] + jj;
                ang = q[g[G_HQ0] + jj];
            }
            for (c = 0; c < 3; c++) nvec[c] = Rc[3 * c + ax];
            if (coef) {
                for (c = 0; c < 3; c++)
                    for (j = 0; j < ne; j++) F->JW[c * nv + ev0 + j] += nvec[c] * coef[j];
                if (v) for (j = 0; j < ne; j++) rate += coef[j] * v[ev0 + j];
            } else {
                for (c = 0; c < 3; c++) F->JW[c * nv + col] += nvec[c];
                if (v) rate = v[col];
            }
            if (v && rate != 0.0) {
                double t[3];
                cross(F->W, nvec, t);
                for (c = 0; c < 3; c++) { F->al[c] += rate * t[c]; F->W[c] += rate * nvec[c]; }
            }
            rot(ax, ang, Ra);
            matmul3(Rc, Ra, Rc);
        }
        if (g[G_QUASI]) {
            double Re[9];
            const int hv0 = g[G_HV0];
            euler_matrix(g[G_DOF], g + G_AX0, q + g[G_HQ0], Re);
            matmul3(Rc, Re, Rc);
            for (c = 0; c < 3; c++)
                for (j = 0; j < 3; j++) F->JW[c * nv + hv0 + j] += Rc[3 * c + j];
            if (v) {
                double Wq[3], t[3];
                mv3(Rc, v + hv0, Wq);
                cross(F->W, Wq, t);
                for (c = 0; c < 3; c++) { F->al[c] += t[c]; F->W[c] += Wq[c]; }
            }
        }
        memcpy(F->R, Rc, sizeof(Rc));
    }
}

/* ------------------------------------------------------------------ M and h */
/* virtual point c of body i: C_c (3 x ncols, over m->cols[i]) and, with v, gamma_c;
 * VJ, WJ = R^T J_O, R^T J_W over those columns (precomputed per body) */
static void point_jacobian(const fr3 *m, int i, int c, const double *q, const double *v, const double *VJ,
                           const double *WJ, const double *Om, const double *ab, const double *al,
                           double *Cc, double *gam, double *rho_out)
{
    const int *b = body(m, i);
    const int nc = m->ncols[i], ne = b[B_NE];
    const double L0 = m->d[b[B_L0] + c];
    const double *R0 = m->d + b[B_R0] + 3 * c;
    const double *Pe = b[B_FLEX] ? m->d + b[B_PE] + (size_t)3 * ne * c : NULL;
    double rho[3];
    int j, a;
    memcpy(rho, R0, sizeof(rho));
    if (Pe) {
        const double *qe = q + b[B_EQ0];
        for (a = 0; a < 3; a++)
            for (j = 0; j < ne; j++) rho[a] += Pe[a * ne + j] * qe[j];
    }
    if (rho_out) memcpy(rho_out, rho, sizeof(rho));
    for (j = 0; j < nc; j++) {
        const double w0 = WJ[j], w1 = WJ[nc + j], w2 = WJ[2 * nc + j];
        Cc[j] = L0 * VJ[j] + (w1 * rho[2] - w2 * rho[1]);
        Cc[nc + j] = L0 * VJ[nc + j] + (w2 * rho[0] - w0 * rho[2]);
        Cc[2 * nc + j] = L0 * VJ[2 * nc + j] + (w0 * rho[1] - w1 * rho[0]);
    }
    if (Pe) {
        /* own elastic columns: the last ne of the body's column list */
        const int j0 = nc - ne;
        for (a = 0; a < 3; a++)
            for (j = 0; j < ne; j++) Cc[a * nc + j0 + j] += Pe[a * ne + j];
    }
    if (gam) {
        double t1[3], t2[3];
        cross(al, rho, t1);
        cross(Om, rho, t2);
        cross(Om, t2, t2);
        for (a = 0; a < 3; a++) gam[a] = L0 * ab[a] + t1[a] + t2[a];
        if (Pe) {
            double pv[3] = {0.0, 0.0, 0.0};
            const double *ve = v + b[B_EV0];
            for (a = 0; a < 3; a++)
                for (j = 0; j < ne; j++) pv[a] += Pe[a * ne + j] * ve[j];
            cross(Om, pv, t1);
            for (a = 0; a < 3; a++) gam[a] += 2.0 * t1[a];
        }
    }
}

/* per body: R^T J_O, R^T J_W over its columns, and R^T W, R^T a_O, R^T alpha */
static void body_jacobians(const fr3 *m, int i, const fr3_frame *f, int withv, double *VJ, double *WJ,
                           double *Om, double *ab, double *al)
{
    const int nc = m->ncols[i], nv = m->nv;
    const int *cols = m->cols[i];
    const double *R = f->R;
    int a, j;
    for (j = 0; j < nc; j++) {
        const int cj = cols[j];
        for (a = 0; a < 3; a++) {
            VJ[a * nc + j] = R[a] * f->JO[cj] + R[3 + a] * f->JO[nv + cj] + R[6 + a] * f->JO[2 * nv + cj];
            WJ[a * nc + j] = R[a] * f->JW[cj] + R[3 + a] * f->JW[nv + cj] + R[6 + a] * f->JW[2 * nv + cj];
        }
    }
    if (withv) { mtv3(R, f->W, Om); mtv3(R, f->aO, ab); mtv3(R, f->al, al); }
}

/* M (full) and, with v, h; optionally the linear momentum p and the angular momentum H about
 * the inertial origin (ChainModel._momentum) */
static void mass_h(const fr3 *m, const double *q, const double *v, const fr3_frame *fr, double *M, double *h,
                   double *pmom, double *Hmom)
{
    const int nv = m->nv;
    int i, c, a, j, l;
    memset(M, 0, sizeof(double) * (size_t)nv * nv);
    if (h) memset(h, 0, sizeof(double) * (size_t)nv);
    if (pmom) { memset(pmom, 0, 3 * sizeof(double)); memset(Hmom, 0, 3 * sizeof(double)); }
    for (i = 0; i < m->nb; i++) {
        const int *b = body(m, i);
        const int nc = m->ncols[i], P = b[B_P];
        const int *cols = m->cols[i];
        double VJ[3 * FR3_MAX_NV], WJ[3 * FR3_MAX_NV], Cc[3 * FR3_MAX_NV], vb[FR3_MAX_NV];
        double Mb[FR3_MAX_NV * FR3_MAX_NV], hb_[FR3_MAX_NV];
        double Om[3], ab[3], al[3], gam[3], rho[3];
        double pb[3] = {0, 0, 0}, hb[3] = {0, 0, 0};
        body_jacobians(m, i, fr + i, v != NULL, VJ, WJ, Om, ab, al);
        if (pmom) for (j = 0; j < nc; j++) vb[j] = v[cols[j]];
        /* the body's block over its own columns, contiguous (the inner loop vectorizes); each
         * entry sums the points in their order, then enters M once */
        for (j = 0; j < nc; j++) {
            memset(Mb + (size_t)j * nc + j, 0, sizeof(double) * (size_t)(nc - j));
            hb_[j] = 0.0;
        }
        for (c = 0; c < P; c++) {
            point_jacobian(m, i, c, q, v, VJ, WJ, Om, ab, al, Cc, h ? gam : NULL, rho);
            for (j = 0; j < nc; j++) {
                const double c0 = Cc[j], c1 = Cc[nc + j], c2 = Cc[2 * nc + j];
                double *Mj = Mb + (size_t)j * nc;
                for (l = j; l < nc; l++) Mj[l] += c0 * Cc[l] + c1 * Cc[nc + l] + c2 * Cc[2 * nc + l];
                if (h) hb_[j] += c0 * gam[0] + c1 * gam[1] + c2 * gam[2];
            }
            if (pmom) {
                double w[3] = {0, 0, 0}, t[3];
                const double L0 = m->d[b[B_L0] + c];
                for (a = 0; a < 3; a++)
                    for (j = 0; j < nc; j++) w[a] += Cc[a * nc + j] * vb[j];
                for (a = 0; a < 3; a++) pb[a] += L0 * w[a];
                cross(rho, w, t);
                for (a = 0; a < 3; a++) hb[a] += t[a];
            }
        }
        for (j = 0; j < nc; j++) {
            double *Mj = M + (size_t)cols[j] * nv;
            const double *Bj = Mb + (size_t)j * nc;
            for (l = j; l < nc; l++) Mj[cols[l]] += Bj[l];
            if (h) h[cols[j]] += hb_[j];
        }
        if (pmom) {
            double P3[3], H3[3], t[3];
            mv3(fr[i].R, pb, P3);
            mv3(fr[i].R, hb, H3);
            cross(fr[i].O, P3, t);
            for (a = 0; a < 3; a++) { pmom[a] += P3[a]; Hmom[a] += t[a] + H3[a]; }
        }
    }
    /* the columns of each body are ascending, so only the upper triangle was accumulated */
    for (a = 0; a < nv; a++)
        for (j = 0; j < a; j++) M[a * nv + j] = M[j * nv + a];
}

FR_API int fr3_mass_h(const fr3 *m, const double *q, const double *v, double *M, double *h)
{
    fr3_frame fr[FR3_MAX_NB];
    frames(m, q, v, fr);
    mass_h(m, q, v, fr, M, v ? h : NULL, NULL, NULL);
    return 0;
}

/* b := M^-1 b (Cholesky, as planar.c); LAPACK-style info */
static int chol_solve(int n, double *L, double *b)
{
    double col[FR3_MAX_NV];
    int i, j, k;
    for (j = 0; j < n; j++) {
        double d = L[j * n + j];
        if (!(d > 0.0)) return j + 1;
        d = sqrt(d);
        L[j * n + j] = d;
        for (i = j + 1; i < n; i++) col[i] = L[i * n + j] /= d;
        for (i = j + 1; i < n; i++) {
            double *Li = L + i * n;
            const double lij = col[i];
            for (k = j + 1; k <= i; k++) Li[k] -= lij * col[k];
        }
    }
    for (i = 0; i < n; i++) {
        const double *Li = L + i * n;
        double acc = b[i];
        for (k = 0; k < i; k++) acc -= Li[k] * b[k];
        b[i] = acc / Li[i];
    }
    for (i = n - 1; i >= 0; i--) {
        double acc = b[i];
        for (k = i + 1; k < n; k++) acc -= L[k * n + i] * b[k];
        b[i] = acc / L[i * n + i];
    }
    return 0;
}

/* rhs = Q* u - h - K q_e (ChainModel.input_matrix, stiffness_force) */
static void rhs_force(const fr3 *m, const double *q, const double *u, const double *h, const fr3_frame *fr,
                      double *rhs)
{
    const int nv = m->nv, nu = m->nu;
    int i, j, a;
    for (i = 0; i < nv; i++) {
        double acc = 0.0;
        const double *Ei = m->E0 + (size_t)i * nu;
        for (j = 0; j < nu; j++) acc += Ei[j] * u[j];
        rhs[i] = acc - h[i];
    }
    if (m->base_inertial) {                  /* E[0:3, 0:3] = R_1^T: forces in inertial axes */
        double f[3];
        mtv3(fr[0].R, u, f);
        for (a = 0; a < 3; a++) rhs[a] += f[a];
    }
    for (i = 0; i < m->nb; i++) {
        const int *b = body(m, i);
        if (!b[B_FLEX]) continue;
        {
            const int ne = b[B_NE], ev0 = b[B_EV0], eq0 = b[B_EQ0];
            for (a = 0; a < ne; a++) {
                double acc = 0.0;
                const double *Ka = m->K + (size_t)(ev0 + a) * nv + ev0;
                for (j = 0; j < ne; j++) acc += Ka[j] * q[eq0 + j];
                rhs[ev0 + a] -= acc;
            }
        }
    }
    for (i = 0; i < m->ntorq; i++) {         /* point torquers: (R^T J_W)^T of their body */
        const int bi = m->torq[2 * i], col = m->torq[2 * i + 1];
        const double *R = fr[bi].R, *JW = fr[bi].JW;
        double t[3];
        mv3(R, u + col, t);                   /* (R^T J_W)^T u = J_W^T (R u) */
        for (j = 0; j < nv; j++)
            rhs[j] += (JW[j] * t[0] + JW[nv + j] * t[1] + JW[2 * nv + j] * t[2]);
    }
}

/* v' over the free velocities (locked ones 0); M_out (full, optional) */
static int solve_vdot(const fr3 *m, const double *q, const double *v, const double *u, double *vd,
                      double *M_out, fr3_frame *fr, double *pmom, double *Hmom)
{
    const int nv = m->nv, nf = m->nfree;
    double Mloc[FR3_MAX_NV * FR3_MAX_NV], h[FR3_MAX_NV], rhs[FR3_MAX_NV];
    double *M = M_out ? M_out : Mloc;
    int i, j, info;
    frames(m, q, v, fr);
    mass_h(m, q, v, fr, M, h, pmom, Hmom);
    rhs_force(m, q, u, h, fr, rhs);
    memset(vd, 0, sizeof(double) * (size_t)nv);
    if (nf == 0) return 0;
    if (nf == nv) {
        double L[FR3_MAX_NV * FR3_MAX_NV];
        memcpy(L, M, sizeof(double) * (size_t)nv * nv);
        memcpy(vd, rhs, sizeof(double) * (size_t)nv);
        info = chol_solve(nv, L, vd);
    } else {
        double L[FR3_MAX_NV * FR3_MAX_NV], b[FR3_MAX_NV];
        for (i = 0; i < nf; i++) {
            b[i] = rhs[m->free[i]];
            for (j = 0; j < nf; j++) L[i * nf + j] = M[m->free[i] * nv + m->free[j]];
        }
        info = chol_solve(nf, L, b);
        if (!info) for (i = 0; i < nf; i++) vd[m->free[i]] = b[i];
    }
    return info ? FR3_NOT_SPD + info : 0;
}

FR_API int fr3_vdot(const fr3 *m, const double *q, const double *v, const double *u, double *vd)
{
    fr3_frame fr[FR3_MAX_NB];
    return solve_vdot(m, q, v, u, vd, NULL, fr, NULL, NULL);
}

static int qdot(const fr3 *m, const double *q, const double *v, double *qd)
{
    double R[9];
    const double tol = m->sign[0];
    int k, j, info;
    base_rotation(m, q, R);
    mv3(R, v, qd);
    if (m->na == 4) {
        const double w = q[3], x = q[4], y = q[5], z = q[6], p = v[3], r = v[4], s = v[5];
        qd[3] = 0.5 * (-x * p - y * r - z * s);
        qd[4] = 0.5 * (w * p + y * s - z * r);
        qd[5] = 0.5 * (w * r + z * p - x * s);
        qd[6] = 0.5 * (w * s + x * r - y * p);
    } else if ((info = solve_D(m->bax, q + 3, v + 3, m->sign[1], tol, qd + 3))) {
        return info;
    }
    for (k = 0; k < m->nb - 1; k++) {
        const int *g = hinge(m, k);
        if (g[G_QUASI]) {
            if ((info = solve_D(g + G_AX0, q + g[G_HQ0], v + g[G_HV0], m->d[g[G_SIGN]], tol, qd + g[G_HQ0])))
                return info;
        } else {
            for (j = 0; j < g[G_DOF]; j++) qd[g[G_HQ0] + j] = v[g[G_HV0] + j];
        }
    }
    for (k = 0; k < m->nb; k++) {
        const int *b = body(m, k);
        if (b[B_FLEX]) for (j = 0; j < b[B_NE]; j++) qd[b[B_EQ0] + j] = v[b[B_EV0] + j];
    }
    return 0;
}

FR_API int fr3_qdot(const fr3 *m, const double *q, const double *v, double *qd) { return qdot(m, q, v, qd); }

FR_API int fr3_rhs(const fr3 *m, const double *x, const double *u, double *xdot)
{
    fr3_frame fr[FR3_MAX_NB];
    int info = qdot(m, x, x + m->nq, xdot);
    if (info) return info;
    return solve_vdot(m, x, x + m->nq, u, xdot + m->nq, NULL, fr, NULL, NULL);
}

/* out = [v' (nv), ee_pos (3), ee_R (9, row-major), ee_vel (3), ee_omega (3),
 *        tip (3 per flexible body: u_y, u_z, psi_x at l), body points (3 nbp), energy, p (3), H (3)]
 * (ChainModel.outputs) */
FR_API int fr3_outputs(const fr3 *m, const double *x, const double *u, double *out)
{
    const int nv = m->nv, nq = m->nq, nb = m->nb, ns = m->nst;
    const double *q = x, *v = x + nq;
    double M[FR3_MAX_NV * FR3_MAX_NV], pm[3], Hm[3];
    fr3_frame fr[FR3_MAX_NB];
    const fr3_frame *fl = fr + nb - 1;
    double *o = out + nv, r[3], wv[3] = {0, 0, 0}, ov[3] = {0, 0, 0};
    double ekin = 0.0, epot = 0.0;
    int info, i, j, a, s;
    info = solve_vdot(m, q, v, u, out, M, fr, pm, Hm);
    if (info) return info;
    mv3(fl->R, m->ee, r);
    for (a = 0; a < 3; a++) o[a] = fl->O[a] + r[a];
    memcpy(o + 3, fl->R, 9 * sizeof(double));
    for (a = 0; a < 3; a++)
        for (j = 0; j < nv; j++) { ov[a] += fl->JO[a * nv + j] * v[j]; wv[a] += fl->JW[a * nv + j] * v[j]; }
    {   /* ee velocity: J_O v - r x (J_W v) */
        double t[3];
        cross(r, wv, t);
        for (a = 0; a < 3; a++) { o[12 + a] = ov[a] - t[a]; o[15 + a] = wv[a]; }
    }
    o += 18;
    for (i = 0; i < nb; i++) {
        const int *b = body(m, i);
        if (!b[B_FLEX]) continue;
        {
            const int ne = b[B_NE];
            const double *Ft = m->d + b[B_FT], *qe = q + b[B_EQ0];
            for (a = 0; a < 3; a++) {
                double acc = 0.0;
                for (j = 0; j < ne; j++) acc += Ft[a * ne + j] * qe[j];
                o[a] = acc;
            }
            o += 3;
        }
    }
    /* drawing points (ChainModel.body_points) */
    for (i = 0; i < nb; i++) {
        const int *b = body(m, i);
        const fr3_frame *f = fr + i;
        if (b[B_FLEX]) {
            const int ne = b[B_NE];
            const double *st = m->d + b[B_ST], *qe = q + b[B_EQ0], L = m->d[b[B_LEN]];
            for (s = 0; s < ns; s++) {
                double loc[3], p3[3];
                loc[0] = (ns > 1) ? s * (L / (ns - 1)) : 0.0;     /* numpy.linspace(0, l, ns) */
                loc[1] = loc[2] = 0.0;
                for (j = 0; j < ne; j++) { loc[1] += st[(2 * s) * ne + j] * qe[j]; loc[2] += st[(2 * s + 1) * ne + j] * qe[j]; }
                mv3(f->R, loc, p3);
                for (a = 0; a < 3; a++) o[3 * s + a] = f->O[a] + p3[a];
            }
            o += 3 * ns;
        } else {
            double p3[3];
            mv3(f->R, m->d + b[B_COM], p3);
            for (a = 0; a < 3; a++) { o[a] = f->O[a]; o[3 + a] = f->O[a] + p3[a]; }
            o += 6;
        }
    }
    for (a = 0; a < 3; a++) o[a] = fl->O[a] + r[a];
    o += 3;
    /* kinetic plus strain energy */
    for (i = 0; i < nv; i++) {
        double mi = 0.0;
        for (j = 0; j < nv; j++) mi += M[i * nv + j] * v[j];
        ekin += v[i] * mi;
    }
    for (i = 0; i < nb; i++) {
        const int *b = body(m, i);
        if (!b[B_FLEX]) continue;
        {
            const int ne = b[B_NE], ev0 = b[B_EV0];
            const double *qe = q + b[B_EQ0];
            for (a = 0; a < ne; a++) {
                double acc = 0.0;
                for (j = 0; j < ne; j++) acc += m->K[(size_t)(ev0 + a) * nv + ev0 + j] * qe[j];
                epot += qe[a] * acc;
            }
        }
    }
    o[0] = 0.5 * ekin + 0.5 * epot;
    for (a = 0; a < 3; a++) { o[1 + a] = pm[a]; o[4 + a] = Hm[a]; }
    return 0;
}

/* end-effector kinematics (ChainModel.ee_kinematics): out = [p (3), R (9, row-major),
 * J (6 x nv, row-major: point velocity, angular velocity, inertial), a (6: the point's and the
 * body's velocity-product accelerations at v' = 0)]; v may be NULL (no a) */
FR_API int fr3_ee(const fr3 *m, const double *q, const double *v, double *out)
{
    const int nv = m->nv;
    fr3_frame fr[FR3_MAX_NB];
    const fr3_frame *f;
    double r[3], *J = out + 12;
    int a, j;
    frames(m, q, v, fr);
    f = fr + m->nb - 1;
    mv3(f->R, m->ee, r);
    for (a = 0; a < 3; a++) out[a] = f->O[a] + r[a];
    memcpy(out + 3, f->R, 9 * sizeof(double));
    for (j = 0; j < nv; j++) {           /* J_O - r x J_W (column-wise), J_W */
        const double w0 = f->JW[j], w1 = f->JW[nv + j], w2 = f->JW[2 * nv + j];
        J[j] = f->JO[j] - (r[1] * w2 - r[2] * w1);
        J[nv + j] = f->JO[nv + j] - (r[2] * w0 - r[0] * w2);
        J[2 * nv + j] = f->JO[2 * nv + j] - (r[0] * w1 - r[1] * w0);
        J[3 * nv + j] = w0;
        J[4 * nv + j] = w1;
        J[5 * nv + j] = w2;
    }
    if (v) {                              /* a_p = a_O + alpha x r + W x (W x r) */
        double t1[3], t2[3], *ap = out + 12 + 6 * nv;
        cross(f->al, r, t1);
        cross(f->W, r, t2);
        cross(f->W, t2, t2);
        for (a = 0; a < 3; a++) { ap[a] = f->aO[a] + t1[a] + t2[a]; ap[3 + a] = f->al[a]; }
    }
    return 0;
}

static int all_finite(int n, const double *v)
{
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(v[i])) return 0;
    return 1;
}

/* n_sub fixed sub-steps of dt = h / n_sub with u held, as planar.c's fr_planar_step (RK4 when
 * stages == 0, else the explicit tableau a, b); on failure x_out is untouched, fail[0] = the
 * sub-step, fail[1] = the failing evaluation's code */
FR_API int fr3_step(const fr3 *m, int stages, const double *a, const double *b, const double *c,
                    const double *x0, const double *u, double h, int n_sub, double *x_out, int *fail)
{
    const int nx = m->nq + m->nv;
    const double dt = h / n_sub;
    double x[FR3_MAX_NQ + FR3_MAX_NV], xt[FR3_MAX_NQ + FR3_MAX_NV], K[FR3_MAX_STAGES][FR3_MAX_NQ + FR3_MAX_NV];
    double adt[FR3_MAX_STAGES][FR3_MAX_STAGES], bdt[FR3_MAX_STAGES];
    int i, j, l, s, info;
    (void)c;
    fail[0] = fail[1] = 0;
    if (n_sub < 1 || stages < 0 || stages > FR3_MAX_STAGES) return FR3_STEP_BAD_ARGUMENT;
    memcpy(x, x0, sizeof(double) * (size_t)nx);
    for (j = 0; j < stages; j++) {
        for (s = 0; s < j; s++) adt[j][s] = a[j * stages + s] * dt;
        bdt[j] = b[j] * dt;
    }
    for (i = 0; i < n_sub; i++) {
        fail[0] = i;
        memcpy(xt, x, sizeof(double) * (size_t)nx);
        if (stages == 0) {
            const double hdt = 0.5 * dt, dt6 = dt / 6.0;
            if ((info = fr3_rhs(m, x, u, K[0]))) goto failed;
            if (!all_finite(nx, K[0])) return FR3_STEP_NONFINITE_DERIVATIVE;
            for (l = 0; l < nx; l++) xt[l] = x[l] + hdt * K[0][l];
            if ((info = fr3_rhs(m, xt, u, K[1]))) goto failed;
            for (l = 0; l < nx; l++) xt[l] = x[l] + hdt * K[1][l];
            if ((info = fr3_rhs(m, xt, u, K[2]))) goto failed;
            for (l = 0; l < nx; l++) xt[l] = x[l] + dt * K[2][l];
            if ((info = fr3_rhs(m, xt, u, K[3]))) goto failed;
            for (l = 0; l < nx; l++) xt[l] = x[l] + dt6 * (K[0][l] + 2.0 * K[1][l] + 2.0 * K[2][l] + K[3][l]);
        } else {
            if ((info = fr3_rhs(m, x, u, K[0]))) goto failed;
            if (!all_finite(nx, K[0])) return FR3_STEP_NONFINITE_DERIVATIVE;
            for (j = 1; j < stages; j++) {
                for (l = 0; l < nx; l++) {
                    double acc = 0.0;
                    for (s = 0; s < j; s++) acc += adt[j][s] * K[s][l];
                    xt[l] = x[l] + acc;
                }
                if ((info = fr3_rhs(m, xt, u, K[j]))) goto failed;
            }
            for (l = 0; l < nx; l++) {
                double acc = 0.0;
                for (s = 0; s < stages; s++) acc += bdt[s] * K[s][l];
                xt[l] = x[l] + acc;
            }
        }
        if (!all_finite(nx, xt)) return FR3_STEP_NONFINITE_STATE;
        memcpy(x, xt, sizeof(double) * (size_t)nx);
    }
    memcpy(x_out, x, sizeof(double) * (size_t)nx);
    fail[0] = 0;
    return FR3_STEP_OK;
failed:
    fail[1] = info;
    return all_finite(nx, x) && all_finite(nx, xt) ? FR3_STEP_FAILED : FR3_STEP_NONFINITE_STATE;
}
