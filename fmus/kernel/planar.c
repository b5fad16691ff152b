/*
 * planar.c -- compiled dynamics kernel of the planar flexible space robot (flexrobot).
 *
 * A plain C library with a C ABI, loaded by flexrobot.kernel through ctypes: it needs no
 * Python.h, and any CPython 3 host on the platform can load it.
 *
 * It evaluates the same equations as flexrobot.robot.model.RobotModel, from the constants
 * that model precomputes (one source for the geometry, the modal integrals and the maps):
 *
 *     M(q) q'' + h(q, q') + K q = E(q) F         (paper 1, Eq. 28 with Eq. 24;
 *                                                 paper 2, Eq. 21 with Eq. 19)
 *
 * with M = C^T C and h = C^T gamma over the "virtual points" of the exact quadrature
 * (model.py's module docstring): the rows of C (2P x N) are the body-frame Jacobians of the
 * virtual points,
 *
 *     C[(v, i), :] = L0_v (R(theta_k)^T J_Ok)[i, :] * mask_k + Cconst[(v, i), :]
 *                    - [i = x] e_theta_k^T sum_j LphiT[v, j] eta_j,
 *
 * and gamma = Gamma z with the velocity-product vector
 * z = [R^T a_O^vp (x: 4, y: 4), theta_k'^2 (4), theta_k' eta_j' (ne), theta_k'^2 eta_j (ne)].
 *
 * Geometric stiffening (RobotModel(..., stiffening="foreshortening"), stiffening.py): every
 * arm point is drawn back along the root tangent by a(x) = -1/2 eta^T D(x) eta. The arm has
 * more virtual points (the D_p functions of the extended Gram factor), each with a symmetric
 * matrix Y_c, and their rows gain
 *
 *     x row, the arm's eta columns:  -(Y_c eta)^T          (d a_c' / d eta')
 *     y row, the arm's theta column: a_c = -1/2 eta^T Y_c eta
 *     gamma_c += [-theta'^2 a_c - eta'^T Y_c eta',  2 theta' a_c'],  a_c' = -eta^T Y_c eta';
 *
 * the next body's origin moves with the tip shortening a(L) = -1/2 eta^T D(L) eta: o_k =
 * [L_k + a(L), u(L)], its Jacobian gains R(theta_k) e_x (-D(L) eta)^T in the arm's eta
 * columns and its velocity-product acceleration R(theta_k) [-eta'^T D(L) eta', 2 theta' a'(L)].
 *
 * Entry points (all return 0 on success):
 *   fr_planar_new / fr_planar_free    copy the model's constants into one block / free it
 *   fr_planar_mass_h                  M (N x N, full) and, given q', h
 *   fr_planar_qdd                     q'' by a Cholesky factorization of the SPD M
 *   fr_planar_rhs                     x' = [q', q''] for x = [q, q']
 *   fr_planar_jacobian                d x'/dx by finite differences (RobotModel.jacobian)
 *   fr_planar_outputs                 q'', end-effector pose and rate, tip deflections and
 *                                     their rates and accelerations, energy
 *   fr_planar_step                    n fixed sub-steps of RK4 or of an explicit tableau
 *                                     (A, B, C passed in: DOP853-fixed uses scipy's), the
 *                                     input held or ramped, u(t) = u0 + (t - t0) s
 *   fr_planar_partition               the vibration law's partition (paper 2, Eqs. 22-24)
 *   fr_stein_smith                    X = Ac^T X Ac + W by Smith's doubling, for the
 *                                     vibration laws' Newton-Kleinman DARE (Eq. 62), its
 *                                     products by the host's BLAS dgemm (a pointer passed in:
 *                                     scipy.linalg.cython_blas's), so the doubling runs at BLAS
 *                                     speed without numpy's per-call cost
 *   fr_newton_kleinman                the vibration laws' warm-started Newton-Kleinman DARE
 *                                     (Eq. 62), its Stein equations by fr_stein_smith, its
 *                                     products by the host's dgemm, its solves by small_solve
 *   fr_local_guess                    the vibration laws' "local" warm start: the affine
 *                                     combination of recent Riccati solutions, its small
 *                                     least-squares solve by the host's LAPACK dgesv
 *   fr_riccati_gain                   the laws' LQR gain (R + B^T P B)^-1 B^T P A
 *   fr_zoh_generator                  the laws' design model (Eqs. 56, 68, 69) and the matrix
 *                                     whose exponential is its zero-order hold (Eq. 58)
 *   fr_expm                           the matrix exponential: scaling and squaring, Pade
 *                                     degree 3 to 13 (Higham 2005), by dgemm and small_solve
 *   fr_zoh_generator_blocks           the same from the partition's blocks (any number of
 *                                     rigid coordinates: the 3-D out-of-plane law)
 *   fr_zoh_from_generator             A_hat, B_hat from a ZOH generator: its blocks scaled
 *                                     by powers of two, fr_expm, unscaled
 *   fr_design_zoh                     the laws' A_hat, B_hat: fr_zoh_generator, then
 *                                     fr_zoh_from_generator
 * A positive return value of the solving functions is the Cholesky pivot (1-based) that was
 * not positive, as LAPACK's info.
 *
 * A model block is read-only after fr_planar_new; every scratch array lives on the stack, so
 * the functions are reentrant and may be called from several threads at once.
 *
 * ABI 2: the stiffening constants in fr_planar_new, a12 and a23 in fr_planar_outputs, t0
 * and the input slope in fr_planar_step. ABI 3: fr_stein_smith, fr_newton_kleinman,
 * fr_local_guess. ABI 4 (this file): fr_riccati_gain, fr_zoh_generator, fr_expm,
 * fr_zoh_generator_blocks, fr_zoh_from_generator, fr_design_zoh, fr_planar_jacobian;
 * fr_newton_kleinman takes no dgesv any more (its work: 6 n^2 + 3 n m + m^2 doubles).
 *
 * Compile with -ffp-contract=off (setup.py does): no fused multiply-adds, so the rounding
 * follows the C source, as numpy's does.
 */

#include <math.h>
#include <stdlib.h>
#include <string.h>

#if defined(_WIN32)
#define FR_API __declspec(dllexport)
#else
#define FR_API __attribute__((visibility("default")))
#endif

#define FR_ABI_VERSION 4
/* largest model: N = 6 + nA + nB coordinates */
#define FR_MAX_N 48
/* virtual points: 3 + (nA + 2) + (nB + 2) + 3 = N + 4 for the paper's model; with stiffening
 * the arms carry the kept directions of their extended Gram factor (13 each for 5 modes) */
#define FR_MAX_NV 128
#define FR_MAX_ARM_MODES 24
#define FR_MAX_ROWS (2 * FR_MAX_NV)
#define FR_MAX_Z (12 + 2 * (FR_MAX_N - 6))
#define FR_MAX_U 64
#define FR_MAX_STAGES 16

#ifndef FR_SOURCE_SHA256
#define FR_SOURCE_SHA256 "unknown"
#endif

/* step failure codes (fr_planar_step's return value) */
#define FR_STEP_OK 0
#define FR_STEP_NONFINITE_DERIVATIVE 1     /* the first stage of a sub-step */
#define FR_STEP_NONFINITE_STATE 2          /* the state after a sub-step */
#define FR_STEP_NOT_SPD 3                  /* a mass matrix was not positive definite */
#define FR_STEP_BAD_ARGUMENT 4

/* a sparse matrix by rows (the exact zeros of a dense one dropped; the order of each row's
 * terms is kept, so a product sums the same terms in the same order as the dense loop) */
typedef struct {
    int rows;
    int *start;                     /* rows + 1 */
    int *col;
    double *val;
} fr_csr;

typedef struct fr_planar {
    int abi;
    int n, na, nb, ne, nv, nu, nz;
    int body_forces;                /* lim1992: Fx1, Fy1 along the platform's body axes */
    double ox[3], hy, le;           /* next-origin offsets (hinge x, L_A, L_B), hinge y, L_E */
    int rowbody[FR_MAX_NV];         /* body (0..3) of each virtual point */
    double *l0;                     /* nv        L0 of each virtual point */
    double *cconst;                 /* 2nv x n   constant part of C */
    double *mask;                   /* 4 x n     1 where column j moves the origin of body k */
    double *phila, *philb;          /* nA, nB    Phi_A(L_A), Phi_B(L_B) */
    double *k;                      /* n x n     stiffness (dense: the energy) */
    fr_csr lphit;                   /* nv x ne   L_(2+j),c over the row's own arm */
    fr_csr gmap;                    /* 2nv x nz  Gamma: gamma = Gamma z */
    fr_csr ks;                      /* n x n     stiffness */
    fr_csr es;                      /* n x nu    input map (lim1992: columns 0, 1 zero) */
    /* foreshortening (stiff = 1): arm k = 0 (A), 1 (B) */
    int stiff;
    int arm_row0[2], arm_rows[2];   /* first virtual point of the arm and how many */
    double *y[2];                   /* arm_rows x n_k x n_k   Y_c of each of the arm's points */
    double *dl[2];                  /* n_k x n_k              D(L) */
} fr_planar;

static size_t csr_size(int rows, int cols)
{
    /* worst case: dense */
    return (size_t)(rows + 1) * sizeof(int) + (size_t)rows * cols * (sizeof(int) + sizeof(double));
}

/* fill a CSR from a dense row-major matrix at *mem (aligned for doubles); advances *mem */
static void csr_from_dense(fr_csr *a, int rows, int cols, const double *dense, char **mem)
{
    int r, j, nnz = 0;
    for (r = 0; r < rows * cols; r++) nnz += dense[r] != 0.0;
    a->rows = rows;
    a->val = (double *)*mem;
    *mem += sizeof(double) * (size_t)nnz;
    a->start = (int *)*mem;
    *mem += sizeof(int) * (size_t)(rows + 1);
    a->col = (int *)*mem;
    *mem += sizeof(int) * (size_t)nnz;
    *mem += (8 - ((size_t)*mem % 8)) % 8;
    nnz = 0;
    for (r = 0; r < rows; r++) {
        a->start[r] = nnz;
        for (j = 0; j < cols; j++)
            if (dense[r * cols + j] != 0.0) {
                a->val[nnz] = dense[r * cols + j];
                a->col[nnz] = j;
                nnz++;
            }
    }
    a->start[rows] = nnz;
}

