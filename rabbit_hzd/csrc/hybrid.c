/*
 * Event-detecting RK4 integrator for one stance phase of RABBIT.
 *
 * Compiled into the same shared library as two CasADi-generated functions:
 *
 *   rh_field(x[NX], p[np], w[nw]) -> (xdot[NX], u[4], lam[2], mon[3], u_cmd[4], obs[20])
 *   rh_monitor(x[NX], p[np])      -> (mon[3])
 * x is the robot's state (NXP = 14), followed by the four applied motor torques for a plant
 * with an actuator lag (NX = 18).
 *
 * with mon = [g, dg, ahead]: swing-foot height above the stance foot, its rate,
 * and the swing foot's horizontal position relative to the stance foot, and
 * obs = [y, dy, v, ydd, d] (4 each): the law's outputs, their rates, its virtual
 * input, the plant's output acceleration under the applied torque and the
 * linearization defect d = W (v - ydd) in the law's loss metric W (the identity
 * unless the law sets one; zeros for a law without outputs).  The loss ||d||^2 is
 * integrated over each call (trapezoid rule on the accepted steps).
 *
 * rh_integrate advances the state with classical fixed-step RK4 (method 0; the
 * last step shortened to land on t_end), adaptive Dormand-Prince 5(4)
 * (method 1; local extrapolation, mixed absolute/relative error control) or adaptive
 * Dormand-Prince 8(5,3) (method 2; the same control on the combined 5th/3rd-order estimate),
 * until t_end, a guard crossing (g from > 0 to <= 0,
 * also inside a step: a grazing dip seen by the cubic Hermite interpolant of g
 * is confirmed on the integrator's own partial step) or a failure.  A crossing
 * is located by Illinois regula falsi on tau -> g(RK4(x_k, tau)), the integrator's
 * own solution, to the time tolerance lim[LIM_EVENT_TIME_TOL].
 *
 * Written for this package; the only dependency is the generated code.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef long long int rh_int;

int rh_field(const double **arg, double **res, rh_int *iw, double *w, int mem);
int rh_field_work(rh_int *sz_arg, rh_int *sz_res, rh_int *sz_iw, rh_int *sz_w);
int rh_monitor(const double **arg, double **res, rh_int *iw, double *w, int mem);
int rh_monitor_work(rh_int *sz_arg, rh_int *sz_res, rh_int *sz_iw, rh_int *sz_w);

/* Array layouts (NX, NREC, NOBS, NOBS_OUT, the LIM_*, INFO_* and OBS_* indices) are generated
   from the Python layout (stance_field.c_layout_header(): LIMIT_FIELDS, INFO_FIELDS,
   OBS_LAYOUT), the one source of truth, and written next to the generated code. */
#include "rh_layout.h"

enum {
    RH_END = 0,          /* reached t_end */
    RH_IMPACT = 1,       /* guard crossed with the swing foot ahead */
    RH_NONFINITE = 2,
    RH_HIP_LOW = 3,
    RH_TORSO = 4,
    RH_PULL = 5,         /* stance normal force not positive */
    RH_SLIP = 6,         /* stance force outside the friction cone */
    RH_SCUFF = 7,        /* guard crossed with the swing foot behind */
    RH_FIELD_ERROR = 8,
    RH_ALLOC = 9,
    RH_BAD_TORQUE = 10,  /* controller produced a non-finite torque (singular decoupling) */
    RH_STEP_TOO_SMALL = 11, /* adaptive step size underflow */
    RH_REC_FULL = 12,    /* recording buffer full: call again from the returned (t, x) */
    RH_DIVERGED = 13,    /* commanded torque beyond any physical bound: the integration diverged */
    RH_QP_FAILED = 14,   /* a sampled QP law (sampled.c) failed a solve with its strict option */
    RH_SAMPLE_FAILED = 15 /* a compiled held correction (held.c) is undefined at its sample */
};

typedef struct {
    const double *p, *w;
    rh_int *iw;
    double *work;
    const double **arg;
    double **res;
    long n_eval;
    int method;          /* 0: RK4, 1: Dormand-Prince 5(4), 2: Dormand-Prince 8(5,3) */
    double rtol, atol;
    int bad_torque;      /* set when any stage saw a non-finite commanded torque */
} rh_ctx;

