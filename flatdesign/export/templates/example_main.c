/* Closed-loop example for the flatdesign C export: the design's own scenario (its reference,
 * initial state and duration) on plant "$plant_name". The controller runs in fd_real
 * (flatdesign_controller.h). The world is simulated in double by fd_example_plant.c: the plant
 * (generated from flatdesign.simulation.simulator.plant_step_function: $integrator per sample,
 * actuators held, the integrator `flatdesign simulate` uses) and the reference (generated
 * from the design's Reference.casadi_jet, the expression fd_reference evaluates in fd_real;
 * firmware calls fd_reference). In double precision this program prints the final and maximum
 * errors `flatdesign simulate` reports for the design; with --float it shows what the float
 * controller achieves against the exact reference.
$scenario_notes *
 * Build: make example (in the export directory), or
 *   cc -std=c99 -O2 -I.. main.c fd_example_plant.c ../flatdesign_controller.c ../fd_controller_gen.c -lm
 * Usage: ./fd_example [duration_s]    (default FD_EXAMPLE_DURATION, the design's): a finite
 *   number of seconds > 0, at most FD_EXAMPLE_MAX_SAMPLES - 1 samples; anything else is refused
 *   with one line on stderr and exit status 2.
 * make pil runs this program on an emulated Cortex-M4F (see ../pil/Makefile).
 *
 * Output protocol "fd-example 1" (parsed by flatdesign.export.pil), on stdout:
 *   - comment lines start with '#'; the first line is "# fd-example 1", and
 *     "# columns: NAME[UNIT] ..." names the data columns before the first data line;
 *   - data lines: one whitespace-separated number per column, at samples
 *     k = 0, N, 2N, ... (N = FD_EXAMPLE_PRINT_EVERY, 0: none): k, t = k Ts, the
 *     plant state at t, the actuator commands computed from it, then err, the
 *     flat-output error norm at t. double values are printed with %.17g and fd_real
 *     values with FD_REAL_FMT (%.17g, or %.9g with --float): both round-trip;
 *   - the last line of a complete run is the summary: "summary" then NAME=VALUE
 *     fields (samples, final_error and max_error, saturated and singular
 *     sample counts).
 * Exit status 0, 1 on a bad input to the step (no summary then) or a
 * non-finite error, 2 on a bad duration (no output on stdout then).
 * Compile-time settings: -DFD_EXAMPLE_DURATION=60 (simulated s),
 * -DFD_EXAMPLE_PRINT_EVERY=10 (samples between data lines). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "flatdesign_controller.h"
#include "fd_example_plant.h"

#ifndef FD_EXAMPLE_DURATION
#define FD_EXAMPLE_DURATION $duration /* s, the design's duration */
#endif
#ifndef FD_EXAMPLE_PRINT_EVERY
#define FD_EXAMPLE_PRINT_EVERY 0 /* samples between data lines; 0: summary only */
#endif
#if FD_REAL_IS_FLOAT
#define FD_REAL_FMT "%.9g"
#else
#define FD_REAL_FMT "%.17g"
#endif
#define FD_EX_SZ(n) ((n) + 1) /* C99 has no zero-length arrays */
/* Most samples of one run: the sample counter fits a long of 32 bits (the Cortex-M4's). */
#define FD_EXAMPLE_MAX_SAMPLES 2147483647L

/* The design's initial plant state$zeta_comment. */
static const double fd_example_x0[FD_PLANT_STATE_SIZE] = {$x0};
$zeta0_definition/* Where each flat output sits in the plant state. */
static const int fd_example_flat_index[FD_FLAT_OUTPUTS] = {$flat_index};

/* One sample of the plant: RK4 with the actuator commands held. */
static void fd_example_plant_step(double x[FD_PLANT_STATE_SIZE], const fd_real act[FD_ACTUATORS])
{
    double a[FD_ACTUATORS], x_next[FD_PLANT_STATE_SIZE];
    const double *arg[FD_EX_SZ(fdsim_plant_step_SZ_ARG)];
    double *res[FD_EX_SZ(fdsim_plant_step_SZ_RES)];
    casadi_int iw[FD_EX_SZ(fdsim_plant_step_SZ_IW)];
    double w[FD_EX_SZ(fdsim_plant_step_SZ_W)];
    int i;
    for (i = 0; i < FD_ACTUATORS; ++i) {
        a[i] = (double)act[i];
    }
    arg[0] = x;
    arg[1] = a;
    res[0] = x_next;
    (void)fdsim_plant_step(arg, res, iw, w, 0);
    for (i = 0; i < FD_PLANT_STATE_SIZE; ++i) {
        x[i] = x_next[i];
    }
}

