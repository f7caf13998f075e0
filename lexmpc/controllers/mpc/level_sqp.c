/* The SQP of one MPC level in C: the codegen mode's compiled level solve (native_sqp.py).
 *
 * Linked to DAQP, it calls the horizon's CasADi-generated model functions (rollout, jacobians, etas,
 * etas_N, eta_values_N, terminal: compiled_horizon.py) through the pointers it is given from their
 * library, and runs the loop of sqp.py's solve_sqp on the condensed level QP of condensed_qp.py, with no
 * Python between iterations:
 *
 *   linearize   A_k, B_k, c_k = Phi_k - A_k xbar_k - B_k ubar_k (c_0 += A_0 x_0); E_k, e_k of the cost
 *               tasks weighted by sqrt(lambda_i h); the terminal rows grad V_l x_N <= Vbar_l - V_l +
 *               grad V_l xbar_N and the curvature rows R = sqrt(mu_l) L_l^T E_l            (level_nlp.py)
 *   condense    x_{k+1} = P_k [1; u], P_k = A_k P_{k-1} + [c_k .. B_k ..], and the quadratic
 *               sum_k |E_k x_{k+1} - e_k|^2 + |R x_N - r|^2 = u^T W u + 2 w^T u + const by the
 *               backward recursion Lambda_k = K_k + A_{k+1}^T Lambda_{k+1}, [w W]_k = B_k^T Lambda_k
 *   QP          min 1/2 z^T H z + q^T z, H = 2 (W + phi h I) (+ 2 diag(nu) on the slacks), over
 *               z = (u, delta): the terminal rows, G_h u_0 <= h_h, G_s u_0 - delta <= h_s,
 *               u_min <= u_k <= u_max, with input rates their cost and bounds; solved by DAQP
 *   globalize   the l1 merit cost + slack + rho sum_l max(0, V_l(x_N) - Vbar_l), rho = 2 max(1, mu):
 *               the full step, then 1/2, 1/4, ... in order, the first that lowers the merit
 *
 * Every array is row-major: U (N, nu), X (N+1, nx), the references (N+1, m_all). CasADi returns
 * column-major matrices, so its A (nx, N nx) is read as A_k^T, row by row (the macros below).
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "api.h"

/* the loops below are element-wise updates (no reductions reordered): vectorizing them at -O3 keeps
   IEEE rounding, and -ffp-contract=off (compiled.py) keeps multiply and add apart */
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC optimize("O3")
#endif

typedef long long int cint;     /* casadi_int of the generated code */

typedef int (*casadi_fn)(const double**, double**, cint*, double*, int);
typedef int (*casadi_work)(cint*, cint*, cint*, cint*);
typedef int (*casadi_checkout)(void);
typedef void (*casadi_release)(int);

/* one generated function with its work arrays */
typedef struct {
    casadi_fn eval;
    casadi_release release;
    const double** arg;
    double** res;
    cint* iw;
    double* w;
    int mem;
} Call;

/* the level's fixed data (lexmpc_sqp_new) */
typedef struct {
    int N, nx, nu, ne, m_all, n_eta, nt, nh, ns, max_iter, max_backtracks;
    double phi_h, tol, primal_tol, h;
} Dims;

/* statuses, as sqp.py's Status */
enum { ST_CONVERGED = 0, ST_MAX_ITER = 1, ST_STALLED = 2, ST_PARTIAL = 3, ST_DEADLINE = 4, ST_FAILED = 5 };
/* why a QP failed, besides DAQP's own exit flag */
enum { WHY_NONE = 0, WHY_DAQP = 1, WHY_BAD_DATA = 2, WHY_NON_FINITE = 3, WHY_MODEL = 4 };

typedef struct {
    Dims d;
    int n, nr, cols;                 /* QP variables, general rows, columns of P ([1 u]) */
    int *cost_rows, *t_start, *t_dim, *t_order;
    double *sqrt_w, *cw, *t_P, *t_L, *u_min, *u_max, *slack_w, *rate_w, *rate_step;
    int has_rates;                   /* the rate cost (lexmpc/controllers/rates.py) is in the level's cost */
    int *bounded, n_bounded, n_rate_rows;   /* rate bounds |u_{k+1,i} - u_{k,i}| <= r_i h on the inputs bounded */
    Call f_rollout, f_jac, f_etas, f_etas_N, f_values, f_terminal;
    /* work */
    double *Phi, *A, *B, *c, *eta, *E, *Ec, *e, *etaN, *EN, *R, *r, *Gt, *ht;
    double *P, *Lam, *Lam2, *K, *QEe, *wW, *H, *q, *C, *bu, *bl, *z, *lam, *dU, *Ut, *Xt, *vals, *V, *muq;
    double *U0, *X0;                 /* the warm start, kept for the restoration */
    int *sense;
} Level;