typedef struct {
    double f[NX], u[4], lam[2], mon[3], ucmd[4], obs[NOBS];
} rh_eval;

/* Use of the friction cone |lam_x|/(mu lam_y) of an evaluation (1e6 when lam_y <= 0). */
static double friction_use(const rh_eval *e, double mu) {
    return e->lam[1] > 0 ? fabs(e->lam[0]) / (mu * e->lam[1]) : 1e6;
}

/* Linearization loss ||W (v - ydd)||^2 of an evaluation (the defect is obs[16:20]). */
static double loss_of(const rh_eval *e) {
    double s = 0.0, d;
    int i;
    for (i = 0; i < 4; i++) { d = e->obs[16 + i]; s += d * d; }
    return s;
}

static int all_finite(const double *v, int n) {
    int i;
    for (i = 0; i < n; i++) if (!isfinite(v[i])) return 0;
    return 1;
}

static int field(rh_ctx *c, const double *x, rh_eval *e) {
    c->arg[0] = x; c->arg[1] = c->p; c->arg[2] = c->w;
    c->res[0] = e->f; c->res[1] = e->u; c->res[2] = e->lam; c->res[3] = e->mon; c->res[4] = e->ucmd;
    c->res[5] = e->obs;
    c->n_eval++;
    if (rh_field(c->arg, c->res, c->iw, c->work, 0)) return 1;
    /* saturation would turn a NaN command into a finite torque: catch it at every stage */
    if (!all_finite(e->ucmd, 4)) c->bad_torque = 1;
    return 0;
}

static int monitor(rh_ctx *c, const double *x, double *mon) {
    c->arg[0] = x; c->arg[1] = c->p; c->res[0] = mon;
    return rh_monitor(c->arg, c->res, c->iw, c->work, 0);
}

/* One RK4 step of length h from x with k1 = f(x) given; result in xo. */
static int rk4(rh_ctx *c, const double *x, const double *k1, double h, double *xo) {
    double xs[NX], acc[NX];
    rh_eval e;
    int i;
    for (i = 0; i < NX; i++) { xs[i] = x[i] + 0.5 * h * k1[i]; acc[i] = k1[i]; }
    if (field(c, xs, &e)) return 1;
    for (i = 0; i < NX; i++) { xs[i] = x[i] + 0.5 * h * e.f[i]; acc[i] += 2.0 * e.f[i]; }
    if (field(c, xs, &e)) return 1;
    for (i = 0; i < NX; i++) { xs[i] = x[i] + h * e.f[i]; acc[i] += 2.0 * e.f[i]; }
    if (field(c, xs, &e)) return 1;
    for (i = 0; i < NX; i++) xo[i] = x[i] + h / 6.0 * (acc[i] + e.f[i]);
    return 0;
}

/* Dormand-Prince 5(4) coefficients (Dormand & Prince 1980) */
static const double DP_A[5][5] = {
    {1.0 / 5, 0, 0, 0, 0},
    {3.0 / 40, 9.0 / 40, 0, 0, 0},
    {44.0 / 45, -56.0 / 15, 32.0 / 9, 0, 0},
    {19372.0 / 6561, -25360.0 / 2187, 64448.0 / 6561, -212.0 / 729, 0},
    {9017.0 / 3168, -355.0 / 33, 46732.0 / 5247, 49.0 / 176, -5103.0 / 18656},
};
static const double DP_B[6] = {35.0 / 384, 0, 500.0 / 1113, 125.0 / 192, -2187.0 / 6784, 11.0 / 84};
/* b5 - b4 (error weights), the 7th entry multiplies f(x1) */
static const double DP_E[7] = {71.0 / 57600, 0, -71.0 / 16695, 71.0 / 1920, -17253.0 / 339200,
                               22.0 / 525, -1.0 / 40};

/* One step of an explicit Runge-Kutta method with ns stages, length h, from x with
 * k1 = f(x) given: the stage derivatives in K[0..ns-1], the solution in xo.  The row of stage
 * s (1 <= s < ns) in the coefficient table A (row stride lda) is s - a_shift. */
