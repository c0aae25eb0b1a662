/*
 * The closed loop on the MuJoCo engine, in C: rh_mj_run.
 *
 * The same loop as rabbit_hzd.mujoco_sim's Python driver, sample for sample: every control period
 * the controller reads the package's state of the MuJoCo plant (the stance-foot frame, legs named
 * by the stance leg), optionally with sensor noise and a delay of whole samples, evaluates the
 * generated law
 *
 *   rh_mj_law(x[14], p[np], w[nw]) -> u[4]
 *
 * (the package's FeedbackLaw, compiled by CasADi), saturates it, and holds it over the sample's
 * physics steps (mj_step).  Touchdown, the legs' relabelling, the touchdown hold and the stops
 * are the Python driver's (see its module docstring); their thresholds come in cfg[].
 *
 * What stays in Python is what only Python can compute: a held input w (a policy's terms, an
 * estimator's, a user's torque) is sampled by a Python callable.  When one is due, rh_mj_run
 * returns RH_MJ_HOLD with the sample's measured state in st[ST_SEEN..]; the caller puts the held
 * values into w[] and calls again, and the loop continues at the same sample.  The record and
 * event buffers and the noise stream are the caller's too: when one is full (or used up) the
 * call returns before the sample, and the caller empties (refills) it and calls again.  All the
 * loop's state is in st[], so every return is a clean place to resume.
 *
 * Written for this package; the dependencies are MuJoCo's C API and the generated law.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include <mujoco/mujoco.h>

typedef long long int rh_int;

int rh_mj_law(const double **arg, double **res, rh_int *iw, double *w, int mem);
int rh_mj_law_work(rh_int *sz_arg, rh_int *sz_res, rh_int *sz_iw, rh_int *sz_w);

/* return codes */
#define RH_MJ_DONE 0        /* stopped: st[ST_REASON] says why (0: the step budget) */
#define RH_MJ_HOLD 1        /* a held input is due: fill w[] from st[ST_SEEN..] and call again */
#define RH_MJ_REC_FULL 2    /* the record buffer is full: empty it (n_rec = 0) and call again */
#define RH_MJ_NOISE 3       /* the noise rows are used up: refill them (noise_pos = 0) and call again */
#define RH_MJ_EVENTS 4      /* the event buffer is full: empty it (n_ev = 0) and call again */
#define RH_MJ_VERSION (-1)  /* the MuJoCo library is not the one of the headers */
#define RH_MJ_MEMORY (-2)

/* st[]: the loop's state, kept by the caller between calls */
enum {
    ST_T, ST_STANCE, ST_STEPS, ST_STEP_START, ST_FOOT0, ST_HOLD_UNTIL, ST_NCALLS, ST_BUF_N, ST_BUF_HEAD,
    ST_NEXT_HOLD, ST_PHASE, ST_NOISE_POS, ST_NREC, ST_NEV, ST_REASON, ST_D1, ST_D2, ST_IMPULSE_OPEN,
    ST_MIN_Z,
    ST_U = 20, ST_SEEN = 24, ST_W_OK = 38, ST_SIZE = 40
};
/* cfg[] */
enum {
    CF_NSUB, CF_PERIOD, CF_DELAY, CF_NOISE, CF_TD_HEIGHT, CF_MIN_STEP, CF_TD_HOLD, CF_SLIP, CF_LIFT,
    CF_TIMEOUT, CF_HIP_MIN, CF_TORSO_MIN, CF_TORSO_MAX, CF_LIMIT, CF_MAX_STEPS, CF_REC_EVERY, CF_HAS_HOLD,
    CF_HOLD_PERIOD, CF_LAG, CF_SITE_A, CF_SITE_B, CF_GEOM_A, CF_GEOM_B, CF_NP, CF_NW, CF_SIZE
};
/* stop reasons, as rabbit_hzd.mujoco_sim.C_REASONS */
enum { R_MAX_STEPS, R_NON_FINITE_STATE, R_HIP, R_TORSO, R_SLIP, R_LIFT, R_TIMEOUT, R_NON_FINITE_TORQUE };