#define A_(k, i, j) (L->A[((size_t)(k) * nx + (j)) * nx + (i)])        /* A_k[i][j] */
#define B_(k, i, j) (L->B[((size_t)(k) * nu + (j)) * nx + (i)])        /* B_k[i][j] */
#define E_(k, r, j) (L->E[((size_t)(k) * nx + (j)) * ne + (r)])        /* d eta_r / d x_j at stage k */
#define P_(k, i, c) (L->P[((size_t)(k) * nx + (i)) * cols + (c)])      /* P_k[i][c] */

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* a generated function from its four entry points: f, f_work, f_checkout, f_release */
static int make_call(Call* c, void* const* entry) {
    casadi_fn eval = (casadi_fn)entry[0];
    casadi_work work = (casadi_work)entry[1];
    casadi_checkout checkout = (casadi_checkout)entry[2];
    casadi_release release = (casadi_release)entry[3];
    cint n_arg, n_res, n_iw, n_w;
    if (!(eval && work && checkout && release)) return 1;
    if (work(&n_arg, &n_res, &n_iw, &n_w)) return 1;
    c->eval = eval;
    c->release = release;
    /* call3 sets three arguments and three results whatever the function takes */
    c->arg = calloc((size_t)(n_arg > 3 ? n_arg : 3) + 1, sizeof(double*));
    c->res = calloc((size_t)(n_res > 3 ? n_res : 3) + 1, sizeof(double*));
    c->iw = calloc((size_t)n_iw + 1, sizeof(cint));
    c->w = calloc((size_t)n_w + 1, sizeof(double));
    c->mem = checkout();
    return !(c->arg && c->res && c->iw && c->w) || c->mem < 0;
}

static void free_call(Call* c) {
    if (c->release && c->arg) c->release(c->mem);
    free((void*)c->arg);
    free(c->res);
    free(c->iw);
    free(c->w);
}

static int call3(Call* c, const double* a0, const double* a1, const double* a2, double* r0, double* r1, double* r2) {
    c->arg[0] = a0; c->arg[1] = a1; c->arg[2] = a2;
    c->res[0] = r0; c->res[1] = r1; c->res[2] = r2;
    return c->eval(c->arg, c->res, c->iw, c->w, c->mem);
}

static double* dalloc(size_t n) { return calloc(n ? n : 1, sizeof(double)); }

static int* ialloc(size_t n) { return calloc(n ? n : 1, sizeof(int)); }

void lexmpc_sqp_free(void* handle);

/* A level: its sizes (ints: N nx nu ne m_all n_eta nt nh ns max_iter max_backtracks has_rates; doubles:
 * phi_h tol primal_tol h), the cost rows among the stacked etas with sqrt(lambda h) and lambda h, the
 * terminal tasks' rows (start, dim, place among the compiled V), P_eps and L_eps (row-major,
 * concatenated), the input bounds (nu each), the slack weights (ns), the rate weights W and the rate
 * steps r h (nu each, read with has_rates; an infinite step: no rate bound), and the entry points of the model functions (f, f_work, f_checkout, f_release for
 * rollout, jacobians, etas, etas_N, eta_values_N, terminal in turn). NULL when memory runs out or an
 * entry point is missing. */