static int erk_step(rh_ctx *c, const double *x, const double *k1, double h, double *xo,
                    double K[13][NX], int ns, const double *A, int lda, int a_shift, const double *B) {
    double xs[NX];
    rh_eval e;
    int i, s, j;
    memcpy(K[0], k1, sizeof(double) * NX);
    for (s = 1; s < ns; s++) {
        const double *a = A + (s - a_shift) * lda;
        for (i = 0; i < NX; i++) {
            double acc = 0.0;
            for (j = 0; j < s; j++) acc += a[j] * K[j][i];
            xs[i] = x[i] + h * acc;
        }
        if (field(c, xs, &e)) return 1;
        memcpy(K[s], e.f, sizeof(double) * NX);
    }
    for (i = 0; i < NX; i++) {
        double acc = 0.0;
        for (j = 0; j < ns; j++) acc += B[j] * K[j][i];
        xo[i] = x[i] + h * acc;
    }
    return 0;
}

/* One Dormand-Prince 5(4) step: the 5th-order solution in xo, the 6 stages in K. */
static int dopri5(rh_ctx *c, const double *x, const double *k1, double h, double *xo, double K[13][NX]) {
    return erk_step(c, x, k1, h, xo, K, 6, &DP_A[0][0], 5, 1, DP_B);
}

/* Scaled RMS norm of the embedded error estimate; k7 = f(x1). */
static double dopri5_error(const rh_ctx *c, const double *x, const double *x1, double K[13][NX],
                           const double *k7, double h) {
    double sum = 0.0;
    int i, j;
    for (i = 0; i < NX; i++) {
        double e = DP_E[6] * k7[i], sc;
        for (j = 0; j < 6; j++) e += DP_E[j] * K[j][i];
        e *= h;
        sc = c->atol + c->rtol * fmax(fabs(x[i]), fabs(x1[i]));
        sum += (e / sc) * (e / sc);
    }
    return sqrt(sum / NX);
}

/* Dormand-Prince 8(5,3) (Hairer, Norsett & Wanner, Solving ODEs I, sec. II.10; the published
 * coefficients, as tabulated in scipy.integrate._ivp.dop853_coefficients; a test compares them).
 * D8_C (the nodes, the row sums of D8_A) is not needed by the autonomous field; kept for the check. */
static const double D8_C[12] = {0.0, 0.05260015195876773, 0.0789002279381516, 0.1183503419072274, 0.2816496580927726, 0.3333333333333333, 0.25, 0.3076923076923077, 0.6512820512820513, 0.6, 0.8571428571428571, 1.0};
static const double D8_A[12][12] = {
    {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.05260015195876773, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.0197250569845379, 0.0591751709536137, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.02958758547680685, 0.0, 0.08876275643042054, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.2413651341592667, 0.0, -0.8845494793282861, 0.924834003261792, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.037037037037037035, 0.0, 0.0, 0.17082860872947386, 0.12546768756682242, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.037109375, 0.0, 0.0, 0.17025221101954405, 0.06021653898045596, -0.017578125, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.03709200011850479, 0.0, 0.0, 0.17038392571223998, 0.10726203044637328, -0.015319437748624402, 0.008273789163814023, 0.0, 0.0, 0.0, 0.0, 0.0},
    {0.6241109587160757, 0.0, 0.0, -3.3608926294469414, -0.868219346841726, 27.59209969944671, 20.154067550477894, -43.48988418106996, 0.0, 0.0, 0.0, 0.0},
    {0.47766253643826434, 0.0, 0.0, -2.4881146199716677, -0.590290826836843, 21.230051448181193, 15.279233632882423, -33.28821096898486, -0.020331201708508627, 0.0, 0.0, 0.0},
    {-0.9371424300859873, 0.0, 0.0, 5.186372428844064, 1.0914373489967295, -8.149787010746927, -18.52006565999696, 22.739487099350505, 2.4936055526796523, -3.0467644718982196, 0.0, 0.0},
    {2.273310147516538, 0.0, 0.0, -10.53449546673725, -2.0008720582248625, -17.9589318631188, 27.94888452941996, -2.8589982771350235, -8.87285693353063, 12.360567175794303, 0.6433927460157636, 0.0},
};
static const double D8_B[12] = {0.054293734116568765, 0.0, 0.0, 0.0, 0.0, 4.450312892752409, 1.8915178993145003, -5.801203960010585, 0.3111643669578199, -0.1521609496625161, 0.20136540080403034, 0.04471061572777259};
static const double D8_E3[13] = {-0.18980075407240762, 0.0, 0.0, 0.0, 0.0, 4.450312892752409, 1.8915178993145003, -5.801203960010585, -0.4226823213237919, -0.1521609496625161, 0.20136540080403034, 0.02265179219836082, 0.0};
static const double D8_E5[13] = {0.01312004499419488, 0.0, 0.0, 0.0, 0.0, -1.2251564463762044, -0.4957589496572502, 1.6643771824549864, -0.35032884874997366, 0.3341791187130175, 0.08192320648511571, -0.022355307863886294, 0.0};

