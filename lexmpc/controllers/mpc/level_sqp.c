/* The SQP of one MPC level in C: the compiled level solve of the realtime and codegen modes (native_sqp.py).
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
 *               u_min <= u_k <= u_max, with joint limits S x_{k+1} <= max(b, S xbar_{k+1}) along the
 *               horizon (k = 0..N-1), with input rates their cost and bounds; solved by DAQP on a
 *               working set of the rows (qp_on_rows), by DAQP on the whole QP where that does not answer
 *   structured  by default H is not formed: a Riccati recursion along the horizon factors it
 *               (structured_qp, O(N)), and the working set's problem needs only H^-1 q and H^-1 a_s
 *               (riccati_solve, qp_on_rows_structured); the condensing above runs only for the whole QP
 *               (a joint limit's row is formed by an adjoint recursion when it joins the working set)
 *   globalize   the l1 merit cost + slack + rho sum_l max(0, V_l(x_N) - Vbar_l) (+ rho sum_k
 *               1^T max(0, S x_k - b) with joint limits), rho = 2 max(1, mu):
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
    /* joint limits along the horizon (lexmpc/limits/joint_limits.py, state_rows): nl rows S x <= b per
       stage, their bounds around the iterate max(b, S xbar_{k+1}) (N nl), and the limits' violation
       sum_k 1^T max(0, S x_k - b) of the warm start and of the last trajectory merit_parts saw */
    int nl;
    double *lim_S, *lim_b, *lim_bx, lv_warm, lv_last;
    /* on the Riccati path the limits' rows of C are formed only when they join the working set
       (lim_lazy; lim_formed per row): their values at z come from the linearized rollout (lim_dx) */
    int lim_lazy, *lim_formed;
    double *lim_dx;
    /* the first n_bar hard rows are the joint limits' barrier rows at x(t): many share a normal (the
       position and velocity rows of a joint: e_i^T M^-1), so they join the working set only when
       broken (ws_extend), not from its start, which a singular Gram matrix would end */
    int n_bar;
    Call f_rollout, f_jac, f_etas, f_etas_N, f_values, f_terminal;
    /* work */
    double *Phi, *A, *B, *c, *eta, *E, *Ec, *e, *etaN, *EN, *R, *r, *Gt, *ht;
    double *P, *Lam, *Lam2, *K, *QEe, *wW, *H, *q, *C, *bu, *bl, *z, *lam, *dU, *Ut, *Xt, *vals, *V, *muq;
    double *U0, *X0;                 /* the warm start, kept for the restoration */
    int *sense;
    /* the QP on a working set of its rows (qp_on_rows): H = U^T U, z_u, the working set's columns
       U^-T a_s and their QR, the small LDP's data */
    int k_max, *ws, *ws_in;
    double *Uf, *zu, *Mt, *Qw, *qb, *ld_A, *ld_H, *ld_f, *ld_bu, *ld_bl, *ld_v, *ld_lam, *wv;
    int *ld_sense, *piv;             /* piv: the independent members (gram_factor), or each member's pivot
                                        row, -1 when it depends on those before it (qp_on_rows' QR) */
    int rows_solves, whole_solves;   /* QPs answered on a working set, and by DAQP on the whole QP */
    int condensed_solves;            /* of rows_solves, those the structured path left to qp_on_rows */
    /* the level QP in the horizon's structure (structured, without input rates): Q_k = E_k^T E_k and
       E_k^T e_k per stage (+ R^T R, R^T r at the last), the free response g_k, the Riccati factor of H
       (the Cholesky factors of G_k and the gains F_k), its work, and the working set's Gram matrix */
    int structured, n_curv, n_aug;   /* n_aug: the Riccati's state, x or (x, u_prev) with rates */
    double *Qs, *Ees, *g, *Lg, *F, *Gx, *S, *S2, *SA, *SB, *At, *Bt, *tk, *sv, *xv, *gram;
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

/* A level: its sizes (ints: N nx nu ne m_all n_eta nt nh ns max_iter max_backtracks has_rates
 * structured nl n_bar; doubles: phi_h tol primal_tol h), the cost rows among the stacked etas with sqrt(lambda h) and lambda h, the
 * terminal tasks' rows (start, dim, place among the compiled V), P_eps and L_eps (row-major,
 * concatenated), the input bounds (nu each), the slack weights (ns), the rate weights W and the rate
 * steps r h (nu each, read with has_rates; an infinite step: no rate bound), the joint limits' rows S
 * (nl x nx, row-major) and b (nl) of S x_k <= b, and the entry points of the model functions (f, f_work, f_checkout, f_release for
 * rollout, jacobians, etas, etas_N, eta_values_N, terminal in turn). NULL when memory runs out or an
 * entry point is missing. */
void* lexmpc_sqp_new(const int* sizes, const double* scalars, const int* cost_rows, const double* sqrt_w,
                     const double* cw, const int* t_start, const int* t_dim, const int* t_order,
                     const double* t_P, const double* t_L, const double* u_min, const double* u_max,
                     const double* slack_w, const double* rate_w, const double* rate_step,
                     const double* lim_S, const double* lim_b, void* const* model) {
    Level* L = calloc(1, sizeof(Level));
    if (!L) return NULL;
    Dims* d = &L->d;
    d->N = sizes[0]; d->nx = sizes[1]; d->nu = sizes[2]; d->ne = sizes[3]; d->m_all = sizes[4];
    d->n_eta = sizes[5]; d->nt = sizes[6]; d->nh = sizes[7]; d->ns = sizes[8]; d->max_iter = sizes[9];
    d->max_backtracks = sizes[10];
    L->has_rates = sizes[11];
    L->structured = sizes[12];
    L->nl = sizes[13];
    L->n_bar = sizes[14];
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
    L->nr = nt + d->nh + d->ns + N * L->nl + L->n_rate_rows;
    L->cols = 1 + m;
    size_t tp = 0;
    for (int l = 0; l < nt; l++) tp += (size_t)t_dim[l] * (size_t)t_dim[l];
    L->cost_rows = ialloc((size_t)d->n_eta);
    L->t_start = ialloc((size_t)nt); L->t_dim = ialloc((size_t)nt); L->t_order = ialloc((size_t)nt);
    L->sqrt_w = dalloc((size_t)d->n_eta); L->cw = dalloc((size_t)d->n_eta);
    L->t_P = dalloc(tp); L->t_L = dalloc(tp);
    L->u_min = dalloc((size_t)nu); L->u_max = dalloc((size_t)nu); L->slack_w = dalloc((size_t)d->ns);
    L->rate_w = dalloc((size_t)nu);
    L->lim_S = dalloc((size_t)L->nl * nx); L->lim_b = dalloc((size_t)L->nl); L->lim_bx = dalloc((size_t)N * L->nl);
    L->lim_formed = ialloc((size_t)N * L->nl); L->lim_dx = dalloc((size_t)N * nx);
    if (!(L->lim_S && L->lim_b && L->lim_bx && L->lim_formed && L->lim_dx)) { lexmpc_sqp_free(L); return NULL; }
    if (L->nl) {
        memcpy(L->lim_S, lim_S, sizeof(double) * (size_t)L->nl * nx);
        memcpy(L->lim_b, lim_b, sizeof(double) * (size_t)L->nl);
    }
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
    /* the working set's cap (ws_extend): the rows it starts with and n more (not every row: with joint
       limits the rows along the horizon are hundreds; past n rows the QP goes to DAQP whole) */
    L->k_max = d->nt + d->nh + d->ns + n + 1;
    size_t km = (size_t)L->k_max;
    L->ws = ialloc(km); L->ws_in = ialloc(m + nr); L->Uf = dalloc(n * n); L->zu = dalloc(n);
    L->Mt = dalloc(km * n); L->Qw = dalloc(km * n); L->qb = dalloc(2 * km); L->ld_A = dalloc(km * km); L->ld_H = dalloc(km * km); L->ld_f = dalloc(km);
    L->ld_bu = dalloc(km); L->ld_bl = dalloc(km); L->ld_v = dalloc(km); L->ld_lam = dalloc(km);
    L->wv = dalloc(n); L->ld_sense = ialloc(km); L->piv = ialloc(km);
    if (L->structured) {
        size_t na = (size_t)nx + (L->has_rates ? (size_t)nu : 0);
        L->n_aug = (int)na;
        L->Qs = dalloc(Nn * nx * nx); L->Ees = dalloc(Nn * nx); L->g = dalloc(Nn * nx);
        L->Lg = dalloc(Nn * nu * nu); L->F = dalloc(Nn * nu * na); L->Gx = dalloc((size_t)nu * na);
        L->S = dalloc(na * na); L->S2 = dalloc(na * na); L->SA = dalloc(na * na); L->SB = dalloc(na * nu);
        L->At = dalloc(Nn * na * na); L->Bt = dalloc(Nn * na * nu);   /* every stage's, for the solves */
        L->tk = dalloc(Nn * nu); L->sv = dalloc(na); L->xv = dalloc(na); L->gram = dalloc(km * km);
        if (!(L->Qs && L->Ees && L->g && L->Lg && L->F && L->Gx && L->S && L->S2 && L->SA && L->SB && L->At
              && L->Bt && L->tk && L->sv && L->xv && L->gram)) bad = 1;
    }
    if (!(L->ws && L->ws_in && L->Uf && L->zu && L->Mt && L->Qw && L->qb && L->ld_A && L->ld_H && L->ld_f && L->ld_bu && L->ld_bl
          && L->ld_v && L->ld_lam && L->wv && L->ld_sense && L->piv)) bad = 1;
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
                      L->muq, L->U0, L->X0, L->sense, L->bounded, L->rate_step, L->ws, L->ws_in, L->Uf,
                      L->zu, L->Mt, L->Qw, L->qb, L->ld_A, L->ld_H, L->ld_f, L->ld_bu, L->ld_bl, L->ld_v, L->ld_lam, L->wv,
                      L->ld_sense, L->Qs, L->Ees, L->g, L->Lg, L->F, L->Gx, L->S, L->S2, L->SA, L->SB, L->At, L->Bt, L->tk,
                      L->sv, L->xv, L->gram, L->piv, L->lim_S, L->lim_b, L->lim_bx, L->lim_formed, L->lim_dx};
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