void* lexmpc_sqp_new(const int* sizes, const double* scalars, const int* cost_rows, const double* sqrt_w,
                     const double* cw, const int* t_start, const int* t_dim, const int* t_order,
                     const double* t_P, const double* t_L, const double* u_min, const double* u_max,
                     const double* slack_w, const double* rate_w, const double* rate_step,
                     void* const* model) {
    Level* L = calloc(1, sizeof(Level));
    if (!L) return NULL;
    Dims* d = &L->d;
    d->N = sizes[0]; d->nx = sizes[1]; d->nu = sizes[2]; d->ne = sizes[3]; d->m_all = sizes[4];
    d->n_eta = sizes[5]; d->nt = sizes[6]; d->nh = sizes[7]; d->ns = sizes[8]; d->max_iter = sizes[9];
    d->max_backtracks = sizes[10];
    L->has_rates = sizes[11];
    d->phi_h = scalars[0]; d->tol = scalars[1]; d->primal_tol = scalars[2]; d->h = scalars[3];
    int N = d->N, nx = d->nx, nu = d->nu, ne = d->ne, m = N * nu, nt = d->nt;
    L->n = m + d->ns;
    L->bounded = ialloc((size_t)nu);
    L->rate_step = dalloc((size_t)nu);
    if (!(L->bounded && L->rate_step)) { lexmpc_sqp_free(L); return NULL; }
    if (L->has_rates)
        for (int i = 0; i < nu; i++)
            if (isfinite(rate_step[i])) { L->bounded[i] = 1; L->rate_step[i] = rate_step[i]; L->n_bounded++; }
    L->n_rate_rows = (N - 1) * L->n_bounded;
    L->nr = nt + d->nh + d->ns + L->n_rate_rows;
    L->cols = 1 + m;
    size_t tp = 0;
    for (int l = 0; l < nt; l++) tp += (size_t)t_dim[l] * (size_t)t_dim[l];
    L->cost_rows = ialloc((size_t)d->n_eta);
    L->t_start = ialloc((size_t)nt); L->t_dim = ialloc((size_t)nt); L->t_order = ialloc((size_t)nt);
    L->sqrt_w = dalloc((size_t)d->n_eta); L->cw = dalloc((size_t)d->n_eta);
    L->t_P = dalloc(tp); L->t_L = dalloc(tp);
    L->u_min = dalloc((size_t)nu); L->u_max = dalloc((size_t)nu); L->slack_w = dalloc((size_t)d->ns);
    L->rate_w = dalloc((size_t)nu);
    if (!(L->cost_rows && L->t_start && L->t_dim && L->t_order && L->sqrt_w && L->cw && L->t_P && L->t_L
          && L->u_min && L->u_max && L->slack_w && L->rate_w)) { lexmpc_sqp_free(L); return NULL; }
    if (L->has_rates) memcpy(L->rate_w, rate_w, sizeof(double) * (size_t)nu);
    memcpy(L->cost_rows, cost_rows, sizeof(int) * (size_t)d->n_eta);
    memcpy(L->sqrt_w, sqrt_w, sizeof(double) * (size_t)d->n_eta);
    memcpy(L->cw, cw, sizeof(double) * (size_t)d->n_eta);
    memcpy(L->t_start, t_start, sizeof(int) * (size_t)nt);
    memcpy(L->t_dim, t_dim, sizeof(int) * (size_t)nt);
    memcpy(L->t_order, t_order, sizeof(int) * (size_t)nt);
    memcpy(L->t_P, t_P, sizeof(double) * tp);
    memcpy(L->t_L, t_L, sizeof(double) * tp);
    memcpy(L->u_min, u_min, sizeof(double) * (size_t)nu);
    memcpy(L->u_max, u_max, sizeof(double) * (size_t)nu);
    memcpy(L->slack_w, slack_w, sizeof(double) * (size_t)d->ns);
    int bad = make_call(&L->f_rollout, model);
    bad |= make_call(&L->f_jac, model + 4);
    bad |= make_call(&L->f_etas, model + 8);
    bad |= make_call(&L->f_etas_N, model + 12);
    bad |= make_call(&L->f_values, model + 16);
    bad |= make_call(&L->f_terminal, model + 20);
    size_t Nn = (size_t)N, n = (size_t)L->n, cols = (size_t)L->cols, nr = (size_t)L->nr;
    L->Phi = dalloc(Nn * nx); L->A = dalloc(Nn * nx * nx); L->B = dalloc(Nn * nx * nu); L->c = dalloc(Nn * nx);
    L->eta = dalloc(Nn * ne); L->E = dalloc(Nn * ne * nx); L->Ec = dalloc(Nn * d->n_eta * nx);
    L->e = dalloc(Nn * d->n_eta); L->etaN = dalloc((size_t)ne); L->EN = dalloc((size_t)ne * nx);
    L->R = dalloc((size_t)ne * nx); L->r = dalloc((size_t)ne); L->Gt = dalloc((size_t)nt * nx);
    L->ht = dalloc((size_t)nt); L->P = dalloc(Nn * nx * cols); L->Lam = dalloc((size_t)nx * cols);
    L->Lam2 = dalloc((size_t)nx * cols); L->K = dalloc((size_t)nx * cols); L->QEe = dalloc((size_t)nx * (nx + 1));
    L->wW = dalloc((size_t)m * cols); L->H = dalloc(n * n); L->q = dalloc(n); L->C = dalloc(nr * n);
    L->bu = dalloc(m + nr); L->bl = dalloc(m + nr); L->z = dalloc(n); L->lam = dalloc(m + nr + n);
    L->dU = dalloc((size_t)m); L->Ut = dalloc((size_t)m); L->Xt = dalloc((Nn + 1) * nx);
    L->vals = dalloc(Nn * ne); L->V = dalloc((size_t)nt); L->muq = dalloc((size_t)nt);
    L->U0 = dalloc((size_t)m); L->X0 = dalloc((Nn + 1) * nx); L->sense = ialloc(m + nr);
    if (bad || !(L->Phi && L->A && L->B && L->c && L->eta && L->E && L->Ec && L->e && L->etaN && L->EN && L->R
                 && L->r && L->Gt && L->ht && L->P && L->Lam && L->Lam2 && L->K && L->QEe && L->wW && L->H
                 && L->q && L->C && L->bu && L->bl && L->z && L->lam && L->dU && L->Ut && L->Xt && L->vals
                 && L->V && L->muq && L->U0 && L->X0 && L->sense)) {
        lexmpc_sqp_free(L);
        return NULL;
    }
    return L;
}

void lexmpc_sqp_free(void* handle) {
    Level* L = handle;
    if (!L) return;
    free_call(&L->f_rollout); free_call(&L->f_jac); free_call(&L->f_etas); free_call(&L->f_etas_N);
    free_call(&L->f_values); free_call(&L->f_terminal);
    void* arrays[] = {L->cost_rows, L->t_start, L->t_dim, L->t_order, L->sqrt_w, L->cw, L->t_P, L->t_L,
                      L->u_min, L->u_max, L->slack_w, L->rate_w, L->Phi, L->A, L->B, L->c, L->eta, L->E, L->Ec, L->e,
                      L->etaN, L->EN, L->R, L->r, L->Gt, L->ht, L->P, L->Lam, L->Lam2, L->K, L->QEe, L->wW,
                      L->H, L->q, L->C, L->bu, L->bl, L->z, L->lam, L->dU, L->Ut, L->Xt, L->vals, L->V,
                      L->muq, L->U0, L->X0, L->sense, L->bounded, L->rate_step};
    for (size_t i = 0; i < sizeof(arrays) / sizeof(arrays[0]); i++) free(arrays[i]);
    free(L);
}