/* One Dormand-Prince 8(5,3) step: the 8th-order solution in xo, the 12 stages in K (K[12] is
 * left for f(xo)). */
static int dop853(rh_ctx *c, const double *x, const double *k1, double h, double *xo, double K[13][NX]) {
    return erk_step(c, x, k1, h, xo, K, 12, &D8_A[0][0], 12, 0, D8_B);
}

/* Error norm of DOP853 (the 5th- and 3rd-order estimates combined as Hairer's DOP853 does):
 * |h| ||e5||^2 / sqrt((||e5||^2 + 0.01 ||e3||^2) NX), scaled by atol + rtol max(|x|, |x1|). */
static double dop853_error(const rh_ctx *c, const double *x, const double *x1, double K[13][NX],
                           const double *k13, double h) {
    double s5 = 0.0, s3 = 0.0;
    int i, j;
    for (i = 0; i < NX; i++) {
        double e5 = D8_E5[12] * k13[i], e3 = D8_E3[12] * k13[i];
        double sc = c->atol + c->rtol * fmax(fabs(x[i]), fabs(x1[i]));
        for (j = 0; j < 12; j++) { e5 += D8_E5[j] * K[j][i]; e3 += D8_E3[j] * K[j][i]; }
        s5 += (e5 / sc) * (e5 / sc);
        s3 += (e3 / sc) * (e3 / sc);
    }
    if (s5 == 0.0 && s3 == 0.0) return 0.0;
    return fabs(h) * s5 / sqrt((s5 + 0.01 * s3) * NX);
}

/* The integrator's own solution for a (partial) step of length h. */
static int one_step(rh_ctx *c, const double *x, const double *k1, double h, double *xo) {
    double K[13][NX];
    if (c->method == 2) return dop853(c, x, k1, h, xo, K);
    return c->method == 1 ? dopri5(c, x, k1, h, xo, K) : rk4(c, x, k1, h, xo);
}

/* Failure checks at a step point; lim[] is laid out by the LIM_* indices above. */
static int check(const double *x, const rh_eval *e, const double *lim) {
    int i;
    if (!all_finite(e->ucmd, 4)) return RH_BAD_TORQUE;
    for (i = 0; i < 4; i++) if (fabs(e->ucmd[i]) > lim[LIM_DIVERGE_TORQUE]) return RH_DIVERGED;
    for (i = 7; i < NXP; i++) if (fabs(x[i]) > lim[LIM_DIVERGE_RATE]) return RH_DIVERGED;
    if (!all_finite(x, NX) || !all_finite(e->f, NX) || !all_finite(e->lam, 2)) return RH_NONFINITE;
    if (x[1] < lim[LIM_HIP_MIN]) return RH_HIP_LOW;
    if (x[6] < lim[LIM_TORSO_MIN] || x[6] > lim[LIM_TORSO_MAX]) return RH_TORSO;
    if (lim[LIM_CHECK_CONTACT_FORCES] != 0.0) {
        if (!(e->lam[1] > lim[LIM_LAM_Y_MIN])) return RH_PULL;
        if (fabs(e->lam[0]) > lim[LIM_MU] * e->lam[1]) return RH_SLIP;
    }
    return RH_END;
}