/* a[r, :] . v */
static double csr_dot(const fr_csr *a, int r, const double *v)
{
    double acc = 0.0;
    int i;
    for (i = a->start[r]; i < a->start[r + 1]; i++) acc += a->val[i] * v[a->col[i]];
    return acc;
}

/* kinematics of the body origins at (q, q') */
typedef struct {
    double c[4], s[4];              /* cos, sin of the absolute body angles */
    double ox[3];                   /* next-origin offsets along the body x axes (with a(L)) */
    double ash[2];                  /* tip shortenings a12, a23 (0 without stiffening) */
    double dx[3], dy[3];            /* R(theta_k) o_k: origin k -> origin k + 1, inertial */
    double jf[2][FR_MAX_N];         /* Jacobian of the origins before masking */
    double a[4][2];                 /* velocity-product accelerations of the origins */
} fr_kin;

FR_API int fr_abi_version(void) { return FR_ABI_VERSION; }
FR_API const char *fr_source_sha256(void) { return FR_SOURCE_SHA256; }
FR_API int fr_max_n(void) { return FR_MAX_N; }
FR_API int fr_max_virtual_points(void) { return FR_MAX_NV; }
FR_API int fr_max_stiffened_arm_modes(void) { return FR_MAX_ARM_MODES; }

FR_API void fr_planar_free(fr_planar *m) { free(m); }

/*
 * stiff = 0: the paper's model (nv = n + 4; arm_rows, y_a, y_b, dl_a, dl_b unused, may be NULL).
 * stiff = 1: foreshortening; arm_rows = [first row of arm A, its rows, first row of arm B, its
 * rows] (consistent with rowbody), y_a (rows_A x nA x nA), y_b, dl_a (nA x nA), dl_b.
 */
FR_API fr_planar *fr_planar_new(int n, int na, int nb, int nv, int nu, int body_forces,
                                const double *ox, double hy, double le, const int *rowbody,
                                const double *l0, const double *cconst, const double *mask,
                                const double *phila, const double *philb, const double *lphit,
                                const double *gmap, const double *k, const double *e,
                                int stiff, const int *arm_rows, const double *y_a,
                                const double *y_b, const double *dl_a, const double *dl_b)
{
    int ne = na + nb, nz = 12 + 2 * ne, i, r;
    size_t nd, ny = 0;
    fr_planar *m;
    double *p;
    if (na < 0 || nb < 0 || n != 6 + ne || n > FR_MAX_N || nv < 6 || nv > FR_MAX_NV || nu < 0
        || nu > FR_MAX_U)
        return NULL;
    if (!stiff && nv != n + 4) return NULL;
    if (stiff && (na > FR_MAX_ARM_MODES || nb > FR_MAX_ARM_MODES)) return NULL;
    for (i = 0; i < nv; i++)
        if (rowbody[i] < 0 || rowbody[i] > 3) return NULL;
    if (stiff) {
        if (!arm_rows || !y_a || !y_b || !dl_a || !dl_b) return NULL;
        for (i = 0; i < 2; i++) {
            const int r0 = arm_rows[2 * i], nr = arm_rows[2 * i + 1], nk = i ? nb : na;
            if (r0 < 0 || nr < 0 || r0 + nr > nv) return NULL;
            for (r = r0; r < r0 + nr; r++)
                if (rowbody[r] != i + 1) return NULL;
            ny += (size_t)nr * nk * nk + (size_t)nk * nk;
        }
    }
    nd = (size_t)nv + 2u * nv * n + 4u * n + ne + (size_t)n * n + ny;
    m = (fr_planar *)malloc(sizeof(fr_planar) + nd * sizeof(double) + csr_size(nv, ne)
                            + csr_size(2 * nv, nz) + csr_size(n, n) + csr_size(n, nu) + 64);
    if (!m) return NULL;
    m->abi = FR_ABI_VERSION;
    m->n = n; m->na = na; m->nb = nb; m->ne = ne; m->nv = nv; m->nu = nu; m->nz = nz;
    m->body_forces = body_forces;
    m->ox[0] = ox[0]; m->ox[1] = ox[1]; m->ox[2] = ox[2];
    m->hy = hy; m->le = le;
    memcpy(m->rowbody, rowbody, sizeof(int) * (size_t)nv);
    p = (double *)(m + 1);
#define FR_TAKE(field, src, count) do { m->field = p; if ((count) > 0) memcpy(p, src, sizeof(double) * (size_t)(count)); p += (count); } while (0)
    FR_TAKE(l0, l0, nv);
    FR_TAKE(cconst, cconst, 2 * nv * n);
    FR_TAKE(mask, mask, 4 * n);
    FR_TAKE(phila, phila, na);
    FR_TAKE(philb, philb, nb);
    FR_TAKE(k, k, n * n);
    m->stiff = stiff ? 1 : 0;
    m->arm_row0[0] = m->arm_row0[1] = m->arm_rows[0] = m->arm_rows[1] = 0;
    m->y[0] = m->y[1] = m->dl[0] = m->dl[1] = NULL;
    if (stiff) {
        m->arm_row0[0] = arm_rows[0]; m->arm_rows[0] = arm_rows[1];
        m->arm_row0[1] = arm_rows[2]; m->arm_rows[1] = arm_rows[3];
        FR_TAKE(y[0], y_a, arm_rows[1] * na * na);
        FR_TAKE(y[1], y_b, arm_rows[3] * nb * nb);
        FR_TAKE(dl[0], dl_a, na * na);
        FR_TAKE(dl[1], dl_b, nb * nb);
    }
#undef FR_TAKE
    {
        char *mem = (char *)p;
        csr_from_dense(&m->lphit, nv, ne, lphit, &mem);
        csr_from_dense(&m->gmap, 2 * nv, nz, gmap, &mem);
        csr_from_dense(&m->ks, n, n, k, &mem);
        csr_from_dense(&m->es, n, nu, e, &mem);
    }
    return m;
}

/* origins' kinematics (model.py, RobotModel._origins) */
static void kinematics(const fr_planar *m, const double *q, const double *qd, fr_kin *kn)
{
    const int n = m->n, na = m->na, nb = m->nb;
    const double *c = kn->c, *s = kn->s;
    double ua = 0.0, ub = 0.0, oy[3];
    int j, k;
    for (k = 0; k < 4; k++) {
        kn->c[k] = cos(q[2 + k]);
        kn->s[k] = sin(q[2 + k]);
    }
    double deta[2][FR_MAX_ARM_MODES];   /* D(L) eta of each arm (stiffening) */
    for (j = 0; j < na; j++) ua += m->phila[j] * q[6 + j];          /* u12 */
    for (j = 0; j < nb; j++) ub += m->philb[j] * q[6 + na + j];     /* u23 */
    oy[0] = m->hy; oy[1] = ua; oy[2] = ub;
    kn->ox[0] = m->ox[0]; kn->ox[1] = m->ox[1]; kn->ox[2] = m->ox[2];
    kn->ash[0] = kn->ash[1] = 0.0;
    if (m->stiff) {
        /* the tips are drawn back by the shortening: o_k = [L_k + a_k(L), u_k(L)],
         * a(L) = -1/2 eta^T D(L) eta (stiffening.py, Foreshortening.tip) */
        for (k = 0; k < 2; k++) {
            const int nk = k ? nb : na, off = 6 + (k ? na : 0);
            const double *dl = m->dl[k];
            double acc = 0.0;
            int i;
            for (i = 0; i < nk; i++) {
                double d = 0.0;
                for (j = 0; j < nk; j++) d += dl[i * nk + j] * q[off + j];
                deta[k][i] = d;
                acc += q[off + i] * d;
            }
            kn->ash[k] = -0.5 * acc;
            kn->ox[k + 1] += kn->ash[k];
        }
    }
    for (k = 0; k < 3; k++) {
        kn->dx[k] = c[k] * kn->ox[k] - s[k] * oy[k];
        kn->dy[k] = s[k] * kn->ox[k] + c[k] * oy[k];
    }
    /* columns: e_X, e_Y, R(theta_k) S o_k, 0 (end-effector angle), R(theta_A,B) e_y Phi(L)^T */
    kn->jf[0][0] = 1.0; kn->jf[1][0] = 0.0;
    kn->jf[0][1] = 0.0; kn->jf[1][1] = 1.0;
    for (k = 0; k < 3; k++) {
        kn->jf[0][2 + k] = -kn->dy[k];
        kn->jf[1][2 + k] = kn->dx[k];
    }
    kn->jf[0][5] = 0.0; kn->jf[1][5] = 0.0;
    for (j = 0; j < na; j++) {
        kn->jf[0][6 + j] = -s[1] * m->phila[j];
        kn->jf[1][6 + j] = c[1] * m->phila[j];
    }
    for (j = 0; j < nb; j++) {
        kn->jf[0][6 + na + j] = -s[2] * m->philb[j];
        kn->jf[1][6 + na + j] = c[2] * m->philb[j];
    }
    if (m->stiff) {
        /* R(theta_k) e_x d a_k(L) / d eta_k = R(theta_k) e_x (-D_k(L) eta_k)^T */
        for (j = 0; j < na; j++) {
            kn->jf[0][6 + j] += c[1] * -deta[0][j];
            kn->jf[1][6 + j] += s[1] * -deta[0][j];
        }
        for (j = 0; j < nb; j++) {
            kn->jf[0][6 + na + j] += c[2] * -deta[1][j];
            kn->jf[1][6 + na + j] += s[2] * -deta[1][j];
        }
    }
    (void)n;
    if (qd) {
        double uda = 0.0, udb = 0.0, ody[3], odx[3] = {0.0, 0.0, 0.0}, avp[3] = {0.0, 0.0, 0.0};
        double ax = 0.0, ay = 0.0;
        for (j = 0; j < na; j++) uda += m->phila[j] * qd[6 + j];
        for (j = 0; j < nb; j++) udb += m->philb[j] * qd[6 + na + j];
        ody[0] = 0.0; ody[1] = uda; ody[2] = udb;
        if (m->stiff) {
            /* a'(L) = -eta^T D(L) eta' and the velocity-product part of a''(L), -eta'^T D(L) eta' */
            for (k = 0; k < 2; k++) {
                const int nk = k ? nb : na, off = 6 + (k ? na : 0);
                const double *dl = m->dl[k];
                double rate = 0.0, vp = 0.0;
                int i;
                for (i = 0; i < nk; i++) {
                    double d = 0.0;
                    for (j = 0; j < nk; j++) d += qd[off + j] * dl[j * nk + i];
                    rate += deta[k][i] * qd[off + i];
                    vp += d * qd[off + i];
                }
                odx[k + 1] = -rate;
                avp[k + 1] = -vp;
            }
        }
        kn->a[0][0] = kn->a[0][1] = 0.0;
        for (k = 0; k < 3; k++) {
            const double wk = qd[2 + k];
            /* b = -theta'^2 o + 2 theta' S o' + [a''^vp, 0], S o' = [-o'_y, o'_x] */
            const double bx = -wk * wk * kn->ox[k] - 2.0 * wk * ody[k] + avp[k];
            const double by = -wk * wk * oy[k] + 2.0 * wk * odx[k];
            ax += c[k] * bx - s[k] * by;
            ay += s[k] * bx + c[k] * by;
            kn->a[k + 1][0] = ax;
            kn->a[k + 1][1] = ay;
        }
    }
}