/* The per-solve data: x0, the references, the first-step rows, the relaxed terminal bounds, and with
 * input rates u_prev and dt (has_prev = 0: no previous input, no first-step rate term) and the box of
 * u_0 the rate bounds allow (has_box). */
typedef struct {
    const double *x0, *YD, *DYD, *Gh, *hh, *Gs, *hs, *Vbar, *u_prev, *lo0, *hi0;
    double dt;
    int has_prev, has_box;
} Step;

/* X[1..N] of U from x0 (X[0] = x0) */
static int roll(Level* L, const Step* s, const double* U, double* X) {
    int nx = L->d.nx;
    memcpy(X, s->x0, sizeof(double) * (size_t)nx);
    return call3(&L->f_rollout, s->x0, U, NULL, X + nx, NULL, NULL);
}

/* V_l(x_N) of the level's terminal tasks into L->V */
static int terminal_values(Level* L, const Step* s, const double* X) {
    const Dims* d = &L->d;
    double* Vall = L->vals;          /* scratch: V of every compiled task */
    if (call3(&L->f_terminal, X + (size_t)d->N * d->nx, s->YD + (size_t)d->N * d->m_all,
              s->DYD + (size_t)d->N * d->m_all, Vall, NULL, NULL)) return 1;
    for (int l = 0; l < d->nt; l++) L->V[l] = Vall[L->t_order[l]];
    return 0;
}

/* the merit's parts: cost (stage cost plus the slack price at u_0) and the terminal violation */
static int merit_parts(Level* L, const Step* s, const double* X, const double* U, double* cost, double* viol) {
    const Dims* d = &L->d;
    int N = d->N, nu = d->nu, ne = d->ne, m = N * nu;
    double sq = 0.0;
    for (int i = 0; i < m; i++) sq += U[i] * U[i];
    double c = d->phi_h * sq;
    if (call3(&L->f_values, X + d->nx, s->YD + d->m_all, s->DYD + d->m_all, L->vals, NULL, NULL)) return 1;
    double tasks = 0.0;
    for (int k = 0; k < N; k++)
        for (int i = 0; i < d->n_eta; i++) {
            double v = L->vals[(size_t)k * ne + L->cost_rows[i]];
            tasks += L->cw[i] * v * v;
        }
    c += tasks;
    if (L->has_rates) {                 /* sum_k |u_{k+1} - u_k|_W^2 / h + |u_0 - u_prev|_W^2 / dt */
        double r = 0.0;
        for (int k = 0; k + 1 < N; k++)
            for (int i = 0; i < nu; i++) {
                double du = U[(k + 1) * nu + i] - U[k * nu + i];
                r += L->rate_w[i] * du * du;
            }
        c += r / d->h;
        if (s->has_prev) {
            double r0 = 0.0;
            for (int i = 0; i < nu; i++) {
                double du = U[i] - s->u_prev[i];
                r0 += L->rate_w[i] * du * du;
            }
            c += r0 / s->dt;
        }
    }
    for (int j = 0; j < d->ns; j++) {
        double g = -s->hs[j];
        for (int i = 0; i < nu; i++) g += s->Gs[j * nu + i] * U[i];
        if (g > 0.0) c += L->slack_w[j] * g * g;
    }
    if (terminal_values(L, s, X)) return 1;
    double v = 0.0;
    for (int l = 0; l < d->nt; l++) {
        double over = L->V[l] - s->Vbar[l];
        if (over > 0.0) v += over;
    }
    *cost = c;
    *viol = v;
    return 0;
}