static void record(double *rec, long cap, long *n, double t, const double *x, const rh_eval *e) {
    double *row;
    if (!rec || *n >= cap) return;
    row = rec + (*n) * NREC;
    row[0] = t;
    memcpy(row + 1, x, NX * sizeof(double));
    memcpy(row + 1 + NX, e->u, 4 * sizeof(double));
    memcpy(row + 5 + NX, e->lam, 2 * sizeof(double));
    (*n)++;
}

/* Minimum over (0, h) of the cubic Hermite interpolant of g; returns tau of the minimum. */
static double hermite_min(double g0, double d0, double g1, double d1, double h, double *gmin) {
    /* g(s) = h00 g0 + h10 h d0 + h01 g1 + h11 h d1, s in [0,1] */
    double a = 2 * g0 + h * d0 - 2 * g1 + h * d1;     /* s^3 */
    double b = -3 * g0 - 2 * h * d0 + 3 * g1 - h * d1; /* s^2 */
    double cc = h * d0;                               /* s^1 */
    double best_s = 0.0, best = g0, s, gs;
    double cand[2];
    int nc = 0, i;
    if (fabs(a) > 1e-300) {
        double disc = 4 * b * b - 12 * a * cc;
        if (disc >= 0) {
            double r = sqrt(disc);
            cand[nc++] = (-2 * b + r) / (6 * a);
            cand[nc++] = (-2 * b - r) / (6 * a);
        }
    } else if (fabs(b) > 1e-300) {
        cand[nc++] = -cc / (2 * b);
    }
    for (i = 0; i < nc; i++) {
        s = cand[i];
        if (s > 0 && s < 1) {
            gs = ((a * s + b) * s + cc) * s + g0;
            if (gs < best) { best = gs; best_s = s; }
        }
    }
    *gmin = best;
    return best_s * h;
}

/*
 * Returns a status code (enum above).  On return *t and x hold the final time
 * and state; info = [n_steps, n_field_evals, g_final, tau_bracket_width,
 * next_step_size, rejected_steps].  For method 1, h is the initial step guess.
 * obs_out (NOBS_OUT, may be NULL) receives [obs, u, loss] at the final state,
 * the integral of the loss over [t, t_final] [rad^2/s^3], and the largest
 * friction-cone use and smallest stance normal force [N] over the step points.
 */