/* sum_k 1^T max(0, S x_k - b) over k = 1..N (LevelNLP.limit_violation); 0 without joint limits */
static double limit_violation(const Level* L, const double* X) {
    int N = L->d.N, nx = L->d.nx, nl = L->nl;
    double v = 0.0;
    for (int k = 1; k <= N; k++)
        for (int r = 0; r < nl; r++) {
            const double* Sr = L->lim_S + (size_t)r * nx;
            double g = -L->lim_b[r];
            for (int j = 0; j < nx; j++) g += Sr[j] * X[(size_t)k * nx + j];
            if (g > 0.0 || g != g) v += g;       /* NaN propagates: never a lower merit */
        }
    return v;
}

/* the merit's parts: cost (stage cost plus the slack price at u_0) and the violation (of the terminal
   bounds, plus the joint limits' along the horizon, kept in L->lv_last) */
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
    L->lv_last = L->nl ? limit_violation(L, X) : 0.0;
    *cost = c;
    *viol = v + L->lv_last;
    return 0;
}

/* The shifted warm start (U, X) meets every constraint the SQP's iterates keep (level.py,
 * MPCLevel._pick_warm_start): the hard first-step rows and U at u_0, the rate bounds (the box of u_0
 * and |u_{k+1} - u_k| <= r h), the terminal bounds V_l(x_N) <= Vbar_l (V from merit_parts, which
 * the caller has just run on it), and the joint limits no worse than the warm start's (lv_last against
 * lv_warm). */
static int shift_feasible(const Level* L, const Step* s, const double* U) {
    const Dims* d = &L->d;
    int nu = d->nu, N = d->N;
    for (int j = 0; j < d->nh; j++) {
        double g = 0.0;
        for (int i = 0; i < nu; i++) g += s->Gh[j * nu + i] * U[i];
        if (g > s->hh[j]) return 0;
    }
    for (int i = 0; i < nu; i++)
        if (U[i] < L->u_min[i] || U[i] > L->u_max[i] || U[i] != U[i]) return 0;
    if (L->n_bounded) {
        if (s->has_box)
            for (int i = 0; i < nu; i++) if (U[i] < s->lo0[i] || U[i] > s->hi0[i]) return 0;
        for (int k = 0; k + 1 < N; k++)
            for (int i = 0; i < nu; i++)
                if (L->bounded[i] && !(fabs(U[(k + 1) * nu + i] - U[k * nu + i]) <= L->rate_step[i])) return 0;
    }
    for (int l = 0; l < d->nt; l++) if (L->V[l] - s->Vbar[l] > 0.0) return 0;
    if (L->nl && !(L->lv_last <= L->lv_warm + 1e-12)) return 0;
    return 1;
}

/* linearize (level_nlp.py, LevelNLP.linearize): A_k, B_k, c_k; E_k, e_k; the terminal rows' G_t, h_t,
   the curvature rows R, r (L->n_curv of them), and the joint limits' bounds max(b, S xbar_{k+1})
   (LevelNLP.limit_bounds: an iterate beyond a limit keeps a feasible QP). Returns 1 when a model
   function fails. */
static int linearize(Level* L, const Step* s, const double* X, const double* U, const double* mu) {
    const Dims* d = &L->d;
    int N = d->N, nx = d->nx, nu = d->nu, ne = d->ne, ne_c = d->n_eta, nt = d->nt;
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
    L->n_curv = rrow;
    for (int k = 0; k < N; k++)
        for (int r = 0; r < L->nl; r++) {
            const double* Sr = L->lim_S + (size_t)r * nx;
            double g = 0.0;
            for (int j = 0; j < nx; j++) g += Sr[j] * X[(size_t)(k + 1) * nx + j];
            L->lim_bx[k * L->nl + r] = g > L->lim_b[r] ? g : L->lim_b[r];
        }
    return 0;
}

/* the rows of the QP but the terminal ones and the joint limits' (_fill_rows): the simple bounds on u,
   the hard and soft first-step rows, the rate rows, u_0's box from the rate bounds; C zeroed first */