/* the f = D_p terms of the arms' virtual points (model.py, RobotModel._add_foreshortening;
 * stiffening.py, Foreshortening.virtual_terms): x row -(Y_c eta)^T in the arm's eta columns,
 * y row a_c = -1/2 eta^T Y_c eta in its theta column; given q', gamma_c gains
 * [-theta'^2 a_c - eta'^T Y_c eta', 2 theta' a_c'], a_c' = -eta^T Y_c eta' */
static void foreshortening(const fr_planar *m, const double *q, const double *qd, double *C,
                           double *gamma)
{
    const int n = m->n;
    int k, v, i, j;
    for (k = 0; k < 2; k++) {
        const int nk = k ? m->nb : m->na, off = 6 + (k ? m->na : 0), col = 3 + k;
        const double *eta = q + off, *etad = qd ? qd + off : NULL;
        const double w = qd ? qd[col] : 0.0;
        for (v = 0; v < m->arm_rows[k]; v++) {
            const int row = m->arm_row0[k] + v;
            const double *Y = m->y[k] + (size_t)v * nk * nk;
            double *cx = C + (2 * row) * n, *cy = cx + n;
            double a = 0.0, ad = 0.0, vv = 0.0;
            for (i = 0; i < nk; i++) {
                double ye = 0.0, yd = 0.0;
                for (j = 0; j < nk; j++) ye += Y[i * nk + j] * eta[j];
                cx[off + i] += -ye;
                a += ye * eta[i];
                if (gamma) {
                    for (j = 0; j < nk; j++) yd += Y[i * nk + j] * etad[j];
                    ad += ye * etad[i];
                    vv += yd * etad[i];
                }
            }
            a = -0.5 * a;
            cy[col] += a;
            if (gamma) {
                ad = -ad;
                gamma[2 * row] += -w * w * a - vv;
                gamma[2 * row + 1] += 2.0 * w * ad;
            }
        }
    }
}

/* C (2nv x n, row-major) and, given q', gamma (2nv) (model.py, RobotModel._virtual) */
static void assemble(const fr_planar *m, const double *q, const double *qd, const fr_kin *kn,
                     double *C, double *gamma)
{
    const int n = m->n, nv = m->nv, ne = m->ne, na = m->na;
    double P[4][2][FR_MAX_N];       /* R(theta_k)^T J_f for the four bodies */
    int v, j, k, r;
    for (k = 0; k < 4; k++) {
        const double ck = kn->c[k], sk = kn->s[k];
        for (j = 0; j < n; j++) {
            P[k][0][j] = ck * kn->jf[0][j] + sk * kn->jf[1][j];
            P[k][1][j] = -sk * kn->jf[0][j] + ck * kn->jf[1][j];
        }
    }
    for (v = 0; v < nv; v++) {
        const int b = m->rowbody[v];
        const double l0 = m->l0[v];
        const double *mk = m->mask + b * n;
        double *cx = C + (2 * v) * n, *cy = cx + n;
        const double *kx = m->cconst + (2 * v) * n, *ky = kx + n;
        for (j = 0; j < n; j++) {
            const double lm = l0 * mk[j];
            cx[j] = P[b][0][j] * lm + kx[j];
            cy[j] = P[b][1][j] * lm + ky[j];
        }
        /* the [-eta_j, 0]^T e_theta^T part of B_phi_j, in the row's own theta column */
        cx[2 + b] -= csr_dot(&m->lphit, v, q + 6);
    }
    if (qd && gamma) {
        double z[FR_MAX_Z];
        const double w1 = qd[3], w2 = qd[4];
        for (k = 1; k < 4; k++) {
            const double ax = kn->a[k][0], ay = kn->a[k][1];
            z[k] = kn->c[k] * ax + kn->s[k] * ay;
            z[4 + k] = kn->c[k] * ay - kn->s[k] * ax;
        }
        z[0] = 0.0; z[4] = 0.0;
        for (k = 0; k < 4; k++) z[8 + k] = qd[2 + k] * qd[2 + k];
        for (j = 0; j < ne; j++) {
            const int onA = j < na;
            z[12 + j] = qd[6 + j] * (onA ? w1 : w2);
            z[12 + ne + j] = q[6 + j] * (onA ? w1 * w1 : w2 * w2);
        }
        for (r = 0; r < 2 * nv; r++) gamma[r] = csr_dot(&m->gmap, r, z);
    }
    if (m->stiff) foreshortening(m, q, qd, C, qd && gamma ? gamma : NULL);
}

/* M = C^T C (full, row-major) and, given gamma, h = C^T gamma: rank-two updates, one per
 * virtual point (its x and y rows); columns where both rows are exactly zero, about half of
 * them, are skipped */
static void mass_h(const fr_planar *m, const double *C, const double *gamma, double *M, double *h)
{
    const int n = m->n, nv = m->nv;
    int v, a, b;
    memset(M, 0, sizeof(double) * (size_t)(n * n));
    if (h) memset(h, 0, sizeof(double) * (size_t)n);
    for (v = 0; v < nv; v++) {
        const double *cx = C + (2 * v) * n, *cy = cx + n;
        const double gx = gamma ? gamma[2 * v] : 0.0, gy = gamma ? gamma[2 * v + 1] : 0.0;
        for (a = 0; a < n; a++) {
            const double ax = cx[a], ay = cy[a];
            double *Ma = M + a * n;
            if (ax == 0.0 && ay == 0.0) continue;
            if (h) h[a] += ax * gx + ay * gy;
            for (b = 0; b <= a; b++) Ma[b] += ax * cx[b] + ay * cy[b];
        }
    }
    for (a = 0; a < n; a++)
        for (b = 0; b < a; b++) M[b * n + a] = M[a * n + b];
}

/* b := M^-1 b by Cholesky M = L L^T (right-looking: after column j is scaled, the trailing
 * lower triangle takes the rank-one update; L overwrites a copy of M's lower triangle);
 * returns the LAPACK-style info */
static int chol_solve(int n, const double *M, double *b)
{
    double L[FR_MAX_N * FR_MAX_N], col[FR_MAX_N];
    int i, j, k;
    memcpy(L, M, sizeof(double) * (size_t)(n * n));
    for (j = 0; j < n; j++) {
        double d = L[j * n + j];
        if (!(d > 0.0)) return j + 1;                   /* also NaN */
        d = sqrt(d);
        L[j * n + j] = d;
        for (i = j + 1; i < n; i++) col[i] = L[i * n + j] /= d;
        for (i = j + 1; i < n; i++) {
            double *Li = L + i * n;
            const double lij = col[i];
            for (k = j + 1; k <= i; k++) Li[k] -= lij * col[k];
        }
    }
    for (i = 0; i < n; i++) {                           /* L y = b */
        const double *Li = L + i * n;
        double acc = b[i];
        for (k = 0; k < i; k++) acc -= Li[k] * b[k];
        b[i] = acc / Li[i];
    }
    for (i = n - 1; i >= 0; i--) {                      /* L^T x = y */
        double acc = b[i];
        for (k = i + 1; k < n; k++) acc -= L[k * n + i] * b[k];
        b[i] = acc / L[i * n + i];
    }
    return 0;
}

/* rhs = E F - h - K q (+ the platform thrusters of lim1992) (+ qext) */
static void rhs_force(const fr_planar *m, const double *q, const double *h, const double *F,
                      const double *qext, double *rhs)
{
    const int n = m->n;
    int i;
    for (i = 0; i < n; i++) rhs[i] = csr_dot(&m->es, i, F) - h[i] - csr_dot(&m->ks, i, q);
    if (m->body_forces) {
        /* lim1992: Fx1, Fy1 act along the platform's body axes (paper 1, Eq. 23) */
        const double c = cos(q[2]), s = sin(q[2]), f1 = F[0], f2 = F[1];
        rhs[0] += c * f1 - s * f2;
        rhs[1] += s * f1 + c * f2;
    }
    if (qext)
        for (i = 0; i < n; i++) rhs[i] += qext[i];
}

FR_API int fr_planar_mass_h(const fr_planar *m, const double *q, const double *qd, double *M, double *h)
{
    double C[FR_MAX_ROWS * FR_MAX_N], gamma[FR_MAX_ROWS];
    fr_kin kn;
    kinematics(m, q, qd, &kn);
    assemble(m, q, qd, &kn, C, qd ? gamma : NULL);
    mass_h(m, C, qd ? gamma : NULL, M, qd ? h : NULL);
    return 0;
}

/* q'' at (q, q', F) and, if M_out is given, M there */
static int solve_qdd(const fr_planar *m, const double *q, const double *qd, const double *F,
                     const double *qext, double *qdd, double *M_out, fr_kin *kn_out)
{
    double C[FR_MAX_ROWS * FR_MAX_N], gamma[FR_MAX_ROWS], Mloc[FR_MAX_N * FR_MAX_N], h[FR_MAX_N];
    double *M = M_out ? M_out : Mloc;
    fr_kin knloc, *kn = kn_out ? kn_out : &knloc;
    kinematics(m, q, qd, kn);
    assemble(m, q, qd, kn, C, gamma);
    mass_h(m, C, gamma, M, h);
    rhs_force(m, q, h, F, qext, qdd);
    return chol_solve(m->n, M, qdd);
}