int rh_integrate(double *t, double *x, const double *p, const double *w,
                 double t_end, double h, const double *lim,
                 double *rec, long rec_cap, long rec_every, long *n_rec,
                 double *info, int method, double rtol, double atol, double *obs_out) {
    rh_int sz_arg, sz_res, sz_iw, sz_w, a2, r2, i2, w2;
    rh_ctx c;
    rh_eval e0, e1;
    double x1[NX], xhi[NX], xm[NX], mon[3];
    double tt = *t, hs, lo, hi, glo, ghi, tau, gm, err = 0.0, loss0, loss_int = 0.0;
    double fuse_max = 0.0, fy_min = INFINITY;
    double K[13][NX];
    long k = 0, n_rej = 0;
    int status = RH_END, bracket, it;
    void *mem;

    rh_field_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    rh_monitor_work(&a2, &r2, &i2, &w2);
    if (a2 > sz_arg) sz_arg = a2;
    if (r2 > sz_res) sz_res = r2;
    if (i2 > sz_iw) sz_iw = i2;
    if (w2 > sz_w) sz_w = w2;
    mem = malloc(sizeof(double) * (size_t)(sz_w + 1) + sizeof(rh_int) * (size_t)(sz_iw + 1) +
                 sizeof(double *) * (size_t)(sz_arg + sz_res + 2));
    if (!mem) return RH_ALLOC;
    c.work = (double *)mem;
    c.iw = (rh_int *)(c.work + sz_w + 1);
    c.arg = (const double **)(c.iw + sz_iw + 1);
    c.res = (double **)(c.arg + sz_arg + 1);
    c.p = p; c.w = w; c.n_eval = 0;
    c.method = method; c.rtol = rtol; c.atol = atol; c.bad_torque = 0;
    if (info) { info[INFO_STEPS] = 0; info[INFO_EVALUATIONS] = 0; info[INFO_FINAL_GUARD] = NAN; info[INFO_EVENT_BRACKET] = 0; info[INFO_NEXT_STEP] = h; info[INFO_REJECTED] = 0; }
    memset(&e0, 0, sizeof e0);

    if (field(&c, x, &e0)) { status = RH_FIELD_ERROR; goto done; }
    fuse_max = friction_use(&e0, lim[LIM_MU]);
    fy_min = e0.lam[1];
    for (;;) {
        if (n_rec && *n_rec >= rec_cap - 1) { status = RH_REC_FULL; break; }
        status = check(x, &e0, lim);
        if (n_rec && (k % rec_every == 0 || status != RH_END || t_end - tt <= 1e-12 * (1.0 + fabs(t_end))))
            record(rec, rec_cap, n_rec, tt, x, &e0);
        if (status != RH_END || t_end - tt <= 1e-12 * (1.0 + fabs(t_end))) break;
        hs = t_end - tt < h * (1.0 + 1e-9) ? t_end - tt : h;
        if (method == 1 || method == 2) {
            double h_try = h;
            /* step-size exponent (-1/5 for 5(4); -1/8 for 8(5,3), the convention of Hairer's DOP853
               and scipy) and largest growth factor */
            double ex = method == 2 ? -0.125 : -0.2, grow = method == 2 ? 10.0 : 5.0;
            long rej0 = n_rej;
            /* adaptive: retry with smaller steps until the error estimate is accepted */
            for (;;) {
                /* a non-finite torque at a stage of a trial step only rejects that trial (a far
                   too long first step can reach absurd states); at an accepted point it stops */
                c.bad_torque = 0;
                if (method == 2) {
                    if (dop853(&c, x, e0.f, hs, x1, K) || field(&c, x1, &e1)) { status = RH_FIELD_ERROR; break; }
                    err = dop853_error(&c, x, x1, K, e1.f, hs);
                } else {
                    if (dopri5(&c, x, e0.f, hs, x1, K) || field(&c, x1, &e1)) { status = RH_FIELD_ERROR; break; }
                    err = dopri5_error(&c, x, x1, K, e1.f, hs);
                }
                if (c.bad_torque) err = INFINITY;
                if (err <= 1.0 && isfinite(err)) break;
                n_rej++;
                hs *= isfinite(err) ? fmax(0.2, 0.9 * pow(err, ex)) : 0.2;
                if (hs < 1e-12 * (1.0 + fabs(tt))) {
                    status = c.bad_torque ? RH_BAD_TORQUE : RH_STEP_TOO_SMALL;
                    break;
                }
            }
            if (status != RH_END) break;
            {
                double hn = hs * (err > 0 ? fmin(grow, fmax(0.2, 0.9 * pow(err, ex))) : grow);
                /* no growth right after a rejection (Hairer & Wanner's safeguard) */
                if (n_rej > rej0) hn = fmin(hn, hs);
                /* a step shortened to land on t_end says nothing against the longer one */
                h = (hs < h_try && n_rej == rej0) ? fmax(h_try, hn) : hn;
            }
        } else {
            if (rk4(&c, x, e0.f, hs, x1)) { status = RH_FIELD_ERROR; break; }
            if (field(&c, x1, &e1)) { status = RH_FIELD_ERROR; break; }
        }
        k++;
        if (c.bad_torque) { status = RH_BAD_TORQUE; break; }
        bracket = 0;
        hi = hs;
        if (lim[LIM_GUARD] == 0.0) {
            /* guard disabled: continuous dynamics only */
        } else if (e0.mon[0] > 0 && e1.mon[0] <= 0) {
            bracket = 1;
            memcpy(xhi, x1, sizeof x1);
            ghi = e1.mon[0];
        } else if (e0.mon[0] > 0 && e1.mon[0] > 0 && e0.mon[1] < 0 && e1.mon[1] > 0) {
            /* grazing: g dips inside the step? confirm on the partial RK4 step */
            tau = hermite_min(e0.mon[0], e0.mon[1], e1.mon[0], e1.mon[1], hs, &gm);
            if (gm <= 0 && tau > 0) {
                if (one_step(&c, x, e0.f, tau, xm) || monitor(&c, xm, mon)) { status = RH_FIELD_ERROR; break; }
                if (mon[0] <= 0) { bracket = 1; hi = tau; ghi = mon[0]; memcpy(xhi, xm, sizeof xm); }
            }
        }
        if (bracket) {
            /* Illinois regula falsi on tau in [lo, hi], g(lo) > 0 >= g(hi) */
            int side = 0;
            lo = 0.0; glo = e0.mon[0];
            for (it = 0; it < 200 && hi - lo > lim[LIM_EVENT_TIME_TOL]; it++) {
                tau = (lo * ghi - hi * glo) / (ghi - glo);
                if (!(tau > lo && tau < hi)) tau = 0.5 * (lo + hi);
                if (one_step(&c, x, e0.f, tau, xm) || monitor(&c, xm, mon)) { status = RH_FIELD_ERROR; goto done; }
                if (mon[0] > 0) {
                    lo = tau; glo = mon[0];
                    if (side == -1) ghi *= 0.5;
                    side = -1;
                } else {
                    hi = tau; ghi = mon[0]; memcpy(xhi, xm, sizeof xm);
                    if (side == 1) glo *= 0.5;
                    side = 1;
                }
                if (mon[0] == 0.0) break;
            }
            memcpy(x, xhi, sizeof xhi);
            tt += hi;
            if (info) info[INFO_EVENT_BRACKET] = hi - lo;
            loss0 = loss_of(&e0);
            if (field(&c, x, &e0)) { status = RH_FIELD_ERROR; break; }
            loss_int += 0.5 * hi * (loss0 + loss_of(&e0));
            fuse_max = fmax(fuse_max, friction_use(&e0, lim[LIM_MU]));
            fy_min = fmin(fy_min, e0.lam[1]);
            /* a failure on the way to the touchdown point takes precedence */
            status = c.bad_torque ? RH_BAD_TORQUE : check(x, &e0, lim);
            if (status == RH_END) status = e0.mon[2] > 0 ? RH_IMPACT : RH_SCUFF;
            if (n_rec) record(rec, rec_cap, n_rec, tt, x, &e0);
            break;
        }
        memcpy(x, x1, sizeof x1);
        loss_int += 0.5 * hs * (loss_of(&e0) + loss_of(&e1));
        fuse_max = fmax(fuse_max, friction_use(&e1, lim[LIM_MU]));
        fy_min = fmin(fy_min, e1.lam[1]);
        e0 = e1;
        tt = (hs == t_end - tt) ? t_end : tt + hs;
    }
done:
    *t = tt;
    if (obs_out) {
        memcpy(obs_out, e0.obs, NOBS * sizeof(double));
        memcpy(obs_out + OBS_U, e0.u, 4 * sizeof(double));
        obs_out[OBS_LOSS] = loss_of(&e0);
        obs_out[OBS_LOSS_INTEGRAL] = loss_int;
        obs_out[OBS_FRICTION_USE_MAX] = fuse_max;
        obs_out[OBS_NORMAL_FORCE_MIN] = fy_min;
    }
    if (info) {
        info[INFO_STEPS] = (double)k;
        info[INFO_EVALUATIONS] = (double)c.n_eval;
        info[INFO_FINAL_GUARD] = e0.mon[0];
        info[INFO_NEXT_STEP] = h;
        info[INFO_REJECTED] = (double)n_rej;
    }
    free(mem);
    return status;
}

