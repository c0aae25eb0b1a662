/*
 * The sampled QP controller inside the compiled loop: rh_integrate_sampled.
 *
 * Compiled into the library of a law whose torque is the solution of a small QP, solved at a
 * fixed control period and held in between (zero-order hold, as on hardware), together with
 * hybrid.c (the stance integrator), qp.c (the solver and its KKT check) and the generated
 *
 *   rh_qp_data(x[NXP], p[np], w[nw], c[2]) -> (H[QPN x QPN], g[QPN], A[QPM x QPN], uba[QPM],
 *                                              lbx[QPN], ubx[QPN], V, required, u_fallback[4])
 *
 * (c = [mu, normal_force_min] of the contact rows, A's rows 1..QPM-1 when there are any).  At each
 * sample the driver evaluates the data at the robot's state (the controller sees the 14 robot
 * states, never the motors' torques of a lag), solves the QP, checks the solution's KKT
 * conditions, and holds the first NSAMPLED entries of the solution (clipped to the box, whose
 * violation is within the tolerance) in w[0:NSAMPLED].  A solution that fails the check is a
 * failed solve: it is counted and the saturated fallback torque is held, or, with the option
 * strict, the call returns RHS_QP_FAILED at the sample.  When the QP with the contact rows is
 * infeasible (the torque box and the friction cone cannot both hold) it is solved again without
 * them, and counted.  Nothing is dropped silently: stats[] counts every case.
 *
 * Between samples the state is advanced by rh_integrate (events, failures, recording as there);
 * the driver stops at t_end, at an event or a failure.  The sample clock (next sample time) and
 * the held torque are the caller's (in/out), so a call continues a phase where the last one
 * stopped; a clock of -inf samples at once (a new phase).
 *
 * Written for this package; the only dependencies are the generated code and the C library.
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef long long int rh_int;

#include "rh_layout.h"
#include "rh_sampled.h"

int rh_integrate(double *t, double *x, const double *p, const double *w, double t_end, double h,
                 const double *lim, double *rec, long rec_cap, long rec_every, long *n_rec,
                 double *info, int method, double rtol, double atol, double *obs_out);
void rh_segments_start(double *acc, double *info);
int rh_segment(double *t, double *x, const double *p, const double *w, double seg_end, double *h,
               const double *lim, double *rec, long rec_cap, long rec_every, long *n_rec, double *info,
               int method, double rtol, double atol, double *obs_out, double *acc);
void rh_segments_finish(const double *acc, double *info, double *obs_out);
int rh_qp_data(const double **arg, double **res, rh_int *iw, double *w, int mem);
int rh_qp_data_work(rh_int *sz_arg, rh_int *sz_res, rh_int *sz_iw, rh_int *sz_w);
int rh_qp_solve(int n, int m, const double *H, const double *g, const double *A, const double *uba,
                const double *lbx, const double *ubx, double *z, double *lam_a, double *lam_x, int *iters);
double rh_qp_kkt(int n, int m, const double *H, const double *g, const double *A, const double *uba,
                 const double *lbx, const double *ubx, const double *z, const double *lam_a,
                 const double *lam_x);

typedef struct {
    double H[QPN * QPN], g[QPN], A[QPM * QPN], uba[QPM], lbx[QPN], ubx[QPN], V, req, ufb[4];
} qp_data;

static double now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return 1e9 * (double)ts.tv_sec + (double)ts.tv_nsec;
}

/* Solve with the contact rows, and without them when that is infeasible.  Returns the solver
   status of the problem finally solved; *dropped tells whether the rows were dropped. */
static int solve_qp(const qp_data *d, double *z, double *lam_a, double *lam_x, int *iters, int *dropped,
                    double *res) {
    int st = rh_qp_solve(QPN, QPM, d->H, d->g, d->A, d->uba, d->lbx, d->ubx, z, lam_a, lam_x, iters);
    *dropped = 0;
    if (st == 0) {
        *res = rh_qp_kkt(QPN, QPM, d->H, d->g, d->A, d->uba, d->lbx, d->ubx, z, lam_a, lam_x);
        return st;
    }
    if (QPM > 1 && st == 1) {  /* infeasible: the CLF row alone (always feasible through delta) */
        double A1[QPN];
        int j, it2 = 0;
        for (j = 0; j < QPN; j++) A1[j] = d->A[j * QPM];
        *dropped = 1;
        st = rh_qp_solve(QPN, 1, d->H, d->g, A1, d->uba, d->lbx, d->ubx, z, lam_a, lam_x, &it2);
        *iters += it2;
        if (st == 0) *res = rh_qp_kkt(QPN, 1, d->H, d->g, A1, d->uba, d->lbx, d->ubx, z, lam_a, lam_x);
        return st;
    }
    *res = INFINITY;
    return st;
}

/*
 * One sample at x: held[0:NSAMPLED] (and w) get the torque.  Returns 0, RHS_QP_FAILED (strict and a
 * failed solve) or RHS_FIELD_ERROR (the data could not be evaluated).
 */