/* The QP data at the iterate (X, U) with the terminal multipliers mu: H, q, C and the bounds. */
static int build_qp(Level* L, const Step* s, const double* X, const double* U, const double* mu) {
    const Dims* d = &L->d;
    int N = d->N, nx = d->nx, nu = d->nu, ne = d->ne, ne_c = d->n_eta, nt = d->nt, m = N * nu;
    int cols = L->cols, n = L->n;
    /* linearize (level_nlp.py, LevelNLP.linearize) */
    if (call3(&L->f_jac, X, U, NULL, L->Phi, L->A, L->B)) return 1;
    for (int k = 0; k < N; k++)
        for (int i = 0; i < nx; i++) {
            double v = L->Phi[k * nx + i];
            if (k > 0)
                for (int j = 0; j < nx; j++) v -= A_(k, i, j) * X[k * nx + j];
            for (int j = 0; j < nu; j++) v -= B_(k, i, j) * U[k * nu + j];
            L->c[k * nx + i] = v;
        }
    if (call3(&L->f_etas_N, X + nx, s->YD + d->m_all, s->DYD + d->m_all, L->eta, L->E, NULL)) return 1;
    for (int k = 0; k < N; k++)
        for (int i = 0; i < ne_c; i++) {
            int row = L->cost_rows[i];
            double w = L->sqrt_w[i], v = 0.0;
            for (int j = 0; j < nx; j++) {
                double Eij = w * E_(k, row, j);
                L->Ec[((size_t)k * ne_c + i) * nx + j] = Eij;
                v += Eij * X[(k + 1) * nx + j];
            }
            L->e[k * ne_c + i] = v - w * L->eta[(size_t)k * ne + row];
        }
    const double* xN = X + (size_t)N * nx;
    if (call3(&L->f_etas, xN, s->YD + (size_t)N * d->m_all, s->DYD + (size_t)N * d->m_all, L->etaN, L->EN, NULL))
        return 1;
    int rrow = 0;
    size_t off = 0;
    for (int l = 0; l < nt; l++) {
        int s0 = L->t_start[l], dl = L->t_dim[l];
        const double *Pl = L->t_P + off, *Ll = L->t_L + off;
        off += (size_t)dl * dl;
        double V = 0.0;
        for (int a = 0; a < dl; a++) {
            double Pe = 0.0;
            for (int b = 0; b < dl; b++) Pe += Pl[a * dl + b] * L->etaN[s0 + b];
            V += L->etaN[s0 + a] * Pe;
            L->lam[a] = Pe;                            /* scratch: P eta */
        }
        double gx = 0.0;
        for (int j = 0; j < nx; j++) {
            double g = 0.0;
            for (int a = 0; a < dl; a++) g += L->EN[(size_t)j * ne + s0 + a] * L->lam[a];
            L->Gt[l * nx + j] = 2.0 * g;
            gx += 2.0 * g * xN[j];
        }
        L->ht[l] = s->Vbar[l] - V + gx;
        double sm = sqrt(mu[l] > 0.0 ? mu[l] : 0.0);
        for (int a = 0; a < dl; a++, rrow++) {          /* R = sqrt(mu) L^T E_N */
            double rv = 0.0;
            for (int j = 0; j < nx; j++) {
                double v = 0.0;
                for (int b = 0; b < dl; b++) v += Ll[b * dl + a] * L->EN[(size_t)j * ne + s0 + b];
                L->R[rrow * nx + j] = sm * v;
                rv += sm * v * xN[j];
            }
            L->r[rrow] = rv;
        }
    }
    int n_curv = rrow;
    /* condense: P_k = [g_k Gamma_k] (condensed_qp.py, Condensing.prediction) */
    memset(L->P, 0, sizeof(double) * (size_t)N * nx * cols);
    for (int i = 0; i < nx; i++) {
        P_(0, i, 0) = L->c[i];
        for (int j = 0; j < nu; j++) P_(0, i, 1 + j) = B_(0, i, j);
    }
    for (int k = 1; k < N; k++) {
        int w = 1 + k * nu;                         /* Gamma_{k-1} is zero right of its own block */
        for (int i = 0; i < nx; i++) {
            double* out = &P_(k, i, 0);
            for (int j = 0; j < nx; j++) {
                double a = A_(k, i, j);
                const double* in = &P_(k - 1, j, 0);
                for (int col = 0; col < w; col++) out[col] += a * in[col];
            }
            out[0] += L->c[k * nx + i];
            for (int j = 0; j < nu; j++) out[w + j] = B_(k, i, j);
        }
    }
    /* the quadratic, backwards (Condensing.quadratic): Lambda_k = K_k + A_{k+1}^T Lambda_{k+1} with
       K_k = E_k^T (E_k P_k - e_k e_0^T) (+ R^T (R P_{N-1} - r e_0^T) at k = N-1). P_k is zero right of
       column w_k = 1 + (k+1) nu, so at stage k only the columns left of w_k are formed: those of
       Lambda_k that block row k of [w W] = B_k^T Lambda_k needs for the blocks j <= k (W is symmetric,
       its upper blocks are the lower ones mirrored) */
    double *Lam = L->Lam, *Lnew = L->Lam2;
    double* Q = L->QEe;                               /* Q_k = E_k^T E_k (+ R^T R at k = N-1), nx x nx */
    double* Ee = L->QEe + (size_t)nx * nx;            /* E_k^T e_k (+ R^T r), nx */
    for (int k = N - 1; k >= 0; k--) {
        const int wk = 1 + (k + 1) * nu;
        const double* Ek = L->Ec + (size_t)k * ne_c * nx;
        memset(Q, 0, sizeof(double) * (size_t)(nx * nx + nx));
        for (int pass = 0; pass < 2; pass++) {
            const double* M = pass == 0 ? Ek : L->R;
            const double* mv = pass == 0 ? L->e + k * ne_c : L->r;
            int rows = pass == 0 ? ne_c : n_curv;
            if (pass == 1 && k != N - 1) break;
            for (int a = 0; a < rows; a++) {
                const double* ma = M + (size_t)a * nx;
                for (int i = 0; i < nx; i++) {
                    double mi = ma[i];
                    if (mi == 0.0) continue;
                    for (int j = 0; j < nx; j++) Q[i * nx + j] += mi * ma[j];
                    Ee[i] += mi * mv[a];
                }
            }
        }
        double* Kk = L->K;                            /* K_k = Q_k P_k - (E_k^T e_k) e_0^T */
        for (int i = 0; i < nx; i++) {
            double* kr = Kk + (size_t)i * cols;
            memset(kr, 0, sizeof(double) * (size_t)wk);
            for (int j = 0; j < nx; j++) {
                double qij = Q[i * nx + j];
                if (qij == 0.0) continue;
                const double* pr = &P_(k, j, 0);
                for (int col = 0; col < wk; col++) kr[col] += qij * pr[col];
            }
            kr[0] -= Ee[i];
        }
        for (int i = 0; i < nx; i++) {                /* Lnew = K + A_{k+1}^T Lam */
            double* out = Lnew + (size_t)i * cols;
            memcpy(out, Kk + (size_t)i * cols, sizeof(double) * (size_t)wk);
            if (k < N - 1)
                for (int j = 0; j < nx; j++) {
                    double a = A_(k + 1, j, i);
                    if (a == 0.0) continue;
                    const double* in = Lam + (size_t)j * cols;
                    for (int col = 0; col < wk; col++) out[col] += a * in[col];
                }
        }
        double* t = Lam; Lam = Lnew; Lnew = t;
        for (int j = 0; j < nu; j++) {                /* [w W] block row k = B_k^T Lambda_k, columns < w_k */
            double* out = L->wW + (size_t)(k * nu + j) * cols;
            memset(out, 0, sizeof(double) * (size_t)wk);
            for (int i = 0; i < nx; i++) {
                double b = B_(k, i, j);
                if (b == 0.0) continue;
                const double* in = Lam + (size_t)i * cols;
                for (int col = 0; col < wk; col++) out[col] += b * in[col];
            }
        }
    }
    /* H, q (condensed_qp.py, _fill_dense): H = W + W^T + 2 phi h I, slacks 2 diag(nu); block row k of W
       is formed for the blocks j <= k, the diagonal blocks symmetrized as W + W^T, the others mirrored */
    memset(L->H, 0, sizeof(double) * (size_t)n * n);
    memset(L->q, 0, sizeof(double) * (size_t)n);
    for (int a = 0; a < m; a++) {
        int block = a / nu, diag0 = block * nu;
        const double* wa = L->wW + (size_t)a * cols + 1;
        for (int b = 0; b < diag0; b++) {
            double v = 2.0 * wa[b];
            L->H[(size_t)a * n + b] = v;
            L->H[(size_t)b * n + a] = v;
        }
        for (int b = diag0; b < diag0 + nu; b++) L->H[(size_t)a * n + b] = wa[b] + L->wW[(size_t)b * cols + 1 + a];
        L->H[(size_t)a * n + a] += 2.0 * d->phi_h;
        L->q[a] = 2.0 * L->wW[(size_t)a * cols];
    }
    for (int j = 0; j < d->ns; j++) L->H[(size_t)(m + j) * n + m + j] = 2.0 * L->slack_w[j];
    if (L->has_rates) {                 /* 2 D^T diag(W / h) D, and 2 W / dt on u_0 with u_prev */
        for (int k = 0; k + 1 < N; k++)
            for (int i = 0; i < nu; i++) {
                int a = k * nu + i, b = a + nu;
                double w = 2.0 * L->rate_w[i] / d->h;
                L->H[(size_t)a * n + a] += w;
                L->H[(size_t)b * n + b] += w;
                L->H[(size_t)a * n + b] -= w;
                L->H[(size_t)b * n + a] -= w;
            }
        if (s->has_prev)
            for (int i = 0; i < nu; i++) {
                double w = 2.0 * L->rate_w[i] / s->dt;
                L->H[(size_t)i * n + i] += w;
                L->q[i] -= w * s->u_prev[i];
            }
    }
    /* rows (_fill_rows): terminal, hard, soft; the simple bounds on u first */
    memset(L->C, 0, sizeof(double) * (size_t)L->nr * n);
    for (int i = 0; i < m; i++) {
        L->bl[i] = L->u_min[i % nu];
        L->bu[i] = L->u_max[i % nu];
    }
    const double* PN = &P_(N - 1, 0, 0);
    for (int l = 0; l < nt; l++) {
        double* row = L->C + (size_t)l * n;
        double g0 = 0.0;
        for (int i = 0; i < nx; i++) {
            double g = L->Gt[l * nx + i];
            g0 += g * PN[(size_t)i * cols];
            for (int col = 0; col < m; col++) row[col] += g * PN[(size_t)i * cols + 1 + col];
        }
        L->bu[m + l] = L->ht[l] - g0;
        L->bl[m + l] = -INFINITY;
    }
    for (int i = 0; i < d->nh; i++) {
        double* row = L->C + (size_t)(nt + i) * n;
        for (int j = 0; j < nu; j++) row[j] = s->Gh[i * nu + j];
        L->bu[m + nt + i] = s->hh[i];
        L->bl[m + nt + i] = -INFINITY;
    }
    for (int i = 0; i < d->ns; i++) {
        double* row = L->C + (size_t)(nt + d->nh + i) * n;
        for (int j = 0; j < nu; j++) row[j] = s->Gs[i * nu + j];
        row[m + i] = -1.0;
        L->bu[m + nt + d->nh + i] = s->hs[i];
        L->bl[m + nt + d->nh + i] = -INFINITY;
    }
    int rr = nt + d->nh + d->ns;                  /* rate rows -r h <= u_{k+1,i} - u_{k,i} <= r h */
    for (int k = 0; k + 1 < N; k++)
        for (int i = 0; i < nu; i++) {
            if (!L->bounded[i]) continue;
            double* row = L->C + (size_t)rr * n;
            row[k * nu + i] = -1.0;
            row[(k + 1) * nu + i] = 1.0;
            L->bu[m + rr] = L->rate_step[i];
            L->bl[m + rr] = -L->rate_step[i];
            rr++;
        }
    if (s->has_box)                               /* u_0 within the rate bounds from u_prev */
        for (int i = 0; i < nu; i++) {
            if (!L->bounded[i]) continue;
            if (s->lo0[i] > L->bl[i]) L->bl[i] = s->lo0[i];
            if (s->hi0[i] < L->bu[i]) L->bu[i] = s->hi0[i];
        }
    return 0;
}