#define REC_WIDTH 23   /* t, x (14, the hip's x in the world), u (4), lam (2), phase, stance foot x */
#define EV_WIDTH 31    /* t, pre (14), post (14), impulse (2) */

static const int PERM[2][7] = {{0, 1, 3, 5, 4, 6, 2}, {0, 1, 5, 3, 6, 4, 2}};
static const int ORDER[2][4] = {{0, 2, 1, 3}, {2, 0, 3, 1}};

/* a foot point's world (x, z) and its velocity */
static void foot(const mjModel *m, const mjData *d, int site, double *jac, double pos[2], double vel[2]) {
    int nv = m->nv;
    mj_jacSite(m, d, jac, NULL, site);
    pos[0] = d->site_xpos[3 * site];
    pos[1] = d->site_xpos[3 * site + 2];
    vel[0] = vel[1] = 0.0;
    for (int j = 0; j < nv; j++) {
        vel[0] += jac[j] * d->qvel[j];
        vel[1] += jac[2 * nv + j] * d->qvel[j];
    }
}

/* the package's state with `stance` the stance leg, from the stance foot's point and velocity */
static void state(const mjData *d, int stance, const double *fp, const double *fv, double x[14]) {
    for (int i = 0; i < 7; i++) {
        x[i] = d->qpos[PERM[stance][i]];
        x[7 + i] = d->qvel[PERM[stance][i]];
    }
    x[0] -= fp[0];
    x[1] -= fp[1];
    x[7] -= fv[0];
    x[8] -= fv[1];
}

/* world force (x, z) of the floor on a foot geom (contacts of the last physics step) */
static void foot_force(const mjModel *m, const mjData *d, int geom, double out[2]) {
    double f6[6], tot[3] = {0.0, 0.0, 0.0};
    for (int i = 0; i < d->ncon; i++) {
        const mjContact *c = d->contact + i;
        if (c->geom[0] != geom && c->geom[1] != geom) continue;
        mj_contactForce(m, d, i, f6);
        double sgn = (c->geom[1] == geom) ? 1.0 : -1.0;  /* on geom[1] from geom[0] */
        for (int j = 0; j < 3; j++)
            tot[j] += sgn * (c->frame[j] * f6[0] + c->frame[3 + j] * f6[1] + c->frame[6 + j] * f6[2]);
    }
    out[0] = tot[0];
    out[1] = tot[2];
}

static int all_finite(const double *v, int n) {
    for (int i = 0; i < n; i++)
        if (!isfinite(v[i])) return 0;
    return 1;
}

/* refresh the positions that mj_step leaves at the state before its integration */
static void refresh(const mjModel *m, mjData *d) {
    mj_kinematics(m, d);
    mj_comPos(m, d);
}

int rh_mj_version(void) { return mj_version(); }

