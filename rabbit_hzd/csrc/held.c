/*
 * A sampled held correction inside the compiled loop: rh_integrate_held.
 *
 * A held correction whose sample is a compiled function (an adaptive estimator,
 * rabbit_hzd/estimator_functions.py) of the form
 *
 *   sample(t, x[NXP], s[ns], ps[nps], w_inner[nh]) -> (w[nh], s_next[ns], trace[n_trace], ok)
 *
 * is called here at every sample of a stance phase instead of from Python: at each sample the
 * held inputs w[0:nh] of the field are replaced by the sample's w and the state s by s_next, the
 * trace row is appended to the caller's buffer, and the phase is integrated by rh_integrate up to
 * the next sample.  The function comes from another library, by pointer (its generated code and
 * its *_work size query), so the closed loop's library does not depend on the estimator.
 *
 * Between samples the state is advanced by rh_integrate (events, failures, recording as there);
 * the driver stops at t_end, at an event or a failure.  The sample clock (next sample time) is
 * the caller's (in/out), so a call continues a phase where the last one stopped; a clock of -inf
 * samples at once (a new phase).  A sample whose ok is 0 or whose w is not finite stops the call
 * with RHS_SAMPLE_FAILED at the sample's time and state (the correction is undefined there).
 *
 * Written for this package; the only dependencies are the generated code and the C library.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef long long int rh_int;

#include "rh_layout.h"

int rh_integrate(double *t, double *x, const double *p, const double *w, double t_end, double h,
                 const double *lim, double *rec, long rec_cap, long rec_every, long *n_rec,
                 double *info, int method, double rtol, double atol, double *obs_out);
void rh_segments_start(double *acc, double *info);
int rh_segment(double *t, double *x, const double *p, const double *w, double seg_end, double *h,
               const double *lim, double *rec, long rec_cap, long rec_every, long *n_rec, double *info,
               int method, double rtol, double atol, double *obs_out, double *acc);
void rh_segments_finish(const double *acc, double *info, double *obs_out);

typedef int (*rh_sample_fn)(const double **arg, double **res, rh_int *iw, double *w, int mem);
typedef int (*rh_work_fn)(rh_int *sz_arg, rh_int *sz_res, rh_int *sz_iw, rh_int *sz_w);

#define RH_HELD_MAX 64

/*
 * rh_integrate_held: rh_integrate's arguments (w holds nw entries), and
 *   clock     [next sample time [s]], in/out,
 *   fn, work  the sample function and its work-size query (pointers into another library),
 *   s, ns     the sample's state (in/out), ps its parameters, nh the held entries it writes (<= nw),
 *   trace     rows of n_trace numbers, one per sample, trace_cap rows, *n_traced counts them (in/out;
 *             a sample that finds it full returns RHS_RECORD_FULL before sampling: the caller takes the
 *             rows, sets *n_traced to 0 and calls again from the returned time and state).
 * Returns rh_integrate's status, or RHS_SAMPLE_FAILED (a sample's ok is 0 or its w not finite),
 * RHS_ALLOCATION.
 */
int rh_integrate_held(double *t, double *x, const double *p, double *w, long nw, double *clock,
                      double t_end, double h, const double *lim, double *rec, long rec_cap, long rec_every,
                      long *n_rec, double *info, int method, double rtol, double atol, double *obs_out,
                      void *fn, void *work, double *s, long ns, const double *ps, long nh, double *trace,
                      long n_trace, long trace_cap, long *n_traced) {
    rh_int sz_arg, sz_res, sz_iw, sz_w;
    double acc[RH_SEG_N];
    double w_inner[RH_HELD_MAX], w_new[RH_HELD_MAX], ok = 0.0, *s_next, *trace_row, *fwork;
    double period = clock[1];
    const double **arg;
    double **res;
    rh_int *iw;
    void *mem;
    int status = RHS_END, first = 1, i;
    rh_sample_fn sample = (rh_sample_fn)fn;

    if (nh > RH_HELD_MAX || nh > nw || nh < 1 || !(period > 0)) return RHS_FIELD_ERROR;
    ((rh_work_fn)work)(&sz_arg, &sz_res, &sz_iw, &sz_w);
    mem = malloc(sizeof(double) * (size_t)(sz_w + 1 + ns + n_trace + 1) + sizeof(rh_int) * (size_t)(sz_iw + 1) +
                 sizeof(double *) * (size_t)(sz_arg + sz_res + 2));
    if (!mem) return RHS_ALLOCATION;
    fwork = (double *)mem;
    s_next = fwork + sz_w + 1;
    trace_row = s_next + ns;
    iw = (rh_int *)(trace_row + n_trace + 1);
    arg = (const double **)(iw + sz_iw + 1);
    res = (double **)(arg + sz_arg + 1);
    for (i = 0; i < RH_HELD_MAX; i++) w_inner[i] = 0.0;
    rh_segments_start(acc, info);
    for (;;) {
        double seg_end;
        if (*t >= clock[0] - 1e-12 * (1.0 + fabs(*t))) {
            int bad = 0;
            if (*n_traced >= trace_cap) { status = RHS_RECORD_FULL; break; }  /* the caller empties it, calls again */
            arg[0] = t; arg[1] = x; arg[2] = s; arg[3] = ps; arg[4] = w_inner;
            res[0] = w_new; res[1] = s_next; res[2] = trace_row; res[3] = &ok;
            if (sample(arg, res, iw, fwork, 0)) { status = RHS_SAMPLE_FAILED; break; }
            for (i = 0; i < nh; i++) if (!isfinite(w_new[i])) bad = 1;
            if (!(ok > 0.5) || bad) { status = RHS_SAMPLE_FAILED; break; }
            memcpy(s, s_next, sizeof(double) * (size_t)ns);
            memcpy(w, w_new, sizeof(double) * (size_t)nh);
            memcpy(trace + *n_traced * n_trace, trace_row, sizeof(double) * (size_t)n_trace);
            (*n_traced)++;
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