FR_API int fr_planar_qdd(const fr_planar *m, const double *q, const double *qd, const double *F,
                         const double *qext, double *qdd)
{
    return solve_qdd(m, q, qd, F, qext, qdd, NULL, NULL);
}

/* The Jacobian d[q', q'']/d[q, q'] (row-major 2n x 2n) as RobotModel.jacobian computes it: the
 * q' block is I; the columns of X and Y (0 and 1) are zero; every other column j a finite
 * difference of q'' with the relative step d = eps max(1, |x_j|): central, (q''(x + d e_j) -
 * q''(x - d e_j)) / (2 d), or forward, (q''(x + d e_j) - q''(x)) / d. qext may be NULL.
 * Returns 0 or the Cholesky pivot that failed (as fr_planar_qdd). */
FR_API int fr_planar_jacobian(const fr_planar *m, const double *x, const double *F, const double *qext,
                              double eps, int central, double *J)
{
    const int n = m->n, n2 = 2 * n;
    double xp[2 * FR_MAX_N], f0[FR_MAX_N], fp[FR_MAX_N], fm[FR_MAX_N];
    int i, j, info;
    memset(J, 0, sizeof(double) * (size_t)(n2 * n2));
    for (i = 0; i < n; i++) J[i * n2 + n + i] = 1.0;
    if (!central && (info = solve_qdd(m, x, x + n, F, qext, f0, NULL, NULL))) return info;
    memcpy(xp, x, sizeof(double) * (size_t)n2);
    for (j = 2; j < n2; j++) {
        const double d = eps * fmax(1.0, fabs(x[j]));
        xp[j] = x[j] + d;
        if ((info = solve_qdd(m, xp, xp + n, F, qext, fp, NULL, NULL))) return info;
        if (central) {
            xp[j] = x[j] - d;
            if ((info = solve_qdd(m, xp, xp + n, F, qext, fm, NULL, NULL))) return info;
            for (i = 0; i < n; i++) J[(n + i) * n2 + j] = (fp[i] - fm[i]) / (2 * d);
        } else {
            for (i = 0; i < n; i++) J[(n + i) * n2 + j] = (fp[i] - f0[i]) / d;
        }
        xp[j] = x[j];
    }
    return 0;
}

FR_API int fr_planar_rhs(const fr_planar *m, const double *x, const double *F, double *xdot)
{
    const int n = m->n;
    memcpy(xdot, x + n, sizeof(double) * (size_t)n);
    return solve_qdd(m, x, x + n, F, NULL, xdot + n, NULL, NULL);
}

/* out = [q'' (n), xe, ye, thetae, xe', ye', thetae', u12, u23, u12', u23', u12'', u23'', energy,
 *        a12, a23] (model.py, RobotModel.outputs without the drawing points and the momentum;
 * a12, a23: the tip shortenings, 0 without stiffening) */
FR_API int fr_planar_outputs(const fr_planar *m, const double *x, const double *F, double *out)
{
    const int n = m->n, na = m->na, nb = m->nb;
    const double *q = x, *qd = x + n;
    const double *mk3 = m->mask + 3 * n;
    double M[FR_MAX_N * FR_MAX_N], *qdd = out, *o = out + n;
    double rx = 0.0, ry = 0.0, ekin = 0.0, epot = 0.0;
    double tip[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    fr_kin kn;
    int info, i, j;
    info = solve_qdd(m, q, qd, F, NULL, qdd, M, &kn);
    if (info) return info;
    /* end-effector pose: O_3 + R(theta_3) [L_E, 0] (paper 2, Eq. 34) */
    o[0] = q[0] + kn.dx[0] + kn.dx[1] + kn.dx[2] + kn.c[3] * m->le;
    o[1] = q[1] + kn.dy[0] + kn.dy[1] + kn.dy[2] + kn.s[3] * m->le;
    o[2] = q[5];
    /* its rate J_E q' */
    for (j = 0; j < n; j++) {
        double jx = kn.jf[0][j] * mk3[j], jy = kn.jf[1][j] * mk3[j];
        if (j == 5) {
            jx += -kn.s[3] * m->le;
            jy += kn.c[3] * m->le;
        }
        rx += jx * qd[j];
        ry += jy * qd[j];
    }
    o[3] = rx; o[4] = ry; o[5] = qd[5];
    /* tip deflections (paper 2, Eq. 11) and their rates and accelerations */
    for (j = 0; j < na; j++) {
        tip[0] += m->phila[j] * q[6 + j];
        tip[2] += m->phila[j] * qd[6 + j];
        tip[4] += m->phila[j] * qdd[6 + j];
    }
    for (j = 0; j < nb; j++) {
        tip[1] += m->philb[j] * q[6 + na + j];
        tip[3] += m->philb[j] * qd[6 + na + j];
        tip[5] += m->philb[j] * qdd[6 + na + j];
    }
    for (i = 0; i < 6; i++) o[6 + i] = tip[i];
    /* kinetic plus strain energy, 1/2 q'^T M q' + 1/2 q^T K q */
    for (i = 0; i < n; i++) {
        double mi = 0.0, ki = 0.0;
        for (j = 0; j < n; j++) {
            mi += M[i * n + j] * qd[j];
            ki += m->k[i * n + j] * q[j];
        }
        ekin += qd[i] * mi;
        epot += q[i] * ki;
    }
    o[12] = 0.5 * ekin + 0.5 * epot;
    o[13] = kn.ash[0];
    o[14] = kn.ash[1];
    return 0;
}

static int all_finite(int n, const double *v)
{
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(v[i])) return 0;
    return 1;
}

/* the input at time t: F, or with a slope, F + S (t - t0) (written as the Python loop's
 * ContinuousSlave._ramped writes it: u + slope * (t - t0)) */
static const double *ramp(const fr_planar *m, const double *F, const double *S, double t0, double t,
                          double *Ft)
{
    int l;
    if (!S) return F;
    for (l = 0; l < m->nu; l++) Ft[l] = F[l] + S[l] * (t - t0);
    return Ft;
}

/*
 * n_sub fixed sub-steps of length dt = h / n_sub from x0 at time t0; x_out may alias x0.
 * The input is F held (S == NULL) or the ramp u(t) = F + (t - t0) S (S: nu slopes per s,
 * ContinuousSlave's input_hold = first), evaluated at every stage time as the Python loops do
 * (t = t0 + i dt, then t + dt/2, t + dt, or t + c_j dt).
 * stages == 0: classical RK4, written as flexrobot.numerics.integrator.Stepper._rk4 writes it.
 * stages > 0: the explicit tableau (a: stages x stages, row-major, b: stages, c: stages),
 * as Stepper._fixed_tableau evaluates it (x + dt a_j . K, then x + dt b . K).
 * On failure x_out is untouched and fail[0] = the 0-based sub-step, fail[1] = the Cholesky
 * info (code FR_STEP_NOT_SPD) or 0.
 */
FR_API int fr_planar_step(const fr_planar *m, int stages, const double *a, const double *b,
                          const double *c, const double *x0, const double *F, const double *S,
                          double t0, double h, int n_sub, double *x_out, int *fail)
{
    const int n2 = 2 * m->n;
    const double dt = h / n_sub;
    double x[2 * FR_MAX_N], xt[2 * FR_MAX_N], K[FR_MAX_STAGES][2 * FR_MAX_N];
    double adt[FR_MAX_STAGES][FR_MAX_STAGES], bdt[FR_MAX_STAGES], cdt[FR_MAX_STAGES];
    double Ft[FR_MAX_U];
    int i, j, l, s, info;
    fail[0] = fail[1] = 0;
    if (n_sub < 1 || stages < 0 || stages > FR_MAX_STAGES) return FR_STEP_BAD_ARGUMENT;
    memcpy(x, x0, sizeof(double) * (size_t)n2);
    for (j = 0; j < stages; j++) {
        for (s = 0; s < j; s++) adt[j][s] = a[j * stages + s] * dt;
        bdt[j] = b[j] * dt;
        cdt[j] = c[j] * dt;
    }
    for (i = 0; i < n_sub; i++) {
        const double t = t0 + i * dt;
        fail[0] = i;
        memcpy(xt, x, sizeof(double) * (size_t)n2);
        if (stages == 0) {
            const double hdt = 0.5 * dt, dt6 = dt / 6.0;
            if ((info = fr_planar_rhs(m, x, ramp(m, F, S, t0, t, Ft), K[0]))) goto not_spd;
            if (!all_finite(n2, K[0])) return FR_STEP_NONFINITE_DERIVATIVE;
            for (l = 0; l < n2; l++) xt[l] = x[l] + hdt * K[0][l];
            if ((info = fr_planar_rhs(m, xt, ramp(m, F, S, t0, t + 0.5 * dt, Ft), K[1]))) goto not_spd;
            for (l = 0; l < n2; l++) xt[l] = x[l] + hdt * K[1][l];
            if ((info = fr_planar_rhs(m, xt, ramp(m, F, S, t0, t + 0.5 * dt, Ft), K[2]))) goto not_spd;
            for (l = 0; l < n2; l++) xt[l] = x[l] + dt * K[2][l];
            if ((info = fr_planar_rhs(m, xt, ramp(m, F, S, t0, t + dt, Ft), K[3]))) goto not_spd;
            for (l = 0; l < n2; l++)
                xt[l] = x[l] + dt6 * (K[0][l] + 2.0 * K[1][l] + 2.0 * K[2][l] + K[3][l]);
        } else {
            if ((info = fr_planar_rhs(m, x, ramp(m, F, S, t0, t, Ft), K[0]))) goto not_spd;
            if (!all_finite(n2, K[0])) return FR_STEP_NONFINITE_DERIVATIVE;
            for (j = 1; j < stages; j++) {
                for (l = 0; l < n2; l++) {
                    double acc = 0.0;
                    for (s = 0; s < j; s++) acc += adt[j][s] * K[s][l];
                    xt[l] = x[l] + acc;
                }
                if ((info = fr_planar_rhs(m, xt, ramp(m, F, S, t0, t + cdt[j], Ft), K[j]))) goto not_spd;
            }
            for (l = 0; l < n2; l++) {
                double acc = 0.0;
                for (s = 0; s < stages; s++) acc += bdt[s] * K[s][l];
                xt[l] = x[l] + acc;
            }
        }
        if (!all_finite(n2, xt)) return FR_STEP_NONFINITE_STATE;
        memcpy(x, xt, sizeof(double) * (size_t)n2);
    }
    memcpy(x_out, x, sizeof(double) * (size_t)n2);
    fail[0] = 0;
    return FR_STEP_OK;
not_spd:
    /* a stage state that is no longer finite is reported as such, as Stepper reports it */
    fail[1] = info;
    return all_finite(n2, x) && all_finite(n2, xt) ? FR_STEP_NOT_SPD : FR_STEP_NONFINITE_STATE;
}