/* the terminal bounds hold within their relaxation at X: max(0, V_l - Vbar_l) <= tol_l (LevelNLP.acceptable) */
static int acceptable(Level* L, const Step* s, const double* X, const double* tol) {
    if (terminal_values(L, s, X)) return 0;
    for (int l = 0; l < L->d.nt; l++) {
        double over = L->V[l] - s->Vbar[l];
        if (!(over <= tol[l]) && !(over <= 0.0)) return 0;      /* NaN is not acceptable */
    }
    return 1;
}

/* A result (U, X) that breaks a terminal bound moved back along the segment to the feasible warm start:
 * the largest of the n_alpha listed alphas whose U0 + alpha (U - U0) meets them (level_nlp.py,
 * restore_feasibility), or the warm start (alpha 0). Returns alpha, or -1 when (U, X) is acceptable. */
static double restore(Level* L, const Step* s, double* U, double* X, const double* tol, const double* alphas,
                      int n_alpha) {
    int m = L->d.N * L->d.nu;
    size_t nX = (size_t)(L->d.N + 1) * L->d.nx;
    if (acceptable(L, s, X, tol)) return -1.0;
    for (int a = 0; a < n_alpha; a++) {
        for (int i = 0; i < m; i++) L->Ut[i] = L->U0[i] + alphas[a] * (U[i] - L->U0[i]);
        if (roll(L, s, L->Ut, L->Xt)) continue;
        if (acceptable(L, s, L->Xt, tol)) {
            memcpy(U, L->Ut, sizeof(double) * (size_t)m);
            memcpy(X, L->Xt, sizeof(double) * nX);
            return alphas[a];
        }
    }
    memcpy(U, L->U0, sizeof(double) * (size_t)m);
    memcpy(X, L->X0, sizeof(double) * nX);
    return 0.0;
}