static int sample(const double *x, const double *p, double *w, double *held, const double *lim,
                  const double *opt, double *stats, const double **arg, double **res, rh_int *iw,
                  double *work) {
    qp_data d;
    double c[2], z[QPN], lam_a[QPM], lam_x[QPN], kkt = INFINITY, t0, dt;
    const double *umax = p;  /* the field's p starts with u_max (4) */
    int iters = 0, dropped = 0, st, ok, i, bin;
    c[0] = lim[LIM_MU] * opt[QPO_FRICTION_FRACTION];
    c[1] = opt[QPO_NORMAL_FORCE_MIN];
    arg[0] = x; arg[1] = p; arg[2] = w; arg[3] = c;
    res[0] = d.H; res[1] = d.g; res[2] = d.A; res[3] = d.uba; res[4] = d.lbx; res[5] = d.ubx;
    res[6] = &d.V; res[7] = &d.req; res[8] = d.ufb;
    if (rh_qp_data(arg, res, iw, work, 0)) return RHS_FIELD_ERROR;
    t0 = now_ns();
    st = solve_qp(&d, z, lam_a, lam_x, &iters, &dropped, &kkt);
    dt = now_ns() - t0;
    ok = st == 0 && isfinite(kkt) && kkt <= opt[QPO_KKT_TOL];
    stats[QPS_SOLVES] += 1;
    stats[QPS_SOLVE_NS_TOTAL] += dt;
    if (dt > stats[QPS_SOLVE_NS_MAX]) stats[QPS_SOLVE_NS_MAX] = dt;
    if (iters > stats[QPS_ITERATIONS_MAX]) stats[QPS_ITERATIONS_MAX] = iters;
    bin = (int)(dt / QP_HIST_NS);
    if (bin < 0 || bin > QP_HIST_BINS) bin = QP_HIST_BINS;
    stats[QP_HIST0 + bin] += 1;
    if (dropped) stats[QPS_CONTACT_DROPPED] += 1;
    stats[QPS_LAST_DROPPED] = dropped;
    stats[QPS_LAST_FAILED] = !ok;
    if (!ok) {
        stats[QPS_FAILED] += 1;
        if (opt[QPO_STRICT] != 0.0) return RHS_QP_FAILED;
        for (i = 0; i < NSAMPLED; i++) held[i] = fmin(fmax(d.ufb[i], -umax[i]), umax[i]);
    } else {
        int bounded = 0;
        for (i = 0; i < NSAMPLED; i++) {
            held[i] = fmin(fmax(z[i], -umax[i]), umax[i]);
            if (isfinite(umax[i]) && fabs(held[i]) >= umax[i] * (1 - 1e-9)) bounded = 1;
        }
        if (z[QPN - 1] > opt[QPO_RELAX_FRACTION] * d.req + 1e-12) stats[QPS_RELAXED] += 1;
        if (bounded) stats[QPS_BOUNDED] += 1;
    }
    for (i = 0; i < NSAMPLED; i++) w[i] = held[i];
    return 0;
}

/*
 * rh_integrate_sampled: rh_integrate's arguments, and
 *   w       the law's held inputs (nw): w[0:NSAMPLED] is overwritten with the held torque,
 *   held    the held torque (NSAMPLED), in/out,
 *   clock   [next sample time [s], set the motors' torques at the next sample (a lag's first)],
 *           in/out,
 *   opt     the options (QPO_*), stats the counts (QPS_*, then the solve-time histogram), added to.
 * Returns rh_integrate's status, or RHS_QP_FAILED (strict: at the sample, *t and x hold its time
 * and state).
 */
int rh_integrate_sampled(double *t, double *x, const double *p, double *w, long nw, double *held,
                         double *clock, double t_end, double h, const double *lim, double *rec,
                         long rec_cap, long rec_every, long *n_rec, double *info, int method,
                         double rtol, double atol, double *obs_out, const double *opt, double *stats) {
    rh_int sz_arg, sz_res, sz_iw, sz_w;
    double acc[RH_SEG_N];
    double period = opt[QPO_PERIOD];
    const double **arg;
    double **res, *work;
    rh_int *iw;
    void *mem;
    int status = RHS_END, first = 1, i;

    (void)nw;
    rh_qp_data_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    mem = malloc(sizeof(double) * (size_t)(sz_w + 1) + sizeof(rh_int) * (size_t)(sz_iw + 1) +
                 sizeof(double *) * (size_t)(sz_arg + sz_res + 2));
    if (!mem) return RHS_ALLOCATION;
    work = (double *)mem;
    iw = (rh_int *)(work + sz_w + 1);
    arg = (const double **)(iw + sz_iw + 1);
    res = (double **)(arg + sz_arg + 1);
    for (i = 0; i < NSAMPLED; i++) w[i] = held[i];
    rh_segments_start(acc, info);
    for (;;) {
        double seg_end;
        if (*t >= clock[0] - 1e-12 * (1.0 + fabs(*t))) {
            int s = sample(x, p, w, held, lim, opt, stats, arg, res, iw, work);
            if (s) { status = s; break; }
            if (NX > NXP && clock[1] != 0.0) {  /* a lag's motors start at the first held torque */
                for (i = 0; i < 4; i++) x[NXP + i] = held[i];
                clock[1] = 0.0;
            }
            clock[0] = *t + period;
            /* the previous segment's last row carries the old torque: the next segment records
               the same time and state with the new one */
            if (n_rec && !first && *n_rec > 0) (*n_rec)--;
        }
        seg_end = clock[0] < t_end ? clock[0] : t_end;
        status = rh_segment(t, x, p, w, seg_end, &h, lim, rec, rec_cap, rec_every, n_rec, info, method, rtol,
                            atol, obs_out, acc);
        first = 0;
        if (status != RHS_END || *t >= t_end - 1e-12 * (1.0 + fabs(t_end))) break;
    }
    rh_segments_finish(acc, info, obs_out);
    free(mem);
    return status;
}