/*
 * The vibration controller's partitioned model (paper 2, Eqs. 22-24 and Appendix B;
 * flexrobot.controllers.docking.vibration.partition) at q = [q_r, 0], q' = [q_r', 0]:
 *   M (n x n) and h0 = h(q, q') (n);
 *   Kfd (n x ne): column j = ((M a + h)(q + s e_{6+j}) - (M a + h)(q - s e_{6+j})) / (2 s) with
 *       a = [acc_r, 0]: the central differences K_M^e + K_C^e, exact up to round-off because
 *       C and gamma are affine in q_e, so M a + h = C^T (C a + gamma) is quadratic in q_e;
 *   Ch (n x ne) = dh/dq'_e in closed form (h = C^T Gamma z, z linear in q'_e through the tip
 *       rates and theta_k' eta_j'; RobotModel.h_qd_jacobian_elastic).
 * All arrays row-major. Returns 0, or FR_STEP_BAD_ARGUMENT for s <= 0.
 */
static void inverse_dynamics(const fr_planar *m, const double *q, const double *qd, const double *acc,
                             double *f)
{
    double C[FR_MAX_ROWS * FR_MAX_N], gamma[FR_MAX_ROWS];
    const int n = m->n, rows = 2 * m->nv;
    fr_kin kn;
    int r, a;
    kinematics(m, q, qd, &kn);
    assemble(m, q, qd, &kn, C, gamma);
    for (r = 0; r < rows; r++) {                 /* v = C a + gamma */
        const double *cr = C + r * n;
        double acc_r = 0.0;
        for (a = 0; a < 6; a++) acc_r += cr[a] * acc[a];
        gamma[r] += acc_r;
    }
    for (a = 0; a < n; a++) f[a] = 0.0;          /* f = C^T v */
    for (r = 0; r < rows; r++) {
        const double *cr = C + r * n, vr = gamma[r];
        if (vr == 0.0) continue;
        for (a = 0; a < n; a++) f[a] += cr[a] * vr;
    }
}

FR_API int fr_planar_partition(const fr_planar *m, const double *qr, const double *qdr, const double *accr,
                               double s, double *M, double *h0, double *Kfd, double *Ch)
{
    const int n = m->n, ne = m->ne, na = m->na, rows = 2 * m->nv;
    double q[FR_MAX_N], qd[FR_MAX_N], acc[6], fp[FR_MAX_N], fm[FR_MAX_N];
    double C[FR_MAX_ROWS * FR_MAX_N], gamma[FR_MAX_ROWS];
    double dax[3][FR_MAX_N], day[3][FR_MAX_N], G[FR_MAX_ROWS * FR_MAX_N];
    double Dz[FR_MAX_Z * FR_MAX_N];
    fr_kin kn;
    int a, j, k, r;
    if (!(s > 0.0)) return FR_STEP_BAD_ARGUMENT;
    memset(q, 0, sizeof q);
    memset(qd, 0, sizeof qd);
    for (a = 0; a < 6; a++) {
        q[a] = qr[a];
        qd[a] = qdr[a];
        acc[a] = accr[a];
    }
    kinematics(m, q, qd, &kn);
    assemble(m, q, qd, &kn, C, gamma);
    mass_h(m, C, gamma, M, h0);
    for (j = 0; j < ne; j++) {
        q[6 + j] = s;
        inverse_dynamics(m, q, qd, acc, fp);
        q[6 + j] = -s;
        inverse_dynamics(m, q, qd, acc, fm);
        q[6 + j] = 0.0;
        for (a = 0; a < n; a++) Kfd[a * ne + j] = (fp[a] - fm[a]) / (2.0 * s);
    }
    /* dz/dq'_e: the origins' velocity-product accelerations through the tip rates, and the
     * theta_k' eta_j' entries */
    {
        const double w1 = qd[3], w2 = qd[4];
        const int nz = m->nz;
        double dbx[3][FR_MAX_N];
        memset(Dz, 0, sizeof(double) * (size_t)(nz * ne));
        for (j = 0; j < ne; j++) {
            dbx[0][j] = 0.0;
            dbx[1][j] = j < na ? -2.0 * w1 * m->phila[j] : 0.0;
            dbx[2][j] = j < na ? 0.0 : -2.0 * w2 * m->philb[j - na];
        }
        for (j = 0; j < ne; j++) {
            double ax = 0.0, ay = 0.0;
            for (k = 0; k < 3; k++) {
                ax += kn.c[k] * dbx[k][j];
                ay += kn.s[k] * dbx[k][j];
                dax[k][j] = ax;
                day[k][j] = ay;
            }
        }
        for (k = 0; k < 3; k++) {
            const double ck = kn.c[k + 1], sk = kn.s[k + 1];
            for (j = 0; j < ne; j++) {
                Dz[(1 + k) * ne + j] = ck * dax[k][j] + sk * day[k][j];
                Dz[(5 + k) * ne + j] = ck * day[k][j] - sk * dax[k][j];
            }
        }
        for (j = 0; j < ne; j++) Dz[(12 + j) * ne + j] = j < na ? w1 : w2;
        /* G = Gamma Dz (rows x ne), Gamma by rows */
        for (r = 0; r < rows; r++) {
            const fr_csr *g = &m->gmap;
            int p;
            for (j = 0; j < ne; j++) G[r * ne + j] = 0.0;
            for (p = g->start[r]; p < g->start[r + 1]; p++) {
                const double gv = g->val[p];
                const double *dzr = Dz + g->col[p] * ne;
                for (j = 0; j < ne; j++) G[r * ne + j] += gv * dzr[j];
            }
        }
        /* Ch = C^T G */
        for (a = 0; a < n * ne; a++) Ch[a] = 0.0;
        for (r = 0; r < rows; r++) {
            const double *cr = C + r * n, *gr = G + r * ne;
            for (a = 0; a < n; a++) {
                const double c = cr[a];
                if (c == 0.0) continue;
                for (j = 0; j < ne; j++) Ch[a * ne + j] += c * gr[j];
            }
        }
    }
    return 0;
}

/* ---- Smith's doubling for the Stein equation X = Ac^T X Ac + W (the vibration laws) ----
 *
 * The same iteration, stopping test and order of products as the numpy reference
 * flexrobot.controllers.docking.vibration.stein_smith (kernel="numpy"):
 *
 *     X_0 = W, A_0 = Ac;  X_{k+1} = X_k + A_k^T X_k A_k,  A_{k+1} = A_k A_k,
 *
 * stopping when ||A_k^T X_k A_k||_F <= tol ||X_{k+1}||_F (X sums 2^(k+1) terms of the series).
 * The products go through dgemm, the Fortran BLAS routine whose address the caller passes
 * (scipy.linalg.cython_blas.dgemm, the BLAS numpy and scipy themselves use): the matrices are
 * row-major, so C = op(A) op(B) is asked of the column-major BLAS as C^T = op(B)^T op(A)^T.
 * Returns the number of doublings (> 0), -1 when the sum overflowed or became non-finite
 * (rho(Ac) >= 1), -2 when it has not converged in maxit doublings, -3 for a bad argument.
 * work: 3 n^2 doubles. */
typedef void (*fr_dgemm_fn)(const char *transa, const char *transb, const int *m, const int *n, const int *k,
                            const double *alpha, const double *a, const int *lda, const double *b,
                            const int *ldb, const double *beta, double *c, const int *ldc);

static void fr_gemm(fr_dgemm_fn dgemm, char tx, char ty, int p, int q, int r, double alpha, const double *X,
                    int ldx, const double *Y, int ldy, double beta, double *C)
{
    /* row-major C (p x q) = alpha op(X) op(Y) + beta C, asked of the column-major BLAS as
     * C^T = op(Y)^T op(X)^T; ldx, ldy: the row lengths of X and Y as stored */
    dgemm(&ty, &tx, &q, &p, &r, &alpha, Y, &ldy, X, &ldx, &beta, C, &q);
}

FR_API int fr_stein_smith(int n, const double *Ac, const double *W, double tol, int maxit, double *X,
                          double *work, void *dgemm_address)
{
    fr_dgemm_fn dgemm = (fr_dgemm_fn)dgemm_address;
    const int nn = n * n;
    double *Ak = work, *T = work + nn, *dX = work + 2 * nn, *swap;
    double nx = 0.0, tol2 = tol * tol;
    int it, i;
    if (n <= 0 || maxit <= 0 || !dgemm || !(tol >= 0.0)) return -3;
    memcpy(X, W, sizeof(double) * (size_t)nn);
    memcpy(Ak, Ac, sizeof(double) * (size_t)nn);
    for (i = 0; i < nn; i++) nx += W[i] * W[i];
    nx = sqrt(nx);                                     /* an upper bound of ||X||_F */
    for (it = 0; it < maxit; it++) {
        double d2 = 0.0, nd;
        fr_gemm(dgemm, 'T', 'N', n, n, n, 1.0, Ak, n, X, n, 0.0, T);   /* (A_k^T X) A_k, numpy's order */
        fr_gemm(dgemm, 'N', 'N', n, n, n, 1.0, T, n, Ak, n, 0.0, dX);
        for (i = 0; i < nn; i++) {
            X[i] += dX[i];
            d2 += dX[i] * dX[i];
        }
        if (!isfinite(d2)) return -1;
        nd = sqrt(d2);
        /* ||X||_F <= nx + ||dX||_F: the exact test can pass only if this one does */
        if (nd <= tol * (nx + nd)) {
            double x2 = 0.0;
            for (i = 0; i < nn; i++) x2 += X[i] * X[i];
            if (!isfinite(x2)) return -1;
            if (d2 <= tol2 * x2) return it + 1;
            nx = sqrt(x2);
        } else {
            nx += nd;
        }
        fr_gemm(dgemm, 'N', 'N', n, n, n, 1.0, Ak, n, Ak, n, 0.0, T);
        swap = Ak;
        Ak = T;
        T = swap;
    }
    return -2;
}