static int finite_data(const Level* L) {
    size_t n = (size_t)L->n, nb = (size_t)L->d.N * L->d.nu + L->nr;
    for (size_t i = 0; i < n * n; i++) if (!isfinite(L->H[i])) return 0;
    for (size_t i = 0; i < n; i++) if (!isfinite(L->q[i])) return 0;
    for (size_t i = 0; i < (size_t)L->nr * n; i++) if (!isfinite(L->C[i])) return 0;
    for (size_t i = 0; i < nb; i++) if (isnan(L->bu[i]) || isnan(L->bl[i])) return 0;
    return 1;
}

/* One level's SQP from the feasible warm start (U, X): the loop of sqp.py's solve_sqp.
 *
 * In: x0 (nx), YD and DYD (N+1, m_all), Gh (nh, nu), hh, Gs (ns, nu), hs, Vbar (nt), rate_step
 * ([has_prev, dt, u_prev, has_box, lo_0, hi_0]: the first-step rate term and the box of u_0, read with
 * has_rates), budget [s] (< 0: none; no iteration after the first starts when the last one would not
 * fit), mu (nt: the curvature's start).
 * In and out: U (N, nu), X (N+1, nx). Out: mu (the last QP's terminal multipliers), V (nt) at x_N,
 * steps and merits (max_iter each), info = [status, iterations, DAQP exit flag, why a QP failed],
 * times = [QP time, of which the linearization and condensing, of which DAQP; the line search [s]; the
 * restoration's alpha (-1: none needed)]. tol (nt): the terminal bounds' relaxation; alphas: [count,
 * alpha_1 > alpha_2 > ...] of the restoration. A usable result that breaks a terminal bound is moved
 * back towards the warm start (restore). Returns 0 (the outcome is in info). */