/*
 * The segments of a sampled driver (sampled.c, held.c): a phase integrated by rh_integrate in pieces
 * between samples, its counts and observations merged over the pieces in acc[RH_SEG_N] (rh_layout.h):
 * rh_segments_start zeroes them (and info), rh_segment integrates one piece to seg_end (the step size
 * h carried for the adaptive methods, info's latest entries and obs_out the piece's),
 * rh_segments_finish writes the sums (steps, evaluations, rejected) to info and the loss integral, the
 * largest friction use and the smallest normal force over the pieces to obs_out.
 */
enum { RH_SEG_STEPS, RH_SEG_EVALS, RH_SEG_REJECTED, RH_SEG_LOSS, RH_SEG_FUSE, RH_SEG_FY, RH_SEG_COUNT };
typedef char rh_seg_size_check[RH_SEG_COUNT == RH_SEG_N ? 1 : -1];  /* rh_layout.h's RH_SEG_N: the drivers' acc */

void rh_segments_start(double *acc, double *info) {
    int i;
    for (i = 0; i < RH_SEG_COUNT; i++) acc[i] = 0.0;
    acc[RH_SEG_FY] = INFINITY;
    if (info) for (i = 0; i < NINFO; i++) info[i] = 0.0;
}

int rh_segment(double *t, double *x, const double *p, const double *w, double seg_end, double *h,
               const double *lim, double *rec, long rec_cap, long rec_every, long *n_rec, double *info,
               int method, double rtol, double atol, double *obs_out, double *acc) {
    double info1[NINFO], obs1[NOBS_OUT];
    int status = rh_integrate(t, x, p, w, seg_end, *h, lim, rec, rec_cap, rec_every, n_rec, info1, method,
                              rtol, atol, obs1);
    acc[RH_SEG_STEPS] += info1[INFO_STEPS];
    acc[RH_SEG_EVALS] += info1[INFO_EVALUATIONS];
    acc[RH_SEG_REJECTED] += info1[INFO_REJECTED];
    if (info) {
        info[INFO_FINAL_GUARD] = info1[INFO_FINAL_GUARD];
        info[INFO_EVENT_BRACKET] = info1[INFO_EVENT_BRACKET];
        info[INFO_NEXT_STEP] = info1[INFO_NEXT_STEP];
    }
    if (method != 0) *h = info1[INFO_NEXT_STEP];
    acc[RH_SEG_LOSS] += obs1[OBS_LOSS_INTEGRAL];
    acc[RH_SEG_FUSE] = fmax(acc[RH_SEG_FUSE], obs1[OBS_FRICTION_USE_MAX]);
    acc[RH_SEG_FY] = fmin(acc[RH_SEG_FY], obs1[OBS_NORMAL_FORCE_MIN]);
    if (obs_out) memcpy(obs_out, obs1, sizeof obs1);
    return status;
}