typedef void (*fr_dgesv_fn)(const int *n, const int *nrhs, double *a, const int *lda, int *ipiv, double *b,
                            const int *ldb, int *info);

/* ---- Newton-Kleinman (Hewer) for the DARE (paper 2, Eq. 62) ----
 *
 * flexrobot.controllers.docking.vibration.dare_newton (the numpy reference), step for step:
 *
 *     K = (R + B^T P B)^-1 B^T P A      (riccati_gain, by nk_gain)
 *     A_c = A - B K,  W = Q + (K^T R) K,
 *     P_new = Stein(A_c, W) (fr_stein_smith, tol 1e-14, 40 doublings), symmetrized,
 *     step = ||P_new - P||_F / max(||P_new||_F, 1e-300),
 *
 * from P = P0, until step <= tol or maxit steps. Row-major A (n x n), B (n x m), Q (n x n),
 * R (m x m). Returns the number of steps (> 0) with P converged; 0 after maxit steps without
 * reaching tol (P holds the last iterate: the caller tests its residual); -1 when a Stein sum
 * diverged (the guess or an iterate does not stabilize); -2 when R + B^T P B was found
 * singular; -3 for a bad argument. work: 6 n^2 + 3 n m + m^2 doubles. */

/* A X = B for a small dense A: LU with partial pivoting (LAPACK's dgetf2, the pivot the first
 * entry of largest magnitude, as idamax), the right-hand sides eliminated alongside, then back
 * substitution. Row-major A (n x n, overwritten by its factors) and B (n x nrhs, overwritten by
 * X). Returns 0, or k + 1 when the k-th pivot is exactly zero (dgesv's info). The laws' solves
 * are 6 x 6 to 30 x 30 with up to 30 right-hand sides, where OpenBLAS's dgesv costs several
 * times the arithmetic (21 us for 30 x 30 with 30 right-hand sides, about 6 us here). */
static int small_solve(int n, int nrhs, double *A, double *B)
{
    int i, j, k, r, p;
    for (k = 0; k < n; k++) {
        double best = fabs(A[k * n + k]), piv;
        p = k;
        for (i = k + 1; i < n; i++)
            if (fabs(A[i * n + k]) > best) {
                best = fabs(A[i * n + k]);
                p = i;
            }
        if (p != k) {
            for (j = 0; j < n; j++) {
                const double t = A[k * n + j];
                A[k * n + j] = A[p * n + j];
                A[p * n + j] = t;
            }
            for (r = 0; r < nrhs; r++) {
                const double t = B[k * nrhs + r];
                B[k * nrhs + r] = B[p * nrhs + r];
                B[p * nrhs + r] = t;
            }
        }
        piv = A[k * n + k];
        if (piv == 0.0) return k + 1;
        for (i = k + 1; i < n; i++) {
            const double l = A[i * n + k] / piv;
            double *ai = A + i * n, *bi = B + i * nrhs;
            const double *ak = A + k * n, *bk = B + k * nrhs;
            ai[k] = l;
            for (j = k + 1; j < n; j++) ai[j] -= l * ak[j];
            for (r = 0; r < nrhs; r++) bi[r] -= l * bk[r];
        }
    }
    for (i = n - 1; i >= 0; i--) {
        double *bi = B + i * nrhs;
        const double d = A[i * n + i];
        for (j = i + 1; j < n; j++) {
            const double a = A[i * n + j];
            const double *bj = B + j * nrhs;
            for (r = 0; r < nrhs; r++) bi[r] -= a * bj[r];
        }
        for (r = 0; r < nrhs; r++) bi[r] /= d;
    }
    return 0;
}

/* K = (R + B^T P B)^-1 B^T P A (row-major m x n), as flexrobot.numerics.lqr.riccati_gain
 * computes it: the products by dgemm in numpy's order, the solve by small_solve (numpy: LAPACK's
 * dgesv; the two agree to round-off). work: n m + m^2 doubles. Returns 0, or -2 when
 * R + B^T P B is singular. */
static int nk_gain(fr_dgemm_fn dgemm, int n, int m, const double *A, const double *B,
                   const double *P, const double *R, double *K, double *work)
{
    const int nm = n * m;
    double *BtP = work, *G = BtP + nm;
    fr_gemm(dgemm, 'T', 'N', m, n, n, 1.0, B, m, P, n, 0.0, BtP);              /* B^T P */
    memcpy(G, R, sizeof(double) * (size_t)(m * m));
    fr_gemm(dgemm, 'N', 'N', m, m, n, 1.0, BtP, n, B, m, 1.0, G);              /* R + B^T P B */
    fr_gemm(dgemm, 'N', 'N', m, n, n, 1.0, BtP, n, A, n, 0.0, K);              /* B^T P A */
    return small_solve(m, n, G, K) ? -2 : 0;
}

/* The discrete LQR gain of a Riccati solution P (riccati_gain), for the laws' final gain.
 * Row-major A (n x n), B (n x m), P (n x n), R (m x m); K (m x n). work: n m + m^2
 * doubles. Returns 0, -2 when R + B^T P B is singular, -3 for a bad argument. */
FR_API int fr_riccati_gain(int n, int m, const double *A, const double *B, const double *P, const double *R,
                           double *K, double *work, void *dgemm_address)
{
    if (n <= 0 || m <= 0 || m > 64 || !dgemm_address) return -3;
    return nk_gain((fr_dgemm_fn)dgemm_address, n, m, A, B, P, R, K, work);
}

FR_API int fr_newton_kleinman(int n, int m, const double *A, const double *B, const double *Q, const double *R,
                              const double *P0, double tol, int maxit, double *P, double *work,
                              void *dgemm_address)
{
    fr_dgemm_fn dgemm = (fr_dgemm_fn)dgemm_address;
    const int nn = n * n, nm = n * m;
    double *Kg = work, *T1 = Kg + nm, *Ac = T1 + nm, *W = Ac + nn, *Pn = W + nn, *sw = Pn + nn,
           *gw = sw + 3 * nn;                         /* sw: 3 n^2 for the doubling; gw: the gain's */
    int it, i, j;
    if (n <= 0 || m <= 0 || m > 64 || maxit <= 0 || !dgemm || !(tol >= 0.0)) return -3;
    memcpy(P, P0, sizeof(double) * (size_t)nn);
    for (it = 1; it <= maxit; it++) {
        double d2 = 0.0, p2 = 0.0;
        int r;
        if (nk_gain(dgemm, n, m, A, B, P, R, Kg, gw)) return -2;
        memcpy(Ac, A, sizeof(double) * (size_t)nn);
        fr_gemm(dgemm, 'N', 'N', n, n, m, -1.0, B, m, Kg, n, 1.0, Ac);         /* A - B K */
        fr_gemm(dgemm, 'T', 'N', n, m, m, 1.0, Kg, n, R, m, 0.0, T1);          /* K^T R */
        memcpy(W, Q, sizeof(double) * (size_t)nn);
        fr_gemm(dgemm, 'N', 'N', n, n, m, 1.0, T1, m, Kg, n, 1.0, W);          /* Q + K^T R K */
        r = fr_stein_smith(n, Ac, W, 1e-14, 40, Pn, sw, dgemm_address);
        if (r < 0) return -1;
        for (i = 0; i < n; i++)
            for (j = 0; j < n; j++) {
                const double x = 0.5 * (Pn[i * n + j] + Pn[j * n + i]);
                d2 += (x - P[i * n + j]) * (x - P[i * n + j]);
                p2 += x * x;
                Ac[i * n + j] = x;                                              /* Ac: free now */
            }
        memcpy(P, Ac, sizeof(double) * (size_t)nn);
        if (!isfinite(d2) || !isfinite(p2)) return -1;
        if (sqrt(d2) / fmax(sqrt(p2), 1e-300) <= tol) return it;
    }
    return 0;
}

/* ---- The "local" warm start of the vibration laws' Riccati solve ----
 *
 * flexrobot.controllers.docking.vibration.VibrationController._local (the numpy reference),
 * step for step: among the m stored samples (design accelerations hu, m x nu row-major; times
 * ht; Riccati solutions hP, m x nn), the k whose design acceleration is nearest to u (the first
 * k of a stable sort of the squared distances); A (nu + 1 x k) = [(hu_j - u)/us; (ht_j - t)/ts];
 * D = A[:, 1:] - A[:, :1]; G = D^T D with a ridge 1e-12 trace(G) + 1e-300 on its diagonal;
 * z = G^-1 (-D^T A[:, 0]) by LAPACK dgesv (the address passed in:
 * scipy.linalg.cython_lapack's, the LU numpy.linalg.solve also uses); w = [1 - sum z, z].
 * Returns 0 with P = sum_j w_j hP_j; 1 when the weights are not finite or extrapolate
 * (sum |w_j| > wmax), or dgesv finds G singular (the caller then has no local guess); -3 for
 * a bad argument. */
#define FR_LOCAL_MAX_K 16
#define FR_LOCAL_MAX_NU 16