int lexmpc_sqp_solve(void* handle, const double* x0, const double* YD, const double* DYD, const double* Gh,
                     const double* hh, const double* Gs, const double* hs, const double* Vbar,
                     const double* rate_step, const double* tol, const double* alphas, double budget,
                     double* U, double* X, double* mu, double* V, double* steps, double* merits, int* info,
                     double* times) {
    Level* L = handle;
    const Dims* d = &L->d;
    int N = d->N, nx = d->nx, nu = d->nu, m = N * nu, nt = d->nt, n = L->n;
    /* rate_step = [has_prev, dt, u_prev (nu), has_box, lo_0 (nu), hi_0 (nu)] */
    Step s = {x0, YD, DYD, Gh, hh, Gs, hs, Vbar, rate_step + 2, rate_step + 3 + nu, rate_step + 3 + 2 * nu,
              rate_step[1], rate_step[0] != 0.0, rate_step[2 + nu] != 0.0};
    double start = now(), qp_time = 0.0, last = 0.0, t_build = 0.0, t_daqp = 0.0, t_search = 0.0;
    int status = ST_MAX_ITER, it = 0, exitflag = 0, why = WHY_NONE;
    double cost = 0.0, viol = 0.0;
    memcpy(L->U0, U, sizeof(double) * (size_t)m);
    memcpy(L->X0, X, sizeof(double) * (size_t)(N + 1) * nx);
    int have = !merit_parts(L, &s, X, U, &cost, &viol);
    for (it = 1; it <= d->max_iter; it++) {
        double t_it = now();
        if (budget >= 0.0 && it > 1 && (t_it - start) + last > budget) {
            status = ST_DEADLINE;
            it -= 1;
            break;
        }
        double t_qp = now();
        int fail = !have || build_qp(L, &s, X, U, mu);
        if (fail) why = WHY_MODEL;
        else if (!finite_data(L)) { fail = 1; why = WHY_BAD_DATA; }
        double t_solve = now();
        t_build += t_solve - t_qp;
        if (!fail) {
            DAQPProblem qp = {n, m + L->nr, m, L->H, L->q, L->C, L->bu, L->bl, L->sense};
            DAQPSettings settings;
            daqp_default_settings(&settings);
            settings.primal_tol = d->primal_tol;
            memset(L->sense, 0, sizeof(int) * (size_t)(m + L->nr));
            DAQPResult res;
            res.x = L->z;
            res.lam = L->lam;
            daqp_quadprog(&res, &qp, &settings);
            exitflag = res.exitflag;
            if (exitflag != EXIT_OPTIMAL) { fail = 1; why = WHY_DAQP; }
            else {
                for (int i = 0; i < n && !fail; i++) if (!isfinite(L->z[i])) fail = 1;
                for (int i = 0; i < m + L->nr && !fail; i++) if (!isfinite(L->lam[i])) fail = 1;
                if (fail) why = WHY_NON_FINITE;
            }
        }
        double t_done = now();
        t_daqp += t_done - t_solve;
        qp_time += t_done - t_qp;
        if (fail) {
            status = it == 1 ? ST_FAILED : ST_PARTIAL;
            it -= 1;
            break;
        }
        double step = 0.0, mu_max = 0.0;
        for (int i = 0; i < m; i++) {
            L->dU[i] = L->z[i] - U[i];
            double a = fabs(L->dU[i]);
            if (a > step) step = a;
        }
        double* mu_qp = L->muq;
        for (int l = 0; l < nt; l++) {
            double v = L->lam[m + l];
            mu_qp[l] = v > 0.0 ? v : 0.0;
            if (mu_qp[l] > mu_max) mu_max = mu_qp[l];
        }
        steps[it - 1] = step;
        double rho = 2.0 * (mu_max > 1.0 ? mu_max : 1.0);
        double m0 = cost + rho * viol;
        merits[it - 1] = m0;
        if (step <= d->tol) {
            status = ST_CONVERGED;
            memcpy(mu, mu_qp, sizeof(double) * (size_t)nt);
            break;
        }
        double t_ls = now();
        int accepted = 0;
        double c_try = 0.0, v_try = 0.0;
        for (int b = 0; b < (d->max_backtracks > 1 ? d->max_backtracks : 1) && !accepted; b++) {
            double alpha = ldexp(1.0, -b);                 /* 1, 1/2, 1/4, ... */
            for (int i = 0; i < m; i++) L->Ut[i] = U[i] + alpha * L->dU[i];
            if (roll(L, &s, L->Ut, L->Xt) || merit_parts(L, &s, L->Xt, L->Ut, &c_try, &v_try)) continue;
            double mt = c_try + rho * v_try;
            accepted = mt < m0;                           /* NaN never lowers the merit */
        }
        t_search += now() - t_ls;
        if (accepted) {
            memcpy(U, L->Ut, sizeof(double) * (size_t)m);
            memcpy(X, L->Xt, sizeof(double) * (size_t)(N + 1) * nx);
            cost = c_try;
            viol = v_try;
        }
        memcpy(mu, mu_qp, sizeof(double) * (size_t)nt);
        last = now() - t_it;
        if (!accepted) {
            status = ST_STALLED;
            break;
        }
    }
    if (it > d->max_iter) it = d->max_iter;
    double alpha = -1.0;
    if (status != ST_FAILED) alpha = restore(L, &s, U, X, tol, alphas + 1, (int)alphas[0]);
    if (terminal_values(L, &s, X)) for (int l = 0; l < nt; l++) L->V[l] = NAN;
    memcpy(V, L->V, sizeof(double) * (size_t)nt);
    info[0] = status;
    info[1] = it;
    info[2] = exitflag;
    info[3] = why;
    times[0] = qp_time;
    times[1] = t_build;
    times[2] = t_daqp;
    times[3] = t_search;
    times[4] = alpha;
    return 0;
}
