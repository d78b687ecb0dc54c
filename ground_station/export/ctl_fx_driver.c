/* ctl_fx_driver.c: the test and bench driver of a ctl_fx export (not part of an export).
 * Compiled with ctl_fx.c into a shared library (ground_station/export/toolchain.py) and
 * called through ctypes (ground_station/export/driver.py): whole arrays per call, and the
 * bench loop timed in C, so neither Python nor ctypes is inside what is measured. */
#define _POSIX_C_SOURCE 199309L
#include <time.h>

#include "ctl_fx.h"

static ctl_fx_t drv;
/* the bench's results go here, so the compiler cannot drop the loop */
volatile int64_t drv_sink;

void drv_reset(void)
{
    ctl_fx_init(&drv);
}

/* one tick in the engine's formats; sig[6] = r_f e_r e_syn e_c u saturated */
int64_t drv_step_q(int64_t ref_q32, int64_t pos_q32, int64_t *sig)
{
    int64_t u = ctl_fx_step_q(&drv, ref_q32, pos_q32);
    sig[0] = drv.r_f;
    sig[1] = drv.e_r;
    sig[2] = drv.e_syn;
    sig[3] = drv.e_c;
    sig[4] = drv.u;
    sig[5] = drv.saturated;
    return u;
}

/* n ticks from the current state; sig (n x 6, or 0) as drv_step_q */
void drv_run_q(const int64_t *ref_q32, const int64_t *pos_q32, long n, int64_t *u, int64_t *sig)
{
    long k;
    int64_t tmp[6];
    for (k = 0; k < n; ++k)
        u[k] = drv_step_q(ref_q32[k], pos_q32[k], sig ? sig + 6 * k : tmp);
}

/* n ticks through the um / uV API */
void drv_run_um(const int32_t *ref_um, const int32_t *pos_um, long n, int32_t *u_uv)
{
    long k;
    for (k = 0; k < n; ++k)
        u_uv[k] = ctl_fx_step(&drv, ref_um[k], pos_um[k]);
}

static double now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

/* best of `repeats` runs of n ticks from a reset state: ns per tick */
double drv_bench_ns(const int64_t *ref_q32, const int64_t *pos_q32, long n, int repeats)
{
    double best = -1.0;
    int rep;
    for (rep = 0; rep < repeats; ++rep) {
        int64_t acc = 0;
        double t0, dt;
        long k;
        ctl_fx_init(&drv);
        t0 = now_ns();
        for (k = 0; k < n; ++k)
            acc ^= ctl_fx_step_q(&drv, ref_q32[k], pos_q32[k]);
        dt = now_ns() - t0;
        drv_sink = acc;
        if (best < 0.0 || dt < best)
            best = dt;
    }
    return best / (double)n;
}