FR_API int fr_local_guess(int m, int nu, int k, const double *hu, const double *ht, const double *hP, int nn,
                          const double *u, double t, double us, double ts, double wmax, double *P,
                          void *dgesv_address)
{
    fr_dgesv_fn dgesv = (fr_dgesv_fn)dgesv_address;
    double d2[64], A[FR_LOCAL_MAX_NU + 1][FR_LOCAL_MAX_K], D[FR_LOCAL_MAX_NU + 1][FR_LOCAL_MAX_K];
    double G[FR_LOCAL_MAX_K * FR_LOCAL_MAX_K], z[FR_LOCAL_MAX_K], w[FR_LOCAL_MAX_K], tr = 0.0, sw = 0.0;
    int sel[FR_LOCAL_MAX_K], used[64], ipiv[FR_LOCAL_MAX_K];
    int i, j, r, c, nz = k - 1, one = 1, info = 0;
    const int rows = nu + 1;
    if (m < k || m > 64 || k < 2 || k > FR_LOCAL_MAX_K || nu < 1 || nu > FR_LOCAL_MAX_NU || nn < 1 || !dgesv)
        return -3;
    for (i = 0; i < m; i++) {
        double s = 0.0;
        for (r = 0; r < nu; r++) {
            const double d = hu[i * nu + r] - u[r];
            s += d * d;
        }
        d2[i] = s;
        used[i] = 0;
    }
    for (j = 0; j < k; j++) {              /* the first k of a stable sort: ties go to the lower slot */
        int best = -1;
        for (i = 0; i < m; i++)
            if (!used[i] && (best < 0 || d2[i] < d2[best])) best = i;
        used[best] = 1;
        sel[j] = best;
    }
    for (j = 0; j < k; j++) {
        for (r = 0; r < nu; r++) A[r][j] = (hu[sel[j] * nu + r] - u[r]) / us;
        A[nu][j] = (ht[sel[j]] - t) / ts;
    }
    for (r = 0; r < rows; r++)
        for (j = 0; j < nz; j++) D[r][j] = A[r][j + 1] - A[r][0];
    for (i = 0; i < nz; i++) {             /* G = D^T D, symmetric; stored column-major for dgesv */
        for (c = 0; c < nz; c++) {
            double s = 0.0;
            for (r = 0; r < rows; r++) s += D[r][i] * D[r][c];
            G[c * nz + i] = s;
        }
        tr += G[i * nz + i];
    }
    for (i = 0; i < nz; i++) G[i * nz + i] += 1e-12 * tr + 1e-300;
    for (i = 0; i < nz; i++) {
        double s = 0.0;
        for (r = 0; r < rows; r++) s += D[r][i] * A[r][0];
        z[i] = -s;
    }
    dgesv(&nz, &one, G, &nz, ipiv, z, &nz, &info);
    if (info != 0) return 1;
    {
        double sz = 0.0;
        for (i = 0; i < nz; i++) sz += z[i];
        w[0] = 1.0 - sz;
    }
    for (i = 0; i < nz; i++) w[i + 1] = z[i];
    for (j = 0; j < k; j++) {
        if (!isfinite(w[j])) return 1;
        sw += fabs(w[j]);
    }
    if (sw > wmax) return 1;
    for (i = 0; i < nn; i++) {
        double s = 0.0;
        for (j = 0; j < k; j++) s += w[j] * hP[(size_t)sel[j] * (size_t)nn + (size_t)i];
        P[i] = s;
    }
    return 0;
}

/* ---- The vibration laws' design model and its ZOH generator (paper 2, Eqs. 56-59, 66-69) ----
 *
 * flexrobot.controllers.docking.vibration.lqr_model followed by zoh_generator (the numpy
 * reference), step for step, from the partition of fr_planar_partition:
 *   M (n x n), Kfd (n x ne: the central differences K_M^e + K_C^e, rows r then e), Ke (ne x ne:
 *   K^e + its rows of Kfd), Ch (n x ne: dh/dq'_e), all row-major, n = 6 + ne;
 *   which 0 (Eq. 56): (M_e, C_e, K_e);
 *         1 (Eq. 69): (M_e*, C_e, K_e), M_e* = M_e - M_re^T M_r^-1 M_re, symmetrized;
 *         2 (Eq. 68): (M_e*, C_e*, K_e*), C_e* = C_e - M_re^T M_r^-1 C_re, K_e* likewise,
 *   M_r^-1 [M_re | C_re | K_re] by one small_solve (numpy.linalg.solve: LAPACK's dgesv), the
 *   products M_re^T X by dgemm, and M*^-1 by small_solve against the identity (numpy.linalg.inv);
 * then Z (3 ne x 3 ne, row-major) = T [[0, I, 0], [-M*^-1 K*, -M*^-1 C*, M*^-1], [0, 0, 0]],
 * whose exponential holds A_hat and B_hat (Eq. 58, corrected). Returns 0; 1 when small_solve finds
 * M_r or M* singular; -3 for a bad argument. */
#define FR_DESIGN_MAX_E (FR_MAX_N - 6)

/* The core of fr_zoh_generator on the partition's blocks, each row-major with its own row
 * length (ld): M_r (nr x nr), M_re (nr x ne), M_e, K_e (ne x ne); C_e (ne x ne), C_re, K_re
 * (nr x ne) may be NULL (zero). */
static int zoh_generator_blocks(int nr, int ne, int which, const double *Mr, int ldmr, const double *Mre, int ldmre,
                                const double *Me, int ldme, const double *Ce, int ldce, const double *Cre,
                                int ldcre, const double *Ke, int ldke, const double *Kre, int ldkre, double T,
                                double *Z, fr_dgemm_fn dgemm)
{
    const int w = 3 * ne, nz = 3 * ne;
    double Mrc[FR_MAX_N * FR_MAX_N], X[FR_MAX_N * 3 * FR_DESIGN_MAX_E];
    double Ms[FR_DESIGN_MAX_E * FR_DESIGN_MAX_E], Cs[FR_DESIGN_MAX_E * FR_DESIGN_MAX_E],
           Ks[FR_DESIGN_MAX_E * FR_DESIGN_MAX_E], Mc[FR_DESIGN_MAX_E * FR_DESIGN_MAX_E],
           MiK[FR_DESIGN_MAX_E * FR_DESIGN_MAX_E], MiC[FR_DESIGN_MAX_E * FR_DESIGN_MAX_E],
           Mt[FR_DESIGN_MAX_E * FR_DESIGN_MAX_E];
    int i, j;
    if (ne < 1 || ne > FR_DESIGN_MAX_E || nr < 1 || nr > FR_MAX_N || which < 0 || which > 2 || !dgemm ||
        !(T > 0.0))
        return -3;
    for (i = 0; i < ne; i++)
        for (j = 0; j < ne; j++) {
            Ms[i * ne + j] = Me[i * ldme + j];
            Cs[i * ne + j] = Ce ? Ce[i * ldce + j] : 0.0;
            Ks[i * ne + j] = Ke[i * ldke + j];
        }
    if (which > 0) {
        for (i = 0; i < nr; i++) {
            for (j = 0; j < nr; j++) Mrc[i * nr + j] = Mr[i * ldmr + j];       /* M_r */
            for (j = 0; j < ne; j++) {                                          /* [M_re | C_re | K_re] */
                X[i * w + j] = Mre[i * ldmre + j];
                X[i * w + ne + j] = Cre ? Cre[i * ldcre + j] : 0.0;
                X[i * w + 2 * ne + j] = Kre ? Kre[i * ldkre + j] : 0.0;
            }
        }
        if (small_solve(nr, w, Mrc, X)) return 1;                               /* X = M_r^-1 [...] (nr x 3 ne) */
        fr_gemm(dgemm, 'T', 'N', ne, ne, nr, 1.0, Mre, ldmre, X, w, 0.0, Mt);   /* M_e* = M_e - M_re^T X_1 */
        for (i = 0; i < ne * ne; i++) Ms[i] -= Mt[i];
        for (i = 0; i < ne; i++)                                                /* 0.5 (M + M^T) */
            for (j = 0; j < ne; j++) Mt[i * ne + j] = 0.5 * (Ms[i * ne + j] + Ms[j * ne + i]);
        memcpy(Ms, Mt, sizeof(double) * (size_t)(ne * ne));
        if (which == 2) {
            fr_gemm(dgemm, 'T', 'N', ne, ne, nr, 1.0, Mre, ldmre, X + ne, w, 0.0, Mt);
            for (i = 0; i < ne * ne; i++) Cs[i] -= Mt[i];
            fr_gemm(dgemm, 'T', 'N', ne, ne, nr, 1.0, Mre, ldmre, X + 2 * ne, w, 0.0, Mt);
            for (i = 0; i < ne * ne; i++) Ks[i] -= Mt[i];
        }
    }
    /* M*^-1: solved against the identity, as numpy.linalg.inv */
    memcpy(Mc, Ms, sizeof(double) * (size_t)(ne * ne));
    for (i = 0; i < ne; i++)
        for (j = 0; j < ne; j++) Mt[i * ne + j] = i == j ? 1.0 : 0.0;
    if (small_solve(ne, ne, Mc, Mt)) return 1;
    fr_gemm(dgemm, 'N', 'N', ne, ne, ne, -1.0, Mt, ne, Ks, ne, 0.0, MiK);      /* -M^-1 K */
    fr_gemm(dgemm, 'N', 'N', ne, ne, ne, -1.0, Mt, ne, Cs, ne, 0.0, MiC);      /* -M^-1 C */
    memset(Z, 0, sizeof(double) * (size_t)(nz * nz));
    for (i = 0; i < ne; i++) {
        Z[i * nz + ne + i] = T;                                                 /* T I */
        for (j = 0; j < ne; j++) {
            Z[(ne + i) * nz + j] = MiK[i * ne + j] * T;
            Z[(ne + i) * nz + ne + j] = MiC[i * ne + j] * T;
            Z[(ne + i) * nz + 2 * ne + j] = Mt[i * ne + j] * T;
        }
    }
    return 0;
}

FR_API int fr_zoh_generator(int n, int which, const double *M, const double *Kfd, const double *Ke,
                            const double *Ch, double T, double *Z, void *dgemm_address)
{
    const int ne = n - 6;
    if (ne < 1) return -3;
    return zoh_generator_blocks(6, ne, which, M, n, M + 6, n, M + 6 * n + 6, n, Ch + 6 * ne, ne, Ch, ne, Ke, ne,
                                Kfd, ne, T, Z, (fr_dgemm_fn)dgemm_address);
}

/* fr_zoh_generator for a partition given as blocks (any number nr of rigid coordinates: the
 * 3-D out-of-plane law's), each contiguous row-major: M_r (nr x nr), M_re (nr x ne), M_e, K_e
 * (ne x ne); C_e (ne x ne), C_re and K_re (nr x ne) may be NULL (zero). */
FR_API int fr_zoh_generator_blocks(int nr, int ne, int which, const double *Mr, const double *Mre, const double *Me,
                                   const double *Ce, const double *Cre, const double *Ke, const double *Kre,
                                   double T, double *Z, void *dgemm_address)
{
    return zoh_generator_blocks(nr, ne, which, Mr, nr, Mre, ne, Me, ne, Ce, ne, Cre, ne, Ke, ne, Kre, ne, T, Z,
                                (fr_dgemm_fn)dgemm_address);
}