int rh_mj_run(const mjModel *m, mjData *d, double *st, const double *cfg, const double *p, const double *w,
              double *dbuf, const double *noise, long noise_cap, double *rec, long rec_cap, double *ev,
              long ev_cap) {
    if (mj_version() != mjVERSION_HEADER) return RH_MJ_VERSION;
    const int n_sub = (int)cfg[CF_NSUB], delay = (int)cfg[CF_DELAY], noisy = cfg[CF_NOISE] != 0.0;
    const int sites[2] = {(int)cfg[CF_SITE_A], (int)cfg[CF_SITE_B]};
    const int geoms[2] = {(int)cfg[CF_GEOM_A], (int)cfg[CF_GEOM_B]};
    const double dt = cfg[CF_PERIOD], limit = cfg[CF_LIMIT];
    const long max_steps = (long)cfg[CF_MAX_STEPS], rec_every = (long)cfg[CF_REC_EVERY];
    const int has_hold = cfg[CF_HAS_HOLD] != 0.0;

    rh_int sz_arg, sz_res, sz_iw, sz_w;
    rh_mj_law_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    const double **arg = malloc(sizeof(double *) * (size_t)(sz_arg > 3 ? sz_arg : 3));
    double **res = malloc(sizeof(double *) * (size_t)(sz_res > 1 ? sz_res : 1));
    rh_int *iw = malloc(sizeof(rh_int) * (size_t)(sz_iw > 1 ? sz_iw : 1));
    double *work = malloc(sizeof(double) * (size_t)(sz_w > 1 ? sz_w : 1));
    double *jac = malloc(sizeof(double) * (size_t)(3 * m->nv));
    if (!arg || !res || !iw || !work || !jac) {
        free(arg); free(res); free(iw); free(work); free(jac);
        return RH_MJ_MEMORY;
    }
    int code = RH_MJ_DONE;
    double fp[2][2], fv[2][2], x[14], u[4];
    int have_feet = 0;  /* fp, fv hold the current state's feet (by leg: 0 A, 1 B) */

    for (;;) {
        int stance = (int)st[ST_STANCE];
        long steps = (long)st[ST_STEPS], n_calls = (long)st[ST_NCALLS];
        double t = st[ST_T];
        double *seen = st + ST_SEEN;
        if (!have_feet)
            for (int k = 0; k < 2; k++) foot(m, d, sites[k], jac, fp[k], fv[k]);
        have_feet = 1;
        if (st[ST_PHASE] == 0.0) {  /* the sample's top: record, stops, sensing */
            int rec_now = (n_calls % rec_every == 0) || steps >= max_steps;
            if (rec_now && (long)st[ST_NREC] >= rec_cap) { code = RH_MJ_REC_FULL; break; }
            if (noisy && (long)st[ST_NOISE_POS] >= noise_cap) { code = RH_MJ_NOISE; break; }
            if ((long)st[ST_NEV] >= ev_cap) { code = RH_MJ_EVENTS; break; }
            state(d, stance, fp[stance], fv[stance], x);
            if (!all_finite(x, 14)) { st[ST_REASON] = R_NON_FINITE_STATE; st[ST_D1] = t; break; }
            if (fp[stance][1] < st[ST_MIN_Z]) st[ST_MIN_Z] = fp[stance][1];  /* the stance foot's lowest point */
            if (rec_now) {
                double *r = rec + REC_WIDTH * (long)st[ST_NREC];
                r[0] = t;
                memcpy(r + 1, x, sizeof x);
                r[1] += fp[stance][0];
                memcpy(r + 15, st + ST_U, 4 * sizeof(double));
                foot_force(m, d, geoms[stance], r + 19);
                r[21] = (double)steps;
                r[22] = fp[stance][0];
                st[ST_NREC] += 1;
            }
            if (steps >= max_steps) { st[ST_REASON] = R_MAX_STEPS; break; }
            if (x[1] < cfg[CF_HIP_MIN]) { st[ST_REASON] = R_HIP; st[ST_D1] = x[1]; st[ST_D2] = t; break; }
            if (!(cfg[CF_TORSO_MIN] <= x[6] && x[6] <= cfg[CF_TORSO_MAX])) {
                st[ST_REASON] = R_TORSO; st[ST_D1] = x[6]; st[ST_D2] = t; break;
            }
            if (fabs(fp[stance][0] - st[ST_FOOT0]) > cfg[CF_SLIP]) {
                st[ST_REASON] = R_SLIP; st[ST_D1] = fp[stance][0] - st[ST_FOOT0]; st[ST_D2] = t; break;
            }
            if (fp[stance][1] > cfg[CF_LIFT]) {
                st[ST_REASON] = R_LIFT; st[ST_D1] = fp[stance][1]; st[ST_D2] = t; break;
            }
            if (t - st[ST_STEP_START] > cfg[CF_TIMEOUT]) {
                st[ST_REASON] = R_TIMEOUT; st[ST_D1] = (double)(steps + 1); break;
            }
            /* sensing: the measurement of this sample enters the delay line; the controller sees its head */
            long pos = (long)st[ST_NOISE_POS];
            double *slot = dbuf + 14 * (((long)st[ST_BUF_HEAD] + (long)st[ST_BUF_N]) % (delay + 1));
            for (int i = 0; i < 14; i++) slot[i] = x[i] + (noisy ? noise[14 * pos + i] : 0.0);
            if (noisy) st[ST_NOISE_POS] = (double)(pos + 1);
            if ((long)st[ST_BUF_N] < delay + 1) st[ST_BUF_N] += 1;
            else st[ST_BUF_HEAD] = (double)(((long)st[ST_BUF_HEAD] + 1) % (delay + 1));
            memcpy(seen, dbuf + 14 * (long)st[ST_BUF_HEAD], 14 * sizeof(double));
            st[ST_PHASE] = 1.0;
            st[ST_W_OK] = 0.0;
        }
        /* the controller's sample (phase 1) */
        if (t >= st[ST_HOLD_UNTIL]) {
            if (has_hold && t >= st[ST_NEXT_HOLD] - 1e-12 && st[ST_W_OK] == 0.0) { code = RH_MJ_HOLD; break; }
            if (st[ST_W_OK] != 0.0) st[ST_NEXT_HOLD] = t + cfg[CF_HOLD_PERIOD];
            arg[0] = seen;
            arg[1] = p;
            arg[2] = w;
            res[0] = u;
            rh_mj_law(arg, res, iw, work, 0);
            for (int i = 0; i < 4; i++) st[ST_U + i] = u[i] > limit ? limit : (u[i] < -limit ? -limit : u[i]);
            if (!all_finite(st + ST_U, 4)) { st[ST_REASON] = R_NON_FINITE_TORQUE; st[ST_D1] = t; break; }
        }
        st[ST_PHASE] = 0.0;
        st[ST_W_OK] = 0.0;
        for (int k = 0; k < 4; k++) d->ctrl[ORDER[stance][k]] = st[ST_U + k];
        if (n_calls == 0 && cfg[CF_LAG] != 0.0)
            for (int k = 0; k < m->na; k++) d->act[k] = d->ctrl[k];  /* the motors start at the first command */
        for (int s = 0; s < n_sub; s++) mj_step(m, d);
        refresh(m, d);
        t += dt;
        n_calls += 1;
        st[ST_T] = t;
        st[ST_NCALLS] = (double)n_calls;
        /* touchdown: the swing foot's point at the floor, descending, ahead, the step old enough */
        int swing = 1 - stance;
        for (int k = 0; k < 2; k++) foot(m, d, sites[k], jac, fp[k], fv[k]);
        const double *sp = fp[swing], *sv = fv[swing], *pp = fp[stance], *pv = fv[stance];
        if (sp[1] <= cfg[CF_TD_HEIGHT] && sv[1] < 0.0 && sp[0] > pp[0] && t - st[ST_STEP_START] >= cfg[CF_MIN_STEP]) {
            double *e = ev + EV_WIDTH * (long)st[ST_NEV];
            e[0] = t;
            state(d, stance, pp, pv, e + 1);
            state(d, swing, sp, sv, e + 15);
            e[29] = e[30] = 0.0;
            st[ST_NEV] += 1;
            st[ST_STANCE] = (double)swing;
            st[ST_STEPS] = (double)(steps + 1);
            st[ST_STEP_START] = t;
            st[ST_FOOT0] = sp[0];
            st[ST_HOLD_UNTIL] = t + cfg[CF_TD_HOLD];
            st[ST_NEXT_HOLD] = t;  /* the held inputs are sampled afresh after the touchdown hold */
            st[ST_IMPULSE_OPEN] = 1.0;
        } else if (st[ST_IMPULSE_OPEN] != 0.0 && (long)st[ST_NEV] > 0) {
            if (t <= st[ST_HOLD_UNTIL] + 1e-12) {  /* the floor's force on the new stance foot, integrated */
                double f[2];
                double *e = ev + EV_WIDTH * ((long)st[ST_NEV] - 1);
                foot_force(m, d, geoms[stance], f);
                e[29] += f[0] * dt;
                e[30] += f[1] * dt;
            } else {
                st[ST_IMPULSE_OPEN] = 0.0;
            }
        }
    }
    free(arg); free(res); free(iw); free(work); free(jac);
    return code;
}