void rh_segments_finish(const double *acc, double *info, double *obs_out) {
    if (obs_out) {
        obs_out[OBS_LOSS_INTEGRAL] = acc[RH_SEG_LOSS];
        obs_out[OBS_FRICTION_USE_MAX] = acc[RH_SEG_FUSE];
        obs_out[OBS_NORMAL_FORCE_MIN] = acc[RH_SEG_FY];
    }
    if (info) {
        info[INFO_STEPS] = acc[RH_SEG_STEPS];
        info[INFO_EVALUATIONS] = acc[RH_SEG_EVALS];
        info[INFO_REJECTED] = acc[RH_SEG_REJECTED];
    }
}

/*
 * rh_integrate_many: n independent closed loops of this library (one per sub-environment of a
 * vector environment: each its own plant and law parameters p, held inputs w, time and state),
 * each integrated by rh_integrate until its t_end, an event or a failure, without recording.
 * Arrays are row-major per loop: t[n], x[n][NX], p[n][np], w[n][nw], t_end[n], status[n],
 * info[n][NINFO], obs[n][NOBS_OUT].  One call from Python for all n.
 */
void rh_integrate_many(long n, long np, long nw, double *t, double *x, const double *p, const double *w,
                       const double *t_end, double h, const double *lim, int method, double rtol,
                       double atol, int *status, double *info, double *obs) {
    long i;
    for (i = 0; i < n; i++)
        status[i] = rh_integrate(t + i, x + i * NX, p + i * np, w + i * nw, t_end[i], h, lim, NULL, 0, 1,
                                 NULL, info + i * NINFO, method, rtol, atol, obs + i * NOBS_OUT);
}