/* ---- The matrix exponential (the laws' zero-order hold) ----
 *
 * Scaling and squaring with a diagonal Pade approximant of degree 3, 5, 7, 9 or 13 chosen by
 * the 1-norm (N. J. Higham, "The scaling and squaring method for the matrix exponential
 * revisited", SIAM J. Matrix Anal. Appl. 26 (2005) 1179-1193, Algorithm 2.3, with its theta_m
 * and Pade coefficients): E = r_m(A / 2^s)^(2^s), r_m = (V - U)^-1 (V + U). Row-major A (n x n);
 * the products by dgemm, the solve by small_solve. work:
 * 8 n^2 doubles. Returns s (>= 0), 1000 + info when V - U is singular, -3 for a bad
 * argument. The numpy reference is scipy.linalg.expm (Al-Mohy and Higham's 2009 refinement
 * of the same method: it may choose a smaller s; the two agree to round-off). */
static const double fr_pade3[] = {120.0, 60.0, 12.0, 1.0};
static const double fr_pade5[] = {30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0};
static const double fr_pade7[] = {17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0};
static const double fr_pade9[] = {17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0,
                                  2162160.0, 110880.0, 3960.0, 90.0, 1.0};
static const double fr_pade13[] = {64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
                                   1187353796428800.0, 129060195264000.0, 10559470521600.0,
                                   670442572800.0, 33522128640.0, 1323241920.0, 40840800.0, 960960.0,
                                   16380.0, 182.0, 1.0};

static double norm1(int n, const double *A)
{
    double best = 0.0;
    int i, j;
    for (j = 0; j < n; j++) {
        double s = 0.0;
        for (i = 0; i < n; i++) s += fabs(A[i * n + j]);
        if (s > best || s != s) best = s;
    }
    return best;
}

FR_API int fr_expm(int n, const double *A, double *E, double *work, void *dgemm_address)
{
    fr_dgemm_fn dgemm = (fr_dgemm_fn)dgemm_address;
    const int nn = n * n;
    double *As = work, *A2 = As + nn, *A4 = A2 + nn, *A6 = A4 + nn, *A8 = A6 + nn, *U = A8 + nn, *V = U + nn,
           *T = V + nn;
    const double *b;
    double eta, scale = 1.0;
    int i, k, m, s = 0, info = 0;
    if (n < 1 || n > 3 * FR_MAX_N || !dgemm) return -3;
    eta = norm1(n, A);
    if (!isfinite(eta)) return -3;
    if (eta <= 1.495585217958292e-2) m = 3;
    else if (eta <= 2.539398330063230e-1) m = 5;
    else if (eta <= 9.504178996162932e-1) m = 7;
    else if (eta <= 2.097847961257068e0) m = 9;
    else {
        m = 13;
        s = (int)ceil(log2(eta / 5.371920351148152e0));
        if (s < 0) s = 0;
        scale = ldexp(1.0, -s);                                  /* exact: a power of two */
    }
    b = m == 3 ? fr_pade3 : m == 5 ? fr_pade5 : m == 7 ? fr_pade7 : m == 9 ? fr_pade9 : fr_pade13;
    for (i = 0; i < nn; i++) As[i] = A[i] * scale;
    fr_gemm(dgemm, 'N', 'N', n, n, n, 1.0, As, n, As, n, 0.0, A2);
    if (m >= 5) fr_gemm(dgemm, 'N', 'N', n, n, n, 1.0, A2, n, A2, n, 0.0, A4);
    if (m >= 7) fr_gemm(dgemm, 'N', 'N', n, n, n, 1.0, A4, n, A2, n, 0.0, A6);
    if (m == 9) fr_gemm(dgemm, 'N', 'N', n, n, n, 1.0, A6, n, A2, n, 0.0, A8);
    if (m == 13) {
        /* U = A [A6 (b13 A6 + b11 A4 + b9 A2) + b7 A6 + b5 A4 + b3 A2 + b1 I],
         * V = A6 (b12 A6 + b10 A4 + b8 A2) + b6 A6 + b4 A4 + b2 A2 + b0 I */
        for (i = 0; i < nn; i++) T[i] = b[13] * A6[i] + b[11] * A4[i] + b[9] * A2[i];
        fr_gemm(dgemm, 'N', 'N', n, n, n, 1.0, A6, n, T, n, 0.0, V);            /* V: scratch */
        for (i = 0; i < nn; i++) V[i] += b[7] * A6[i] + b[5] * A4[i] + b[3] * A2[i];
        for (i = 0; i < n; i++) V[i * n + i] += b[1];
        fr_gemm(dgemm, 'N', 'N', n, n, n, 1.0, As, n, V, n, 0.0, U);
        for (i = 0; i < nn; i++) T[i] = b[12] * A6[i] + b[10] * A4[i] + b[8] * A2[i];
        fr_gemm(dgemm, 'N', 'N', n, n, n, 1.0, A6, n, T, n, 0.0, V);
        for (i = 0; i < nn; i++) V[i] += b[6] * A6[i] + b[4] * A4[i] + b[2] * A2[i];
        for (i = 0; i < n; i++) V[i * n + i] += b[0];
    } else {
        /* U = A (sum of the odd terms b_{2k+1} A^{2k}), V = sum of the even terms b_{2k} A^{2k} */
        const double *P[5];
        P[0] = NULL; P[1] = A2; P[2] = A4; P[3] = A6; P[4] = A8;
        for (i = 0; i < nn; i++) {
            double u = 0.0, v = 0.0;
            for (k = 1; 2 * k <= m; k++) {
                u += b[2 * k + 1] * P[k][i];
                v += b[2 * k] * P[k][i];
            }
            T[i] = u;
            V[i] = v;
        }
        for (i = 0; i < n; i++) {
            T[i * n + i] += b[1];
            V[i * n + i] += b[0];
        }
        fr_gemm(dgemm, 'N', 'N', n, n, n, 1.0, As, n, T, n, 0.0, U);
    }
    /* (V - U) R = V + U, in T and E */
    for (i = 0; i < nn; i++) {
        T[i] = V[i] - U[i];
        E[i] = V[i] + U[i];
    }
    info = small_solve(n, n, T, E);
    if (info != 0) return 1000 + info;
    for (k = 0; k < s; k++) {
        fr_gemm(dgemm, 'N', 'N', n, n, n, 1.0, E, n, E, n, 0.0, T);
        memcpy(E, T, sizeof(double) * (size_t)nn);
    }
    return s;
}

/* A_hat, B_hat from a ZOH generator Z = T [[0, I, 0], [-M^-1 K, -M^-1 C, M^-1], [0, 0, 0]]
 * (3 ne x 3 ne, row-major; fr_zoh_generator's, or zoh_generator's): its blocks scaled by powers
 * of two, D^-1 Z D with D = diag(I, a I, g I) (exact), a making the coupling blocks T I and
 * -T M^-1 K alike in norm (Z's 1-norm is about omega_max^2 T otherwise: 1e4 at paper 2's robot,
 * 12 squarings; about 4 scaled, none), g bringing the input block T M^-1 to the same size;
 * then fr_expm, and A_hat = E_11, B_hat = E_12, unscaled: row-major (2 ne x 2 ne), (2 ne x ne).
 * Z is overwritten. work: 9 (3 ne)^2 doubles. Returns the squarings (>= 0), -2 when the Pade
 * denominator is singular, -3 for a bad argument. */
FR_API int fr_zoh_from_generator(int ne, double *Z, double *Ad, double *Bd, double *work, void *dgemm_address)
{
    const int nz = 3 * ne, n2 = 2 * ne;
    double *E = work, *w8 = E + nz * nz;
    double d[3 * FR_MAX_N], n01 = 0.0, n10 = 0.0, n12 = 0.0, a = 1.0, g = 1.0;
    int i, j, r;
    if (ne < 1 || ne > FR_MAX_N) return -3;
    for (j = 0; j < ne; j++) {                               /* the blocks' 1-norms */
        double s01 = 0.0, s10 = 0.0, s12 = 0.0;
        for (i = 0; i < ne; i++) {
            s01 += fabs(Z[i * nz + ne + j]);
            s10 += fabs(Z[(ne + i) * nz + j]);
            s12 += fabs(Z[(ne + i) * nz + n2 + j]);
        }
        if (s01 > n01) n01 = s01;
        if (s10 > n10) n10 = s10;
        if (s12 > n12) n12 = s12;
    }
    if (n01 > 0.0 && n10 > 0.0 && isfinite(n01) && isfinite(n10)) {
        const double rr = sqrt(n10 * n01);                   /* the coupling blocks' size, scaled */
        a = exp2(rint(log2(sqrt(n10 / n01))));
        if (n12 > 0.0 && isfinite(n12)) g = exp2(rint(log2(a * rr / n12)));
    }
    for (i = 0; i < ne; i++) {
        d[i] = 1.0;
        d[ne + i] = a;
        d[n2 + i] = g;
    }
    for (i = 0; i < nz; i++)                                 /* (D^-1 Z D)_ij = Z_ij d_j / d_i */
        for (j = 0; j < nz; j++) Z[i * nz + j] = Z[i * nz + j] * d[j] / d[i];
    r = fr_expm(nz, Z, E, w8, dgemm_address);
    if (r < 0) return -3;
    if (r >= 1000) return -2;
    for (i = 0; i < n2; i++) {                               /* e^Z = D e^(D^-1 Z D) D^-1 */
        for (j = 0; j < n2; j++) Ad[i * n2 + j] = E[i * nz + j] * d[i] / d[j];
        for (j = 0; j < ne; j++) Bd[i * ne + j] = E[i * nz + n2 + j] * d[i] / d[n2 + j];
    }
    return r;
}

/* The zero-order hold of the design model (lqr_model + discretize_zoh, Eqs. 56-59), in one
 * call: fr_zoh_generator, then fr_zoh_from_generator. work: 10 (3 ne)^2 doubles. Returns the
 * squarings (>= 0), -1 when M_r or M* is singular, -2 when the Pade denominator is, -3 for a
 * bad argument. */
FR_API int fr_design_zoh(int n, int which, const double *M, const double *Kfd, const double *Ke, const double *Ch,
                         double T, double *Ad, double *Bd, double *work, void *dgemm_address)
{
    const int ne = n - 6, nz = 3 * ne;
    double *Z = work;
    int r = fr_zoh_generator(n, which, M, Kfd, Ke, Ch, T, Z, dgemm_address);
    if (r != 0) return r == 1 ? -1 : -3;
    return fr_zoh_from_generator(ne, Z, Ad, Bd, work + nz * nz, dgemm_address);
}