static void other_rows(Level* L, const Step* s) {
    const Dims* d = &L->d;
    int N = d->N, nu = d->nu, nt = d->nt, m = N * nu, n = L->n;
    memset(L->C, 0, sizeof(double) * (size_t)L->nr * n);
    for (int i = 0; i < m; i++) {
        L->bl[i] = L->u_min[i % nu];
        L->bu[i] = L->u_max[i % nu];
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
    int rr = nt + d->nh + d->ns + N * L->nl;      /* rate rows -r h <= u_{k+1,i} - u_{k,i} <= r h */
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
}

/* condense the linearization (condensed_qp.py): the dense H, q and rows of the level QP */
/* Q = E_k^T E_k and Ee = E_k^T e_k of stage k's cost rows, with R^T R and R^T r added at k = N-1 (the
   terminal curvature rows); Q (nx x nx) and Ee (nx) are overwritten. */
static void stage_gram(const Level* L, int k, double* Q, double* Ee) {
    const int N = L->d.N, nx = L->d.nx, ne_c = L->d.n_eta;
    memset(Q, 0, sizeof(double) * (size_t)nx * nx);
    memset(Ee, 0, sizeof(double) * (size_t)nx);
    for (int pass = 0; pass < 2; pass++) {
        if (pass == 1 && k != N - 1) break;
        const double* M = pass == 0 ? L->Ec + (size_t)k * ne_c * nx : L->R;
        const double* mv = pass == 0 ? L->e + k * ne_c : L->r;
        int rows = pass == 0 ? ne_c : L->n_curv;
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
}

/* the prediction x_{k+1} = P_k [1; u], P_k = [g_k Gamma_k] (condensed_qp.py, Condensing.prediction) */
static void predict(Level* L) {
    const Dims* d = &L->d;
    int N = d->N, nx = d->nx, nu = d->nu, cols = L->cols;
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
}

/* the joint limits' rows along the horizon from the prediction P (after other_rows, which zeroes C):
   S Gamma_k u <= max(b, S xbar_{k+1}) - S g_k, k = 0..N-1 (condensed_qp.py, _fill_dense) */
static void limit_rows(Level* L) {
    const Dims* d = &L->d;
    int N = d->N, nx = d->nx, nu = d->nu, m = N * nu, cols = L->cols, n = L->n, nl = L->nl;
    int first = d->nt + d->nh + d->ns;
    for (int k = 0; k < N; k++) {
        int w = (k + 1) * nu;                       /* Gamma_k is zero right of its own block */
        for (int r = 0; r < nl; r++) {
            int row_i = first + k * nl + r;
            double* row = L->C + (size_t)row_i * n;
            const double* Sr = L->lim_S + (size_t)r * nx;
            double g0 = 0.0;
            for (int i = 0; i < nx; i++) {
                double a = Sr[i];
                if (a == 0.0) continue;
                const double* pr = &P_(k, i, 0);
                g0 += a * pr[0];
                for (int col = 0; col < w; col++) row[col] += a * pr[1 + col];
            }
            L->bu[m + row_i] = L->lim_bx[k * nl + r] - g0;
            L->bl[m + row_i] = -INFINITY;
        }
    }
}

/* The Riccati path's joint-limit rows, formed lazily (structured_qp): their bounds max(b, S xbar_{k+1})
   - S g_k from the free response g now, each row S Gamma_k by the adjoint recursion only when it joins
   the working set (limit_row_form), its value at z from the linearized rollout meanwhile
   (limit_values): the prediction P, O(N^2) work, is not formed. */
static void limit_bounds_lazy(Level* L) {
    const Dims* d = &L->d;
    int N = d->N, nx = d->nx, m = N * d->nu, nl = L->nl, first = d->nt + d->nh + d->ns;
    for (int k = 0; k < N; k++)
        for (int r = 0; r < nl; r++) {
            const double* Sr = L->lim_S + (size_t)r * nx;
            double g0 = 0.0;
            for (int i = 0; i < nx; i++) g0 += Sr[i] * L->g[k * nx + i];
            int row_i = first + k * nl + r;
            L->bu[m + row_i] = L->lim_bx[k * nl + r] - g0;
            L->bl[m + row_i] = -INFINITY;
        }
    memset(L->lim_formed, 0, sizeof(int) * (size_t)N * nl);
    L->lim_lazy = 1;
}

/* The row of a linear function c^T x_{k+1} of the predicted state over the inputs, c^T Gamma_k, by the
   adjoint recursion: block b of it is B_b^T (A_k .. A_{b+1})^T c, b = k..0 (the blocks right of k are
   left as they are). lam holds c on entry and is overwritten; nxt is scratch (nx each). */
static void adjoint_row(const Level* L, int k, double* lam, double* nxt, double* row) {
    int nx = L->d.nx, nu = L->d.nu;
    for (int b = k; b >= 0; b--) {
        for (int c = 0; c < nu; c++) {
            double v = 0.0;
            for (int i = 0; i < nx; i++) v += B_(b, i, c) * lam[i];
            row[b * nu + c] = v;
        }
        if (b == 0) break;
        for (int i = 0; i < nx; i++) {
            double v = 0.0;
            for (int a = 0; a < nx; a++) v += A_(b, a, i) * lam[a];
            nxt[i] = v;
        }
        memcpy(lam, nxt, sizeof(double) * (size_t)nx);
    }
}

/* the C row of limit row j = k nl + r: S_r Gamma_k (adjoint_row) */
static void limit_row_form(Level* L, int j) {
    const Dims* d = &L->d;
    int nx = d->nx, n = L->n, nl = L->nl, k = j / nl, r = j % nl;
    double* lam = L->sv;                              /* sv and xv are free between riccati_solve calls */
    memcpy(lam, L->lim_S + (size_t)r * nx, sizeof(double) * (size_t)nx);
    adjoint_row(L, k, lam, L->xv, L->C + (size_t)(d->nt + d->nh + d->ns + j) * n);
    L->lim_formed[j] = 1;
}

/* S Gamma_k u of every limit row at z (the linearized rollout dx_{k+1} = A_k dx_k + B_k u_k, dx_0 = 0)
   into L->lim_dx's rows: value of limit row k nl + r is S_r dx_{k+1} */
static void limit_rollout(Level* L, const double* z) {
    const Dims* d = &L->d;
    int N = d->N, nx = d->nx, nu = d->nu;
    for (int k = 0; k < N; k++)
        for (int i = 0; i < nx; i++) {
            double v = 0.0;
            if (k > 0)
                for (int a = 0; a < nx; a++) v += A_(k, i, a) * L->lim_dx[(k - 1) * nx + a];
            for (int c = 0; c < nu; c++) v += B_(k, i, c) * z[k * nu + c];
            L->lim_dx[k * nx + i] = v;
        }
}

static double limit_value(const Level* L, int j) {
    int nx = L->d.nx, nl = L->nl, k = j / nl, r = j % nl;
    const double* Sr = L->lim_S + (size_t)r * nx;
    double v = 0.0;
    for (int i = 0; i < nx; i++) v += Sr[i] * L->lim_dx[k * nx + i];
    return v;
}

static void condense(Level* L, const Step* s) {
    const Dims* d = &L->d;
    int N = d->N, nx = d->nx, nu = d->nu, nt = d->nt, m = N * nu;
    int cols = L->cols, n = L->n;
    predict(L);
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
        stage_gram(L, k, Q, Ee);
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
    /* rows (_fill_rows): the terminal ones from P_{N-1}, the joint limits' from P_k, the others */
    other_rows(L, s);
    L->lim_lazy = 0;
    if (L->nl) limit_rows(L);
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
}

/* n x n Cholesky G = Lg Lg^T in place from G's lower triangle (row-major; the upper set to 0); 1 when G is
   not positive definite */
static int small_cholesky(double* G, int n) {
    for (int j = 0; j < n; j++) {
        double v = G[j * n + j];
        for (int c = 0; c < j; c++) v -= G[j * n + c] * G[j * n + c];
        if (!(v > 0.0)) return 1;
        double r = sqrt(v);
        G[j * n + j] = r;
        for (int i = j + 1; i < n; i++) {
            double w = G[i * n + j];
            for (int c = 0; c < j; c++) w -= G[i * n + c] * G[j * n + c];
            G[i * n + j] = w / r;
        }
        for (int c = j + 1; c < n; c++) G[j * n + c] = 0.0;
    }
    return 0;
}

/* x <- G^-1 x with G = Lg Lg^T */
static void small_solve(const double* Lg, int n, double* x) {
    for (int i = 0; i < n; i++) {
        double v = x[i];
        for (int c = 0; c < i; c++) v -= Lg[i * n + c] * x[c];
        x[i] = v / Lg[i * n + i];
    }
    for (int i = n - 1; i >= 0; i--) {
        double v = x[i];
        for (int c = i + 1; c < n; c++) v -= Lg[c * n + i] * x[c];
        x[i] = v / Lg[i * n + i];
    }
}

/* Stage k's dynamics on the augmented state of structured_qp: x~ = x, At = A_k, Bt = B_k; with input rates
 * x~_k = (x_k, u_{k-1}), At = [A_k 0; 0 0], Bt = [B_k; I] (row-major, n_aug = nx + nu) */
static void stage_matrices(const Level* L, int k, double* At, double* Bt) {
    int nx = L->d.nx, nu = L->d.nu, na = L->n_aug;
    memset(At, 0, sizeof(double) * (size_t)na * na);
    memset(Bt, 0, sizeof(double) * (size_t)na * nu);
    for (int i = 0; i < nx; i++) {
        for (int j = 0; j < nx; j++) At[i * na + j] = A_(k, i, j);
        for (int j = 0; j < nu; j++) Bt[i * nu + j] = B_(k, i, j);
    }
    if (na > nx)
        for (int j = 0; j < nu; j++) Bt[(nx + j) * nu + j] = 1.0;
}

/* The level QP in the horizon's structure, without forming H (structured levels, no input rates).
 *
 * H's u-block is the Hessian of sum_k |E_k x_{k+1}|^2 + |R x_N|^2 + phi h |u|^2 over x_{k+1} = A_k x_k +
 * B_k u_k from x_0 = 0 (the condensing eliminates exactly these states), so H^-1 b is the input of an
 * LQ problem, and a Riccati recursion factors it in O(N nx^3) (riccati_solve applies it in O(N nx^2)):
 *
 *     S_N = 2 Q_{N-1};  for k = N-1 .. 1:  G_k = 2 phi h I + B_k^T S_{k+1} B_k,  F_k = G_k^-1 B_k^T S_{k+1} A_k,
 *                                          S_k = 2 Q_{k-1} + A_k^T S_{k+1} A_k - (B_k^T S_{k+1} A_k)^T F_k;
 *     G_0 = 2 phi h I + B_0^T S_1 B_0,
 *
 * with Q_k = E_k^T E_k (+ R^T R at k = N-1). q and the terminal rows come from the free response
 * g_k = A_k g_{k-1} + c_k (g_0 = c_0) by adjoint recursions, q_k = 2 B_k^T lambda_k with lambda_k =
 * Q_k g_k - E_k^T e_k + A_{k+1}^T lambda_{k+1}, and the row of V_l: B_k^T (A_{N-1} .. A_{k+1})^T grad V_l:
 * the same H, q and rows as condense's, to rounding. Returns 1 when a G_k or the slacks' weights are
 * not positive definite (the caller then condenses). */
static int structured_qp(Level* L, const Step* s) {
    const Dims* d = &L->d;
    int N = d->N, nx = d->nx, nu = d->nu, nt = d->nt, m = N * nu, n = L->n;
    for (int j = 0; j < d->ns; j++)
        if (!(L->slack_w[j] > 0.0)) return 1;         /* the slacks' block of H must be definite */
    for (int k = 0; k < N; k++) {                     /* Q_k, E_k^T e_k */
        double* Q = L->Qs + (size_t)k * nx * nx;
        double* Ee = L->Ees + (size_t)k * nx;
        stage_gram(L, k, Q, Ee);
    }
    for (int k = 0; k < N; k++)                        /* the free response */
        for (int i = 0; i < nx; i++) {
            double v = L->c[k * nx + i];
            if (k > 0)
                for (int j = 0; j < nx; j++) v += A_(k, i, j) * L->g[(k - 1) * nx + j];
            L->g[k * nx + i] = v;
        }
    double* lam = L->sv;                               /* q by the adjoint recursion */
    double* nxt = L->xv;
    for (int k = N - 1; k >= 0; k--) {
        const double* Q = L->Qs + (size_t)k * nx * nx;
        for (int i = 0; i < nx; i++) {
            double v = -L->Ees[k * nx + i];
            for (int j = 0; j < nx; j++) v += Q[i * nx + j] * L->g[k * nx + j];
            if (k < N - 1)
                for (int j = 0; j < nx; j++) v += A_(k + 1, j, i) * lam[j];
            nxt[i] = v;
        }
        memcpy(lam, nxt, sizeof(double) * (size_t)nx);
        for (int j = 0; j < nu; j++) {
            double v = 0.0;
            for (int i = 0; i < nx; i++) v += B_(k, i, j) * lam[i];
            L->q[k * nu + j] = 2.0 * v;
        }
    }
    for (int j = m; j < n; j++) L->q[j] = 0.0;
    other_rows(L, s);
    if (L->nl) limit_bounds_lazy(L);
    for (int l = 0; l < nt; l++) {                     /* the terminal rows, by the adjoint of x_N */
        double* row = L->C + (size_t)l * n;
        double g0 = 0.0;
        for (int i = 0; i < nx; i++) {
            lam[i] = L->Gt[l * nx + i];
            g0 += lam[i] * L->g[(N - 1) * nx + i];
        }
        adjoint_row(L, N - 1, lam, nxt, row);
        L->bu[m + l] = L->ht[l] - g0;
        L->bl[m + l] = -INFINITY;
    }
    if (L->has_rates && s->has_prev)                  /* the first-step rate term's linear part */
        for (int i = 0; i < nu; i++) L->q[i] -= 2.0 * L->rate_w[i] / s->dt * s->u_prev[i];
    /* the Riccati factor, on the stages' augmented state (stage_matrices) */
    int na = L->n_aug;
    double *S = L->S, *S2 = L->S2, *SA = L->SA, *SB = L->SB;
    const double* QN = L->Qs + (size_t)(N - 1) * nx * nx;
    memset(S, 0, sizeof(double) * (size_t)na * na);
    for (int i = 0; i < nx; i++)
        for (int j = 0; j < nx; j++) S[i * na + j] = 2.0 * QN[i * nx + j];
    for (int k = N - 1; k >= 0; k--) {
        double *At = L->At + (size_t)k * na * na, *Bt = L->Bt + (size_t)k * na * nu;
        stage_matrices(L, k, At, Bt);
        for (int i = 0; i < na; i++)                   /* SB = S Bt */
            for (int j = 0; j < nu; j++) {
                double v = 0.0;
                for (int c = 0; c < na; c++) v += S[i * na + c] * Bt[c * nu + j];
                SB[i * nu + j] = v;
            }
        double* G = L->Lg + (size_t)k * nu * nu;       /* G_k = R_k + Bt^T S Bt */
        for (int i = 0; i < nu; i++)
            for (int j = 0; j < nu; j++) {
                double v = 0.0;
                if (i == j) {
                    v = 2.0 * d->phi_h;
                    if (L->has_rates && k > 0) v += 2.0 * L->rate_w[i] / d->h;
                    if (L->has_rates && k == 0 && s->has_prev) v += 2.0 * L->rate_w[i] / s->dt;
                }
                for (int c = 0; c < na; c++) v += Bt[c * nu + i] * SB[c * nu + j];
                G[i * nu + j] = v;
            }
        if (small_cholesky(G, nu)) return 1;
        if (k == 0) break;
        for (int i = 0; i < na; i++)                   /* SA = S At */
            for (int j = 0; j < na; j++) {
                double v = 0.0;
                for (int c = 0; c < na; c++) v += S[i * na + c] * At[c * na + j];
                SA[i * na + j] = v;
            }
        double *F = L->F + (size_t)k * nu * na, *Gx = L->Gx;   /* Gx = M_k^T + Bt^T S At, F_k = G_k^-1 Gx */
        for (int i = 0; i < nu; i++)
            for (int j = 0; j < na; j++) {
                double v = 0.0;
                for (int c = 0; c < na; c++) v += Bt[c * nu + i] * SA[c * na + j];
                if (L->has_rates && j == nx + i) v -= 2.0 * L->rate_w[i] / d->h;   /* M_k = [0; -2 W / h] */
                Gx[i * na + j] = v;
            }
        if (nu > 64) return 1;
        for (int j = 0; j < na; j++) {
            double col[64];
            for (int i = 0; i < nu; i++) col[i] = Gx[i * na + j];
            small_solve(G, nu, col);
            for (int i = 0; i < nu; i++) F[i * na + j] = col[i];
        }
        const double* Q = L->Qs + (size_t)(k - 1) * nx * nx;   /* S_k = Qt_k + At^T S At - Gx^T F */
        for (int i = 0; i < na; i++)
            for (int j = 0; j < na; j++) {
                double v = 0.0;
                if (i < nx && j < nx) v = 2.0 * Q[i * nx + j];
                else if (i == j && L->has_rates) v = 2.0 * L->rate_w[i - nx] / d->h;   /* Qt_k: 2 W / h on u_{k-1} */
                for (int c = 0; c < na; c++) v += At[c * na + i] * SA[c * na + j];
                for (int c = 0; c < nu; c++) v -= Gx[c * na + i] * F[c * na + j];
                S2[i * na + j] = v;
            }
        for (int i = 0; i < na; i++)                   /* symmetric, as it is in exact arithmetic */
            for (int j = 0; j < na; j++) S[i * na + j] = 0.5 * (S2[i * na + j] + S2[j * na + i]);
    }
    return 0;
}

/* y <- H^-1 b (structured_qp's factor and stage matrices; b and y of n entries, the slacks' block diagonal) */
static void riccati_solve(Level* L, const double* b, double* y) {
    const Dims* d = &L->d;
    int N = d->N, nu = d->nu, m = N * nu, na = L->n_aug;
    double *sv = L->sv, *xv = L->xv, *t = L->tk;
    memset(sv, 0, sizeof(double) * (size_t)na);
    for (int k = N - 1; k >= 0; k--) {                 /* t_k = b_k + Bt^T s, s <- At^T s - F_k^T t_k */
        const double *At = L->At + (size_t)k * na * na, *Bt = L->Bt + (size_t)k * na * nu;
        double* tk = t + (size_t)k * nu;
        for (int j = 0; j < nu; j++) {
            double v = b[k * nu + j];
            for (int i = 0; i < na; i++) v += Bt[i * nu + j] * sv[i];
            tk[j] = v;
        }
        if (k == 0) break;
        const double* F = L->F + (size_t)k * nu * na;
        for (int i = 0; i < na; i++) {
            double v = 0.0;
            for (int j = 0; j < na; j++) v += At[j * na + i] * sv[j];
            for (int j = 0; j < nu; j++) v -= F[j * na + i] * tk[j];
            xv[i] = v;
        }
        memcpy(sv, xv, sizeof(double) * (size_t)na);
    }
    memset(xv, 0, sizeof(double) * (size_t)na);        /* forward: u_k = G_k^-1 t_k - F_k x_k from x_0 = 0 */
    for (int k = 0; k < N; k++) {
        double* u = y + (size_t)k * nu;
        memcpy(u, t + (size_t)k * nu, sizeof(double) * (size_t)nu);
        small_solve(L->Lg + (size_t)k * nu * nu, nu, u);
        if (k > 0) {
            const double* F = L->F + (size_t)k * nu * na;
            for (int j = 0; j < nu; j++) {
                double v = 0.0;
                for (int i = 0; i < na; i++) v += F[j * na + i] * xv[i];
                u[j] -= v;
            }
        }
        if (k == N - 1) break;
        const double *At = L->At + (size_t)k * na * na, *Bt = L->Bt + (size_t)k * na * nu;
        for (int i = 0; i < na; i++) {                 /* x_{k+1} = At x_k + Bt u_k (x_0 = 0) */
            double v = 0.0;
            if (k > 0)
                for (int j = 0; j < na; j++) v += At[i * na + j] * xv[j];
            for (int j = 0; j < nu; j++) v += Bt[i * nu + j] * u[j];
            sv[i] = v;
        }
        memcpy(xv, sv, sizeof(double) * (size_t)na);
    }
    for (int j = 0; j < d->ns; j++) y[m + j] = b[m + j] / (2.0 * L->slack_w[j]);
}

/* the linearization and the dense QP of it */
static int build_qp(Level* L, const Step* s, const double* X, const double* U, const double* mu) {
    if (linearize(L, s, X, U, mu)) return 1;
    condense(L, s);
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

/* DAQP on the whole QP: min 1/2 z^T H z + q^T z, bl <= (u, C z) <= bu, into z and lam (DAQP's exit flag) */
static int qp_whole(Level* L) {
    int n = L->n, m = L->d.N * L->d.nu;
    DAQPProblem qp = {n, m + L->nr, m, L->H, L->q, L->C, L->bu, L->bl, L->sense};
    DAQPSettings settings;
    daqp_default_settings(&settings);
    settings.primal_tol = L->d.primal_tol;
    memset(L->sense, 0, sizeof(int) * (size_t)(m + L->nr));
    DAQPResult res;
    res.x = L->z;
    res.lam = L->lam;
    daqp_quadprog(&res, &qp, &settings);
    L->whole_solves++;
    return res.exitflag;
}

/* H = U^T U with U upper triangular, row-major, in L->Uf; right-looking, so that the trailing updates
   are row-wise axpys. Returns 1 when H is not positive definite. */
static int cholesky(Level* L) {
    int n = L->n;
    double* U = L->Uf;
    for (int i = 0; i < n; i++) memcpy(U + (size_t)i * n + i, L->H + (size_t)i * n + i, sizeof(double) * (size_t)(n - i));
    for (int j = 0; j < n; j++) {
        double* uj = U + (size_t)j * n;
        if (!(uj[j] > 0.0)) return 1;
        double r = sqrt(uj[j]);
        uj[j] = r;
        for (int i = j + 1; i < n; i++) uj[i] /= r;
        for (int i = j + 1; i < n; i++) {
            double a = uj[i];
            if (a == 0.0) continue;
            double* ui = U + (size_t)i * n;
            for (int c = i; c < n; c++) ui[c] -= a * uj[c];
        }
    }
    return 0;
}

/* t <- U^-T t, where t is zero before index s0 */
static void solve_Ut(const double* U, int n, double* t, int s0) {
    for (int j = s0; j < n; j++) {
        const double* uj = U + (size_t)j * n;
        double v = t[j] / uj[j];
        t[j] = v;
        if (v == 0.0) continue;
        for (int i = j + 1; i < n; i++) t[i] -= v * uj[i];
    }
}

/* x <- U^-1 x */
static void solve_U(const double* U, int n, double* x) {
    for (int i = n - 1; i >= 0; i--) {
        const double* ui = U + (size_t)i * n;
        double v = x[i];
        for (int c = i + 1; c < n; c++) v -= ui[c] * x[c];
        x[i] = v / ui[i];
    }
}

/* a_s^T z of the QP's constraint s (s < N nu: the bound on z_s; else the row s - N nu of C) */
static double row_value(const Level* L, int s, const double* z) {
    int m = L->d.N * L->d.nu, n = L->n;
    if (s < m) return z[s];
    const double* row = L->C + (size_t)(s - m) * n;
    double v = 0.0;
    for (int i = 0; i < n; i++) v += row[i] * z[i];
    return v;
}

/* a member of the working set whose column is left with at most GRAM_DEPENDENT of its squared length
 * once its projections on the members before it are taken out depends on them (qp_on_rows'
 * Householder QR, gram_factor): it adds no direction, only its bounds. GRAM_DEPENDENT_RETRY: the
 * structured path's second factor, where the first one's answer failed ws_kkt_holds */
#define GRAM_DEPENDENT 1e-12
#define GRAM_DEPENDENT_RETRY 1e-8

/* The working set's shared steps (qp_on_rows, qp_on_rows_structured). ws_start: the terminal, hard and
 * soft rows with a finite bound but the barrier rows; returns their number. */
static int ws_start(Level* L) {
    int m = L->d.N * L->d.nu, always = L->d.nt + L->d.nh + L->d.ns, k = 0;
    int bar0 = m + L->d.nt, bar1 = bar0 + L->n_bar;
    memset(L->ws_in, 0, sizeof(int) * (size_t)(m + L->nr));
    for (int s = m; s < m + always; s++)
        if ((s < bar0 || s >= bar1) && (isfinite(L->bl[s]) || isfinite(L->bu[s]))) { L->ws[k++] = s; L->ws_in[s] = 1; }
    return k;
}

/* the LDP's bounds less a_s^T z_u, H = I, f = 0, in nv <= k variables (its k rows R^T, nv wide, are the
 * caller's), solved by DAQP into ld_v and ld_lam; DAQP's exit flag */
static int ws_solve_ldp(Level* L, int nv, int k) {
    for (int j = 0; j < nv; j++) {
        double* hrow = L->ld_H + (size_t)j * nv;
        for (int i = 0; i < nv; i++) hrow[i] = i == j ? 1.0 : 0.0;
        L->ld_f[j] = 0.0;
    }
    for (int j = 0; j < k; j++) {
        int s = L->ws[j];
        double d = row_value(L, s, L->zu);
        L->ld_bu[j] = L->bu[s] - d;
        L->ld_bl[j] = L->bl[s] - d;
        L->ld_sense[j] = 0;
    }
    DAQPProblem ldp = {nv, k, 0, L->ld_H, L->ld_f, L->ld_A, L->ld_bu, L->ld_bl, L->ld_sense};
    DAQPSettings settings;
    daqp_default_settings(&settings);
    settings.primal_tol = L->d.primal_tol;
    DAQPResult res;
    res.x = L->ld_v;
    res.lam = L->ld_lam;
    daqp_quadprog(&res, &ldp, &settings);
    return res.exitflag;
}

/* the constraints outside the set that L->z breaks by more than DAQP's primal tolerance join it:
 * returns how many joined (0: z is the whole QP's optimum, and its multipliers are set), or -1 when
 * the set would pass its cap */
static int ws_extend(Level* L, int* k) {
    int n = L->n, m = L->d.N * L->d.nu, total = m + L->nr, always = L->d.nt + L->d.nh + L->d.ns;
    int cap = always + n < L->k_max ? always + n : L->k_max;
    double tol = L->d.primal_tol;
    int added = 0;
    int lim0 = m + L->d.nt + L->d.nh + L->d.ns, lim1 = lim0 + L->d.N * L->nl;
    if (L->lim_lazy) limit_rollout(L, L->z);
    for (int s = 0; s < total; s++) {
        if (L->ws_in[s]) continue;
        int lazy = L->lim_lazy && s >= lim0 && s < lim1 && !L->lim_formed[s - lim0];
        double v = lazy ? limit_value(L, s - lim0) : row_value(L, s, L->z);
        if (v > L->bu[s] + tol || v < L->bl[s] - tol || isnan(v)) {
            if (*k >= cap) return -1;
            if (lazy) limit_row_form(L, s - lim0);
            L->ws[(*k)++] = s;
            L->ws_in[s] = 1;
            added++;
        }
    }
    if (!added) {
        memset(L->lam, 0, sizeof(double) * (size_t)total);
        for (int j = 0; j < *k; j++) L->lam[L->ws[j]] = L->ld_lam[j];
        L->rows_solves++;
    }
    return added;
}

/* The working set's answer when a member depends on others. A member only nearly dependent on the
 * others may be taken as dependent (its bounds then hold on its coordinates on them, not on itself:
 * 1.4e-8 beyond u >= -6 on the cart-arm with u_max = 6), and on the structured path, whose factor of
 * the Gram matrix squares the rows' condition, a member whose dependence on the others is exact may
 * come out of gram_factor with a pivot of rounding (d about 1e-9 G_jj on the Panda beyond its joint
 * limits), which makes the least-distance problem another QP's. Such an answer breaks the KKT
 * conditions of the QP on the working set by far more than rounding (tests/test_native_sqp.py):
 * stationarity, g + A_s^T lam = 0 with g = H z + q, to WS_KKT_TOL of its largest term, and each
 * member's bounds at z to 10 primal_tol (1 + |bound|). g is given (qp_on_rows, with g_scale the
 * largest |q_i| + sum_c |H_ic z_c|, the scale of its rounding), or, with c (the multipliers of the nv
 * independent members, qp_on_rows_structured), it is A_K^T c (z = z_u + H^-1 A_K^T c). Returns 1 when
 * both hold. */
#define WS_KKT_TOL 1e-10
static int ws_kkt_holds(Level* L, int k, int nv, const double* c, const double* g, double g_scale) {
    int n = L->n, m = L->d.N * L->d.nu;
    double* r = L->wv;
    double scale = 0.0;
    if (c) {
        memset(r, 0, sizeof(double) * (size_t)n);
    } else {
        nv = 0;
        scale = g_scale;
        memcpy(r, g, sizeof(double) * (size_t)n);
    }
    for (int j = 0; j < nv + k; j++) {               /* c on the independent members, lam on every member */
        int s = j < nv ? L->ws[L->piv[j]] : L->ws[j - nv];
        double w = j < nv ? c[j] : L->ld_lam[j - nv];
        if (w == 0.0) continue;
        if (s < m) {
            r[s] += w;
            if (fabs(w) > scale) scale = fabs(w);
            continue;
        }
        const double* row = L->C + (size_t)(s - m) * n;
        for (int i = 0; i < n; i++) {
            r[i] += w * row[i];
            if (fabs(w * row[i]) > scale) scale = fabs(w * row[i]);
        }
    }
    for (int i = 0; i < n; i++)
        if (!(fabs(r[i]) <= WS_KKT_TOL * scale)) return 0;
    double tol = 10.0 * L->d.primal_tol;
    for (int j = 0; j < k; j++) {
        int s = L->ws[j];
        double v = row_value(L, s, L->z);
        if (v > L->bu[s] + tol * (1.0 + fabs(L->bu[s])) || v < L->bl[s] - tol * (1.0 + fabs(L->bl[s])))
            return 0;
    }
    return 1;
}

/* The QP of build_qp on a working set of its constraints: with H = U^T U and z_u = -H^-1 q,
 *
 *     z = z_u + U^-1 w:   1/2 z^T H z + q^T z = 1/2 |w|^2 + const,   a_s^T z = a_s^T z_u + (U^-T a_s)^T w,
 *
 * and with [U^-T a_s]_s = Q R (thin QR) and w = Q v the constraints of the working set are the least-
 * distance problem min 1/2 |v|^2, bl_s - a_s^T z_u <= (R^T v)_s <= bu_s - a_s^T z_u in as many variables
 * as independent rows (a member that depends on those before it keeps its bounds, with no variable of
 * its own), which DAQP solves in microseconds (the same constraints as functions of z, so the same
 * multipliers; lexmpc/qp/least_distance.py does this in numpy). The working set starts with the
 * terminal, hard and soft rows; an optimum that breaks an input bound or a rate row by more than DAQP's
 * primal tolerance adds them, and the QP is solved again. An optimum that breaks none is that of the
 * whole QP (constraints it meets do not move the optimum of a convex QP), exact on its active set as
 * DAQP's own. Against DAQP on the whole QP it saves the inverse of the Cholesky factor that DAQP's
 * simple bounds need. Returns DAQP's exit flag, or 0 when the whole QP must go to DAQP instead (H not
 * positive definite, a working set past its cap, a least-distance problem DAQP does not solve, an
 * answer with dependent members that fails ws_kkt_holds). */
static int qp_on_rows(Level* L) {
    int n = L->n, m = L->d.N * L->d.nu;
    if (cholesky(L)) return 0;
    const double* U = L->Uf;
    for (int i = 0; i < n; i++) L->zu[i] = L->q[i];
    solve_Ut(U, n, L->zu, 0);
    solve_U(U, n, L->zu);
    for (int i = 0; i < n; i++) L->zu[i] = -L->zu[i];
    int k = ws_start(L), formed = 0;
    double* beta = L->qb;
    double* diag = L->qb + L->k_max;
    for (int round = 0; round < 16; round++) {
        for (; formed < k; formed++) {               /* the new members' columns U^-T a_s */
            int s = L->ws[formed];
            double* t = L->Mt + (size_t)formed * n;
            if (s < m) {
                memset(t, 0, sizeof(double) * (size_t)n);
                t[s] = 1.0;
                solve_Ut(U, n, t, s);
            } else {
                memcpy(t, L->C + (size_t)(s - m) * n, sizeof(double) * (size_t)n);
                solve_Ut(U, n, t, 0);
            }
        }
        memcpy(L->Qw, L->Mt, sizeof(double) * (size_t)k * n);
        /* Householder QR of the columns, in place, skipping the columns that depend on those before them
           (what is left of |col|^2 below the pivot row at most GRAM_DEPENDENT |col|^2, as gram_factor):
           piv[j] is column j's pivot row, or -1; nv the number of independent columns */
        int nv = 0;
        for (int j = 0; j < k; j++) {
            double* x = L->Qw + (size_t)j * n;
            double full = 0.0, sq = 0.0;
            for (int i = 0; i < n; i++) full += L->Mt[(size_t)j * n + i] * L->Mt[(size_t)j * n + i];
            for (int i = nv; i < n; i++) sq += x[i] * x[i];
            if (!isfinite(sq)) return 0;
            beta[j] = 0.0;
            diag[j] = 0.0;
            L->piv[j] = -1;
            if (!(sq > GRAM_DEPENDENT * full) || nv >= n) continue;
            double norm = sqrt(sq);
            double alpha = x[nv] > 0.0 ? -norm : norm;
            beta[j] = 1.0 / (norm * (norm + fabs(x[nv])));
            x[nv] -= alpha;
            diag[j] = alpha;
            L->piv[j] = nv;
            for (int c = j + 1; c < k; c++) {
                double* col = L->Qw + (size_t)c * n;
                double dot = 0.0;
                for (int i = nv; i < n; i++) dot += x[i] * col[i];
                dot *= beta[j];
                for (int i = nv; i < n; i++) col[i] -= dot * x[i];
            }
            nv++;
        }
        for (int j = 0, p = 0; j < k; j++) {         /* the LDP's rows R^T, nv wide */
            double* row = L->ld_A + (size_t)j * nv;
            for (int i = 0; i < nv; i++)
                row[i] = i < p ? L->Qw[(size_t)j * n + i] : (i == p && L->piv[j] == p) ? diag[j] : 0.0;
            if (L->piv[j] >= 0) p++;
        }
        double* y = L->wv;
        memset(y, 0, sizeof(double) * (size_t)n);
        if (k > 0) {
            if (ws_solve_ldp(L, nv, k) != EXIT_OPTIMAL) return 0;
            memcpy(y, L->ld_v, sizeof(double) * (size_t)nv);
            for (int j = k - 1; j >= 0; j--) {       /* w = Q [v; 0] */
                int pj = L->piv[j];
                if (pj < 0) continue;
                const double* x = L->Qw + (size_t)j * n;
                double dot = 0.0;
                for (int i = pj; i < n; i++) dot += x[i] * y[i];
                dot *= beta[j];
                for (int i = pj; i < n; i++) y[i] -= dot * x[i];
            }
            solve_U(U, n, y);
        }
        for (int i = 0; i < n; i++) L->z[i] = L->zu[i] + y[i];
        if (nv < k) {                                 /* g = H z + q (into lam: free until ws_extend) */
            double* g = L->lam;
            double g_scale = 0.0;
            for (int i = 0; i < n; i++) {
                const double* hi = L->H + (size_t)i * n;
                double v = L->q[i], a = fabs(L->q[i]);
                for (int c = 0; c < n; c++) {
                    v += hi[c] * L->z[c];
                    a += fabs(hi[c] * L->z[c]);
                }
                g[i] = v;
                if (a > g_scale) g_scale = a;
            }
            if (!ws_kkt_holds(L, k, nv, NULL, g, g_scale)) return 0;
        }
        int added = ws_extend(L, &k);
        if (added < 0) return 0;
        if (!added) return EXIT_OPTIMAL;
    }
    return 0;
}

/* The working set's Gram matrix G = A_s H^-1 A_s^T (its lower triangle, row-major with stride ld) factored
 * in place, G = L L^T, skipping the rows that depend on those before them: row j's entries L[j][p] on
 * the p-th independent row (piv[p]) are G[j][piv p] less the earlier products, over L[piv p][p]; what is
 * left of its diagonal, d = G[j][j] - sum_p L[j][p]^2, makes it independent (L[j][r] = sqrt(d), the
 * r-th pivot) when d > dependent G[j][j] (GRAM_DEPENDENT first), and dependent otherwise (parallel
 * barrier and limit rows: its row of L has no entry of its own). Rows from `start` to k are factored onto the r
 * independent rows before them (the working set only grows: its earlier rows keep their factor).
 * Without dependent rows it is the Cholesky factor of small_cholesky, bit for bit. Returns the number
 * of independent rows, or -1 on a non-finite entry. */
static int gram_factor(double* G, int ld, int start, int k, int r, int* piv, double dependent) {
    for (int j = start; j < k; j++) {
        double* gj = G + (size_t)j * ld;
        double gjj = gj[j];
        for (int p = 0; p < r; p++) {                /* columns p < r <= j hold L[j][p]; p <= piv[p] */
            const double* gi = G + (size_t)piv[p] * ld;
            double w = gj[piv[p]];
            for (int c = 0; c < p; c++) w -= gj[c] * gi[c];
            gj[p] = w / gi[p];
        }
        double d = gjj;
        for (int p = 0; p < r; p++) d -= gj[p] * gj[p];
        if (!isfinite(d)) return -1;
        if (d > dependent * gjj) {
            gj[r] = sqrt(d);
            piv[r++] = j;
        }
        for (int c = r; c < ld; c++) gj[c] = 0.0;
    }
    return r;
}

/* qp_on_rows on structured_qp's factor, H never formed: z_u = -H^-1 q and the columns Y_s = H^-1 a_s
 * of the working set by riccati_solve, their Gram matrix A_s H^-1 A_s^T = R^T R (gram_factor), and the
 * same least-distance problem in as many variables as independent rows (its R is the QR's of
 * qp_on_rows up to the signs of its rows, which the problem does not see); z = z_u + Y R^-1 v. O(N) per
 * row of the set instead of qp_on_rows' O((N nu)^3). With dependent members the answer must pass
 * ws_kkt_holds; where it does not, the set is factored again from its first row with the looser
 * GRAM_DEPENDENT_RETRY (a pivot of rounding becomes a dependent member), and where that answer fails
 * too the QP goes whole. Returns DAQP's exit flag, or 0 when the whole QP must be formed and go to DAQP
 * (a Gram matrix with a non-finite entry, a working set past its cap, an LDP DAQP does not solve, an
 * answer that fails ws_kkt_holds twice). */
static int qp_on_rows_structured(Level* L) {
    int n = L->n, m = L->d.N * L->d.nu;
    riccati_solve(L, L->q, L->zu);
    for (int i = 0; i < n; i++) L->zu[i] = -L->zu[i];
    int k = ws_start(L), formed = 0, factored = 0, nv = 0;
    double dependent = GRAM_DEPENDENT;
    for (int round = 0; round < 16; round++) {
        for (; formed < k; formed++) {               /* the new members' columns H^-1 a_s */
            int s = L->ws[formed];
            double* a = L->wv;
            if (s < m) {
                memset(a, 0, sizeof(double) * (size_t)n);
                a[s] = 1.0;
            } else {
                memcpy(a, L->C + (size_t)(s - m) * n, sizeof(double) * (size_t)n);
            }
            riccati_solve(L, a, L->Mt + (size_t)formed * n);
        }
        double* G = L->gram;                          /* A_s H^-1 A_s^T (its lower triangle) = L L^T, R = L^T */
        int ld = L->k_max;
        for (int i = factored; i < k; i++)            /* the new members' rows */
            for (int j = 0; j <= i; j++) G[(size_t)i * ld + j] = row_value(L, L->ws[j], L->Mt + (size_t)i * n);
        nv = gram_factor(G, ld, factored, k, nv, L->piv, dependent);
        factored = k;
        if (nv < 0) return 0;
        for (int j = 0; j < k; j++)                   /* the LDP's rows R^T = L, nv wide */
            memcpy(L->ld_A + (size_t)j * nv, G + (size_t)j * ld, sizeof(double) * (size_t)nv);
        for (int i = 0; i < n; i++) L->z[i] = L->zu[i];
        if (k > 0) {
            if (ws_solve_ldp(L, nv, k) != EXIT_OPTIMAL) return 0;
            double* c = L->qb;                        /* c = L_KK^-T v on the independent rows, z = z_u + Y c */
            for (int p = nv - 1; p >= 0; p--) {
                double v = L->ld_v[p];
                for (int q = p + 1; q < nv; q++) v -= G[(size_t)L->piv[q] * ld + p] * c[q];
                c[p] = v / G[(size_t)L->piv[p] * ld + p];
            }
            for (int p = 0; p < nv; p++) {
                const double* y = L->Mt + (size_t)L->piv[p] * n;
                for (int i = 0; i < n; i++) L->z[i] += c[p] * y[i];
            }
            if (nv < k && !ws_kkt_holds(L, k, nv, c, NULL, 0.0)) {
                if (dependent > GRAM_DEPENDENT) return 0;
                dependent = GRAM_DEPENDENT_RETRY;     /* the factor again, from its first row */
                factored = nv = 0;
                round--;
                continue;
            }
        }
        int added = ws_extend(L, &k);
        if (added < 0) return 0;
        if (!added) return EXIT_OPTIMAL;
    }
    return 0;
}

/* A QP alone, for tests (tests/test_native_sqp.py): n variables, the first m of them bounded, nr rows of
 * which the first `always` start the working set; lexmpc_qp_solve solves it on a working set (whole = 0;
 * returns 0 where that leaves the QP to DAQP on the whole) or with DAQP on the whole (whole = 1). Free
 * with lexmpc_sqp_free. */
void* lexmpc_qp_new(int n, int m, int nr, int always, double primal_tol) {
    Level* L = calloc(1, sizeof(Level));
    if (!L) return NULL;
    L->d.N = 1; L->d.nu = m; L->d.nt = always; L->d.primal_tol = primal_tol;
    L->n = n; L->nr = nr; L->k_max = nr + n + 1;
    size_t nn = (size_t)n, tot = (size_t)(m + nr), km = (size_t)L->k_max;
    L->H = dalloc(nn * nn); L->q = dalloc(nn); L->C = dalloc((size_t)nr * nn); L->bl = dalloc(tot);
    L->bu = dalloc(tot); L->z = dalloc(nn); L->lam = dalloc(tot + nn); L->sense = ialloc(tot);
    L->ws = ialloc(km); L->ws_in = ialloc(tot); L->Uf = dalloc(nn * nn); L->zu = dalloc(nn);
    L->Mt = dalloc(km * nn); L->Qw = dalloc(km * nn); L->qb = dalloc(2 * km); L->ld_A = dalloc(km * km);
    L->ld_H = dalloc(km * km); L->ld_f = dalloc(km); L->ld_bu = dalloc(km); L->ld_bl = dalloc(km);
    L->ld_v = dalloc(km); L->ld_lam = dalloc(km); L->wv = dalloc(nn); L->ld_sense = ialloc(km);
    L->piv = ialloc(km);
    if (!(L->H && L->q && L->C && L->bl && L->bu && L->z && L->lam && L->sense && L->ws && L->ws_in && L->Uf
          && L->zu && L->Mt && L->Qw && L->qb && L->ld_A && L->ld_H && L->ld_f && L->ld_bu && L->ld_bl && L->ld_v
          && L->ld_lam && L->wv && L->ld_sense && L->piv)) {
        lexmpc_sqp_free(L);
        return NULL;
    }
    return L;
}

int lexmpc_qp_solve(void* handle, const double* H, const double* q, const double* C, const double* bl,
                    const double* bu, int whole, double* z, double* lam) {
    Level* L = handle;
    int n = L->n, tot = L->d.nu + L->nr;
    memcpy(L->H, H, sizeof(double) * (size_t)n * n);
    memcpy(L->q, q, sizeof(double) * (size_t)n);
    memcpy(L->C, C, sizeof(double) * (size_t)L->nr * n);
    memcpy(L->bl, bl, sizeof(double) * (size_t)tot);
    memcpy(L->bu, bu, sizeof(double) * (size_t)tot);
    int flag = whole ? qp_whole(L) : qp_on_rows(L);
    memcpy(z, L->z, sizeof(double) * (size_t)n);
    memcpy(lam, L->lam, sizeof(double) * (size_t)tot);
    return flag;
}

/* structured_qp's data and factor are finite */
static int finite_structured(const Level* L) {
    size_t n = (size_t)L->n, nb = (size_t)L->d.N * L->d.nu + L->nr, N = (size_t)L->d.N;
    size_t nx = (size_t)L->d.nx, nu = (size_t)L->d.nu;
    for (size_t i = 0; i < n; i++) if (!isfinite(L->q[i])) return 0;
    for (size_t i = 0; i < (size_t)L->nr * n; i++) if (!isfinite(L->C[i])) return 0;
    for (size_t i = 0; i < nb; i++) if (isnan(L->bl[i]) || isnan(L->bu[i])) return 0;
    for (size_t i = 0; i < N * nu * nx; i++) if (!isfinite(L->F[i])) return 0;
    for (size_t i = 0; i < N * nu * nu; i++) if (!isfinite(L->Lg[i])) return 0;
    return 1;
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
 * steps and merits (max_iter each), info = [status, iterations, DAQP exit flag, why a QP failed, the
 * shifted warm start taken],
 * times = [QP time, of which the linearization and condensing, of which DAQP; the line search [s]; the
 * restoration's alpha (-1: none needed); the QPs solved on a working set of rows, and on the whole; of
 * the first, those the structured path condensed for qp_on_rows].
 * tol (nt): the terminal bounds' relaxation; alphas: [count,
 * alpha_1 > alpha_2 > ...] of the restoration; alt: [has_alt, U_alt (N, nu), X_alt (N+1, nx)], the
 * shifted warm start, taken instead of (U, X) where it meets every constraint and costs less (info[4] = 1);
 * start_in: [has_start, U_s (N, nu), X_s (N+1, nx)], an iterate to go on from (a rescue, level.py),
 * the SQP's first iterate instead of the warm start.
 * A usable result that breaks a terminal bound is moved back towards the warm start (restore); U_iter
 * (N, nu) is the iterate before that move. Returns 0 (the outcome is in info). */
int lexmpc_sqp_solve(void* handle, const double* x0, const double* YD, const double* DYD, const double* Gh,
                     const double* hh, const double* Gs, const double* hs, const double* Vbar,
                     const double* rate_step, const double* tol, const double* alphas, const double* alt,
                     const double* start_in, double budget, double* U, double* X, double* mu, double* V,
                     double* steps, double* merits, int* info, double* times, double* U_iter) {
    Level* L = handle;
    const Dims* d = &L->d;
    int N = d->N, nx = d->nx, nu = d->nu, m = N * nu, nt = d->nt, n = L->n;
    /* rate_step = [has_prev, dt, u_prev (nu), has_box, lo_0 (nu), hi_0 (nu)] */
    Step s = {x0, YD, DYD, Gh, hh, Gs, hs, Vbar, rate_step + 2, rate_step + 3 + nu, rate_step + 3 + 2 * nu,
              rate_step[1], rate_step[0] != 0.0, rate_step[2 + nu] != 0.0};
    double start = now(), qp_time = 0.0, last = 0.0, t_build = 0.0, t_daqp = 0.0, t_search = 0.0;
    int status = ST_MAX_ITER, it = 0, exitflag = 0, why = WHY_NONE;
    double cost = 0.0, viol = 0.0;
    L->rows_solves = L->whole_solves = L->condensed_solves = 0;
    int have = !merit_parts(L, &s, X, U, &cost, &viol);
    L->lv_warm = L->lv_last;
    /* the shifted warm start instead where it meets every constraint and costs less (alt[0] = 1) */
    info[4] = 0;
    if (alt[0] != 0.0) {
        const double *Ua = alt + 1, *Xa = alt + 1 + m;
        double c_alt = 0.0, v_alt = 0.0;
        if (!merit_parts(L, &s, Xa, Ua, &c_alt, &v_alt) && shift_feasible(L, &s, Ua) && have && c_alt < cost) {
            memcpy(U, Ua, sizeof(double) * (size_t)m);
            memcpy(X, Xa, sizeof(double) * (size_t)(N + 1) * nx);
            cost = c_alt;
            viol = v_alt;
            info[4] = 1;
        }
    }
    memcpy(L->U0, U, sizeof(double) * (size_t)m);
    memcpy(L->X0, X, sizeof(double) * (size_t)(N + 1) * nx);
    /* an iterate to go on from (start_in[0] = 1; level.py's rescue: this step's own SQP iterate, which
       met the QP's constraints as every iterate does), the warm start staying the restoration's
       anchor (U0, X0) */
    if (start_in[0] != 0.0 && have) {
        const double *Us = start_in + 1, *Xs = start_in + 1 + m;
        double c_s = 0.0, v_s = 0.0;
        if (!merit_parts(L, &s, Xs, Us, &c_s, &v_s)) {
            memcpy(U, Us, sizeof(double) * (size_t)m);
            memcpy(X, Xs, sizeof(double) * (size_t)(N + 1) * nx);
            cost = c_s;
            viol = v_s;
        }
    }
    for (it = 1; it <= d->max_iter; it++) {
        double t_it = now();
        if (budget >= 0.0 && it > 1 && (t_it - start) + last > budget) {
            status = ST_DEADLINE;
            it -= 1;
            break;
        }
        double t_qp = now();
        /* the QP: in the horizon's structure (structured levels), or condensed into the dense H */
        int dense = !L->structured, fail;
        if (dense) fail = !have || build_qp(L, &s, X, U, mu);
        else {
            fail = !have || linearize(L, &s, X, U, mu);
            if (!fail && (structured_qp(L, &s) || !finite_structured(L))) {
                dense = 1;
                condense(L, &s);
            }
        }
        if (fail) why = WHY_MODEL;
        else if (dense && !finite_data(L)) { fail = 1; why = WHY_BAD_DATA; }
        double t_solve = now();
        t_build += t_solve - t_qp;
        if (!fail) {
            exitflag = dense ? qp_on_rows(L) : qp_on_rows_structured(L);
            if (exitflag == 0 && !dense) {           /* condensed: qp_on_rows, then DAQP on the whole */
                condense(L, &s);
                if (!finite_data(L)) { fail = 1; why = WHY_BAD_DATA; }
                else {
                    /* the Riccati path's Gram factor squares the rows' condition; qp_on_rows' QR of
                       U^-T a_s does not, and answers most of the sets whose Gram answer failed
                       ws_kkt_holds (tests/test_native_sqp.py) at a fraction of DAQP's whole QP */
                    exitflag = qp_on_rows(L);
                    if (exitflag != 0) L->condensed_solves++;
                }
            }
            if (!fail && exitflag == 0) exitflag = qp_whole(L);
            if (fail) {}
            else if (exitflag != EXIT_OPTIMAL) { fail = 1; why = WHY_DAQP; }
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
    memcpy(U_iter, U, sizeof(double) * (size_t)m);     /* the iterate, before the restoration */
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
    times[5] = L->rows_solves;
    times[6] = L->whole_solves;
    times[7] = L->condensed_solves;
    return 0;
}