/* The design's reference at time t, in double. */
static void fd_example_reference(double t, double ref[FD_REF_SIZE])
{
    const double *arg[FD_EX_SZ(fdsim_reference_SZ_ARG)];
    double *res[FD_EX_SZ(fdsim_reference_SZ_RES)];
    casadi_int iw[FD_EX_SZ(fdsim_reference_SZ_IW)];
    double w[FD_EX_SZ(fdsim_reference_SZ_W)];
    arg[0] = &t;
    res[0] = ref;
    (void)fdsim_reference(arg, res, iw, w, 0);
}

/* The design's disturbance of the command at time t$disturbance_comment. */
static void fd_example_disturbance(double t, fd_real d[FD_FLAT_OUTPUTS])
{
$disturbance_code}

/* The run's duration: argv[1] or FD_EXAMPLE_DURATION; 0 (after one line on stderr) if it is not a
 * finite number > 0 whose samples fit FD_EXAMPLE_MAX_SAMPLES (the sample count would overflow). */
static int fd_example_duration(int argc, char **argv, double *duration)
{
    const double most = (double)(FD_EXAMPLE_MAX_SAMPLES - 1) * (double)FD_SAMPLE_TIME;
    const char *text = "FD_EXAMPLE_DURATION";
    double d = (double)FD_EXAMPLE_DURATION;
    int parsed = 1;
    if (argc > 2) {
        fprintf(stderr, "fd_example: expected at most one argument (duration_s), got %d\n", argc - 1);
        return 0;
    }
    if (argc == 2) {
        char *end = argv[1];
        text = argv[1];
        d = strtod(argv[1], &end);
        parsed = end != argv[1] && *end == '\0';
    }
    if (!parsed || !(d > 0.0 && d <= most)) { /* NaN compares false: refused too */
        fprintf(stderr, "fd_example: duration_s: expected a finite number of seconds > 0 and at most %.17g, "
                "got '%s'\n", most, text);
        return 0;
    }
    *duration = d;
    return 1;
}

int main(int argc, char **argv)
{
    const double ts = (double)FD_SAMPLE_TIME;
    double duration = 0.0;
    long samples;
    double x[FD_PLANT_STATE_SIZE], ref_d[FD_REF_SIZE], err = 0.0, err_max = 0.0;
    fd_state state;
    fd_real xm[FD_PLANT_STATE_SIZE], ref[FD_REF_SIZE], dist[FD_FLAT_OUTPUTS], act[FD_ACTUATORS];
    long k, saturated = 0, singular = 0;
    int i;

    if (!fd_example_duration(argc, argv, &duration)) {
        return 2;
    }
    samples = (long)floor(duration / ts + 0.5) + 1; /* t = 0, Ts, ..., duration */
    printf("# fd-example 1\n# plant $plant_name, %s precision, Ts=%g s, %g s\n",
           FD_REAL_IS_FLOAT ? "float" : "double", ts, duration);
    printf("%s\n", "# columns: k t[s] $columns err[$error_unit]");
    for (i = 0; i < FD_PLANT_STATE_SIZE; ++i) {
        x[i] = fd_example_x0[i];
    }
    fd_init_state(&state, $zeta0_argument);
    for (k = 0; k < samples; ++k) {
        const double t = (double)k * ts;
        int code;
        fd_example_reference(t, ref_d);
        fd_example_disturbance(t, dist);
        err = 0.0;
        for (i = 0; i < FD_FLAT_OUTPUTS; ++i) {
            const double e = x[fd_example_flat_index[i]] - ref_d[i];
            err += e * e;
        }
        err = sqrt(err);
        if (err > err_max) err_max = err;
        for (i = 0; i < FD_PLANT_STATE_SIZE; ++i) {
            xm[i] = (fd_real)x[i];
        }
        for (i = 0; i < FD_REF_SIZE; ++i) {
            ref[i] = (fd_real)ref_d[i];
        }
        code = fd_step_plant_disturbed(&state, xm, ref, dist, act);
        if (code == FD_BAD_INPUT) {
            fprintf(stderr, "fd_step_plant: bad input at sample %ld\n", k);
            return 1;
        }
#if FD_EXAMPLE_PRINT_EVERY > 0
        if (k % FD_EXAMPLE_PRINT_EVERY == 0) {
            printf("%ld %.17g", k, t);
            for (i = 0; i < FD_PLANT_STATE_SIZE; ++i) printf(" %.17g", x[i]);
            for (i = 0; i < FD_ACTUATORS; ++i) printf(" " FD_REAL_FMT, (double)act[i]);
            printf(" %.17g\n", err);
        }
#endif
        saturated += (code & FD_SATURATED) != 0;
        singular += (code & FD_SINGULAR) != 0;
        fd_example_plant_step(x, act);
    }
    printf("# %.1f s: final error %.3e, max error %.3e, saturated %ld, singular %ld samples\n",
           duration, err, err_max, saturated, singular);
    printf("summary samples=%ld final_error=%.17g max_error=%.17g saturated=%ld singular=%ld\n",
           samples, err, err_max, saturated, singular);
    return isfinite(err) ? 0 : 1;
}
