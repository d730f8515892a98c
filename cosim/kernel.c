/*
 * The master's Gauss-Seidel step loop in C (cosim/kernel.py compiles and loads it).
 *
 * Exactly the loop of Master.run with order="gauss-seidel": at each communication point
 * t0 + k h the units are evaluated in feedthrough order (early inputs set, outputs read), the
 * late inputs are set, the recorded slots are copied, and every unit steps. The FMU calls go
 * straight to the functions fmpy loaded; Python is only called back by the FMUs' loggers.
 * The loop stops at the first call that does not return fmi2OK or fmi2Warning and reports
 * where: the step index, the unit and which call.
 */
#include <stddef.h>

typedef int (*set_real_fn)(void *, const unsigned int *, size_t, const double *);
typedef int (*get_real_fn)(void *, const unsigned int *, size_t, double *);
typedef int (*do_step_fn)(void *, double, double, int);

typedef struct {
    void *component;
    set_real_fn set_real;
    get_real_fn get_real;
    do_step_fn do_step;
    size_t n_early;
    const unsigned int *early_vr;
    const long *early_src;
    size_t n_late;
    const unsigned int *late_vr;
    const long *late_src;
    size_t n_out;
    const unsigned int *out_vr;
    long out_start;
} unit_t;

enum { CALL_SET_REAL = 1, CALL_GET_REAL = 2, CALL_DO_STEP = 3 };

typedef struct {
    long k;      /* step index of the failing call */
    int unit;    /* index into the units array (feedthrough order) */
    int call;    /* CALL_* */
    int status;  /* its fmi2Status */
} failure_t;

static int set_from(const unit_t *u, size_t n, const unsigned int *vr, const long *src, const double *buf,
                    double *scratch) {
    size_t i;
    for (i = 0; i < n; i++) scratch[i] = buf[src[i]];
    return u->set_real(u->component, vr, n, scratch);
}

#define FAIL(kk, uu, cc, st) do { f->k = (kk); f->unit = (uu); f->call = (cc); f->status = (st); return (st); } while (0)

/* Master.exchange at point k: outputs read in feedthrough order, each unit's early inputs set
 * before its outputs are read, then the late inputs. 0, or the failing call's status in f. */
static int exchange(const unit_t *units, int n_units, double *buf, double *scratch, long k, failure_t *f) {
    int j, st;
    for (j = 0; j < n_units; j++) {
        const unit_t *u = &units[j];
        if (u->n_early && (st = set_from(u, u->n_early, u->early_vr, u->early_src, buf, scratch)) > 1)
            FAIL(k, j, CALL_SET_REAL, st);
        if (u->n_out && (st = u->get_real(u->component, u->out_vr, u->n_out, buf + u->out_start)) > 1)
            FAIL(k, j, CALL_GET_REAL, st);
    }
    for (j = 0; j < n_units; j++) {
        const unit_t *u = &units[j];
        if (u->n_late && (st = set_from(u, u->n_late, u->late_vr, u->late_src, buf, scratch)) > 1)
            FAIL(k, j, CALL_SET_REAL, st);
    }
    return 0;
}

/* One exchange (the master's in initialisation mode): 0, or the failing call's status in f. */
int exchange_gauss_seidel(const unit_t *units, int n_units, double *buf, double *scratch, failure_t *f) {
    int st = exchange(units, n_units, buf, scratch, 0, f);
    if (!st) f->status = 0;
    return st;
}

/* Communication points k0 .. k1 (inclusive): exchange and record at each, step after each but
 * the last one when it is n (the stop). data holds n_rec values per point, row k - k0. */
int run_gauss_seidel(const unit_t *units, int n_units, double *buf, double *scratch, double t0, double h,
                     long k0, long k1, long n, const long *rec, size_t n_rec, double *data, failure_t *f) {
    long k;
    int j, st;
    size_t i;
    for (k = k0; k <= k1; k++) {
        if ((st = exchange(units, n_units, buf, scratch, k, f)) != 0) return st;
        double *row = data + (k - k0) * (long)n_rec;
        for (i = 0; i < n_rec; i++) row[i] = buf[rec[i]];
        if (k == n) break;
        double t = t0 + (double)k * h;  /* from the step count: no accumulated drift */
        for (j = 0; j < n_units; j++) {
            const unit_t *u = &units[j];
            if ((st = u->do_step(u->component, t, h, 1)) > 1) FAIL(k, j, CALL_DO_STEP, st);
        }
    }
    f->status = 0;
    return 0;
}
