/*
 * master.c - the native inner loop of the co-simulation master (docs/architecture.md, contract 6).
 *
 * The Python orchestrator (orchestrator/cosim/master.py) checks a system description, decides
 * everything (which value is read from which FMU, in which order, the signal tables, the
 * event times) and configures this loop through the exo_master_* functions; the loop then
 * runs without Python:
 *
 *  - FMU binaries (FMI 2.0, and FMI 3.0 through the adapters of fmi3_adapter.c behind the
 *    same call table, fmi_api.h) are loaded with dlopen and called directly;
 *  - the continuous states of all Model Exchange FMUs form one vector integrated by
 *    SUNDIALS CVODE (BDF, Newton iteration, dense direct linear solver, difference-quotient
 *    Jacobian), with the event indicators of all ME FMUs as CVODE root functions (state
 *    events), fmi2CompletedIntegratorStep after every internal step (step events), and the
 *    FMUs' next event times, the table breakpoints of zero-order-hold signals and the sample
 *    instants of the Co-Simulation FMUs as stop times (time events);
 *  - Co-Simulation FMUs are stepped at their sample instants t0 + k h (integer k, no drift)
 *    with the inputs at that instant; their outputs are held (zero-order hold) until their
 *    next step (exo_master_set_cs_outputs: held from t, the default, or read before the
 *    step as the values at t); no step goes past the stop time: the last one is shortened
 *    to end on it, and none is made at it;
 *  - an FMU that asks to terminate (terminateSimulation of fmi2NewDiscreteStates /
 *    fmi3UpdateDiscreteStates or of CompletedIntegratorStep; fmi2DoStep returning
 *    fmi2Discard with fmi2GetBooleanStatus(fmi2Terminated), fmi3DoStep's
 *    terminateSimulation) ends the run where it got to, with the outputs there and the
 *    reason (exo_master_stop_reason); a failure ends it with the rows recorded so far, the
 *    message naming the FMU, the FMI function by its version's own name, the status in
 *    words and the FMU's last message (exo_master_error), and the time
 *    (exo_master_error_time);
 *  - signals and noise are tables (time, value) interpolated by zero-order hold or linearly;
 *  - the requested variables are written at the output instants t0 + j dt_out into a
 *    row-major array the caller owns (values at an event instant are the ones after it);
 *  - scheduled parameter changes (time, FMU, value reference, value) are time events: for a
 *    Model Exchange FMU the tunable parameter is set with fmi2SetReal/Integer/Boolean in event
 *    mode at exactly that time, for a Co-Simulation FMU before its first step at or after it.
 *
 * Speed (options, all on by default; exo_master_set_options(m, 0) restores the plain path,
 * kept for comparison in bench/bench_master.py):
 *  - OPT_STATE_SLOTS: an output that is a continuous state of its ME FMU is read from the
 *    state vector instead of fmi2GetReal (which would make the FMU evaluate its model at
 *    every read and again after its inputs are set);
 *  - OPT_CACHE: fmi2SetTime/SetContinuousStates and the schedule are skipped when the FMUs
 *    are already at that (t, x) (CVODE evaluates the root functions at the point of the step
 *    it just accepted, and fmi2CompletedIntegratorStep wants the same point), and an input
 *    is written only when its value changed;
 *  - OPT_MERGE_EVENTS: when the only event at a stop time is a Co-Simulation sample, one ME
 *    event iteration and one solver restart follow the sample (not one before and one after
 *    it), and none at all when no value the ME FMUs see changed;
 *  - OPT_JAC_CACHE: the difference-quotient Jacobian (the same formula as CVODE's, our own
 *    callback) is kept across the solver restarts at the samples while it is younger than 50
 *    steps, as CVODE keeps it between its own re-evaluations (msbj); a convergence failure
 *    after a restart makes a fresh one;
 *  - OPT_INIT_STEP: after a restart at a sample or time event (not a state or step event,
 *    where the FMU may re-initialise its states) the first step is the largest step of the
 *    previous segment (CVodeSetInitStep) instead of CVODE's initial-step estimate (which costs RHS
 *    evaluations; the first accepted step of the previous segment as the start was tried
 *    too: it is small, the step-size growth limit keeps the whole segment small, twice the
 *    steps);
 *  - OPT_SAMPLED_READS: an ME output that feeds only Co-Simulation inputs is read at the
 *    sample instants (before the CS FMUs' inputs are written), not in the continuous
 *    schedule: a CS FMU sees it only then, and reading it at every right-hand side makes the
 *    ME FMU evaluate its model once for the read and again after its other inputs are set.
 *    It saves those model evaluations, not RHS evaluations: on thesis.admittance_constant
 *    with the ode23s pair (auto) `.venv/bin/python bench/bench_master.py --stop 20` prints
 *    7.42 RHS evaluations per sample, and the same with the option off.
 * Tried and left out: not restarting CVODE at a changed sample (its error control then cuts
 * the steps: 8.5 steps per 1 ms sample instead of 4.3 on thesis.admittance_constant), and
 * ARKODE's ESDIRK 3(2) (ARK324L2SA, one-step, so nothing to rebuild after a restart; with the
 * same Jacobian reuse): 1.6 steps per sample but 18-19 RHS evaluations (Newton on three
 * implicit stages), no faster than the BDF path here (22-27x vs 27-31x CPU time).
 *
 * Solvers (exo_master_set_solver): CVODE (above), or a one-step Rosenbrock-W method
 * (rosw.c: ROS34PW2, order 3, or the ode23s pair, order 2) for systems with sampled
 * controllers: it carries nothing across the jumps of the held controller outputs but its
 * step size, so nothing restarts at a sample; the difference-quotient Jacobian is reused
 * across samples (W-methods keep their order with any matrix) and remade when a step is
 * rejected with an old one; output instants inside a step are read from the ode23s pair's
 * continuous extension (rosw_dense), with ROS34PW2 (none here) they end a step;
 * state events are located inside an accepted step by the Illinois method on re-steps from
 * its start.  OPT_CONT_INPUTS (with a Rosenbrock-W solver): after a sample that changed only
 * continuous-time Real inputs of the ME FMUs, no event iteration (FMI 2.0 allows setting
 * them in continuous-time mode) unless an event indicator changed sign through the new
 * inputs.  Absolute tolerances are atol times each state's nominal (both solvers).
 * Measured on thesis.admittance_constant (`.venv/bin/python bench/bench_master.py --stop 20`):
 * before the issue-12 plant correction CVODE took 4 steps and a restart per 1 ms sample
 * (~50x real time) and ode23s 1.3 steps (~250x); on the corrected plant (stiffer loop) the
 * bench prints 1.81 steps and 7.42 RHS evaluations per sample for ode23s, 100-170x real time
 * on a loaded 2-core machine (December 2026).  The bench prints the current figures; these
 * are not asserted anywhere.
 *
 * Values pass through "slots" (doubles): an output read from an FMU lands in a slot, an
 * input port writes slot + signal table + noise table to an FMU input.  The continuous
 * schedule is the sequence of reads and writes for the ME FMUs in an order where every
 * value is read after everything it depends on (no algebraic loop; checked in Python).
 */
#define _POSIX_C_SOURCE 200809L

#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi_api.h"
#include "rosw.h"

#include <cvode/cvode.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_context.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>

#define EXO_API __attribute__((visibility("default")))
#define ERR_LEN 2048

enum { KIND_ME = 0, KIND_CS = 1 };
enum { TYPE_REAL = 0, TYPE_INTEGER = 1, TYPE_BOOLEAN = 2,
       TYPE_REAL_ELEMENT = 3 };      /* an element of a Float64 array (FMI 3.0): its "value
                                         reference" is the master's element number, see
                                         exo_master_add_array */
enum { TABLE_ZOH = 0, TABLE_LINEAR = 1 };
enum {
    OPT_STATE_SLOTS = 1,
    OPT_CACHE = 2,
    OPT_MERGE_EVENTS = 4,
    OPT_JAC_CACHE = 8,
    OPT_INIT_STEP = 16,
    OPT_CONT_INPUTS = 32,
    OPT_SAMPLED_READS = 64,
    OPT_ALL = 127
};
enum { SOLVER_CVODE = 0, SOLVER_ROS34PW2 = 1, SOLVER_ROS23 = 2 };
#define JAC_MAX_AGE 50              /* steps, CVODE's default msbj (CVLS_MSBJ = 51) */


typedef struct {
    int type;
    unsigned vr;
    double value;
} StartValue;

struct Master;

typedef struct {
    struct Master *master;
    char name[128];
    char lib_path[1024];
    char identifier[256];
    char guid[256];
    char resource_uri[1100];
    int kind;
    size_t nx, nz;
    size_t x_off, z_off;
    double period;                /* CS: sample period */
    long long k_step;             /* CS: index of the next sample instant */
    void *lib;
    Fmi2Api api;
    fmi2Component c;
    fmi2CallbackFunctions cb;
    StartValue *starts;
    size_t n_starts, cap_starts;
    int initialized;
    double next_event_time;       /* ME: FMU time event, INFINITY if none */
    int fmi3;                     /* an FMI 3.0 FMU: api holds the fmi3_adapter.c adapters */
    void *fns3;                   /* FMI 3.0: its functions (fmi3_adapter_load) */
    int cs_step_end;              /* CS: the outputs after DoStep(t, h) are the values at t + h
                                     (read before the step at t + h), not the answer to the
                                     sample at t held from t (exo_master_set_cs_outputs) */
    int failed;                   /* the worst status it returned: fmi2Error (no more calls
                                     but fmi2FreeInstance) or fmi2Fatal (none at all) */
    int terminated;               /* CS: it asked to terminate (no more steps or inputs) */
} Fmu;

typedef struct {
    double *t, *v;
    size_t n;
    int mode;
    size_t cursor;
} Table;

/* A Float64 array variable of an FMI 3.0 FMU, read and written whole; its elements are the
   master's element numbers first .. first + n - 1 (TYPE_REAL_ELEMENT references).  Writes
   of some elements send the whole array: the others from `value` (the start values, then
   whatever the master wrote last). */
typedef struct {
    int fmu;
    unsigned vr;
    size_t n, first;
    double *value;
} ArrayVar;

typedef struct {
    int fmu;
    unsigned vr;
    int type;
} Ref;

typedef struct {
    Ref ref;
    int src_slot, table, noise;   /* -1: none */
    int discrete;                 /* a discrete-time input (set only in event mode) */
} Port;

typedef struct {
    double t;
    Ref ref;
    double value;
    int done;
} ParamEvent;

/* Reads of a list of variables grouped by FMU and type, so that each group is one
   fmi2Get* call (FMI calls cost more than the copying): order[k] is the position in the list
   of the k-th read, groups [start[g], start[g + 1]) share fmu[g] and type[g]. */
typedef struct {
    size_t n, n_groups;
    size_t *order;
    fmi2ValueReference *vr;
    size_t *start;
    int *fmu, *type;
} ReadPlan;

/* Writes queued for one FMU and type, sent as one fmi2Set* call (batch_flush). */
#define BATCH_MAX 32
typedef struct {
    int fmu, type;
    size_t n;
    fmi2ValueReference vr[BATCH_MAX];
    double v[BATCH_MAX];
    int port[BATCH_MAX];
} WriteBatch;

struct Master {
    char error[ERR_LEN];
    double error_time;            /* the time of the failing call (NAN: not known) */
    char stop_reason[ERR_LEN];    /* why the run ended before its stop time ("" if it did
                                     not): an FMU asked to terminate */
    char last_log[ERR_LEN];
    int last_log_fmu;             /* the FMU that logged last_log */
    ArrayVar *arrays;
    size_t n_arrays, cap_arrays;
    size_t *element_array;        /* element number -> its array */
    size_t n_elements, cap_elements;
    double *rec_cache;            /* rec_plan order: the recorded values of CS FMUs with
                                     cs_step_end, read at their communication points */
    Fmu *fmus;
    size_t n_fmus, cap_fmus;
    Table *tables;
    size_t n_tables, cap_tables;
    Ref *slots;                   /* which variable a slot is read from */
    int *slot_state;              /* index of the slot's variable among its FMU's states,
                                     -1 when it is not a state */
    double *slot_value;
    size_t n_slots, cap_slots, cap_slot_state;
    Port *ports;
    size_t n_ports, cap_ports;
    int *schedule;                /* >= 0: read slot; < 0: write port (-op - 1) */
    size_t n_schedule;
    Ref *records;
    size_t n_records, cap_records;
    double *event_times;          /* sorted time events (breakpoints of ZOH signals) */
    size_t n_event_times, event_cursor;
    ParamEvent *param_events;     /* scheduled parameter changes, sorted by time */
    size_t n_param_events, cap_param_events;
    int left_limit;               /* ZOH lookups take the left limit (inside a segment) */
    double seg_t0;                /* start of the current segment: the right limit there */
    int opt;                      /* OPT_* bits */
    int solver;                   /* SOLVER_*: CVODE (BDF) or a Rosenbrock-W method */
    int me_continuous;            /* the ME FMUs are in continuous-time mode: Integer and
                                     Boolean (discrete) inputs may not be set, they change
                                     only in the event iterations */
    /* run state */
    size_t nx, nz;
    double *zbuf;
    const double *cur_x;          /* the states the ME FMUs hold (NULL: unknown) */
    int cont_valid;               /* the ME FMUs are at (cont_t, cont_x), schedule run */
    double cont_t;
    double *cont_x;
    double *port_last;            /* last value written to each port */
    unsigned char *port_known;
    void *cvode;                  /* for the Jacobian callback */
    double *jac_cache;            /* nx * nx, column-major */
    int jac_valid;
    long long jac_age;            /* accepted steps since the cached Jacobian was made */
    double *jac_tmp;
    Rosw *rosw;                   /* SOLVER_ROSW */
    double *f0;                   /* f(t, x) at the start of a ROSW step */
    double *g_old, *g_new;        /* event indicators at the last accepted point, trial */
    double *x_save;               /* ROSW: the step's start while a root is located */
    ReadPlan rec_plan;            /* the recorded variables, one get call per FMU and type */
    ReadPlan cs_plan;             /* the slots read from CS FMUs, likewise */
    ReadPlan sampled_plan;        /* OPT_SAMPLED_READS: ME slots read at the samples only */
    unsigned char *slot_sampled;  /* per slot: in sampled_plan (not read by the schedule) */
    double *plan_buf;             /* values of a plan in its order (max of both sizes) */
    long long n_rhs, n_roots_calls, n_steps, n_state_events, n_step_events, n_time_events,
        n_cs_steps, n_reinit, n_jac, n_jac_reused, n_event_iterations, n_param_events_done,
        n_err_fails, n_conv_fails, n_skipped_iterations;
};

typedef struct Master Master;

/* ---- errors and logging --------------------------------------------------------------- */

/* The error message; an FMU's last warning or error message (logged by the FMU the message
   is about, if fmu >= 0) is appended as the reason it gave. */
static void set_error_fmu(Master *m, int fmu, const char *fmt, ...)
{
    va_list ap;
    char buf[ERR_LEN];
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    if (m->last_log[0] && (fmu < 0 || m->last_log_fmu == fmu)) {
        snprintf(m->error, sizeof m->error, "%.1000s; the FMU's message: %.1000s", buf,
                 m->last_log);
    } else if (fmu >= 0) {
        snprintf(m->error, sizeof m->error, "%.1900s (the FMU logged no message)", buf);
    } else {
        snprintf(m->error, sizeof m->error, "%s", buf);
    }
}

#define set_error(m, ...) set_error_fmu((m), -1, __VA_ARGS__)

static void fmu_logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                       fmi2String category, fmi2String message, ...)
{
    Fmu *f = (Fmu *)env;
    va_list ap;
    char text[ERR_LEN / 2];
    (void)category;
    if (f == NULL || status < fmi2Warning) return;
    va_start(ap, message);
    vsnprintf(text, sizeof text, message ? message : "", ap);
    va_end(ap);
    snprintf(f->master->last_log, sizeof f->master->last_log, "%s: %s",
             instance ? instance : f->name, text);
    f->master->last_log_fmu = (int)(f - f->master->fmus);
}

/* The FMI 2.0 functions behind the calls of the table (fmi_api.h); FMI 3.0 FMUs name
   theirs through fmi3_adapter_call_name. */
static const char *const FMI2_CALL_NAMES[EXO_CALL_COUNT] = {
    "fmi2Instantiate", "fmi2FreeInstance", "fmi2SetupExperiment",
    "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
    "fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean", "fmi2SetReal", "fmi2SetInteger",
    "fmi2SetBoolean", "fmi2SetTime", "fmi2SetContinuousStates", "fmi2GetContinuousStates",
    "fmi2GetNominalsOfContinuousStates", "fmi2GetDerivatives", "fmi2GetEventIndicators",
    "fmi2EnterEventMode", "fmi2NewDiscreteStates", "fmi2EnterContinuousTimeMode",
    "fmi2CompletedIntegratorStep", "fmi2DoStep", "fmi2GetBooleanStatus", "fmi2GetRealStatus",
};

static const char *call_name(const Fmu *f, ExoFmiCall call)
{
    if (f->fmi3) return fmi3_adapter_call_name(call, f->kind == KIND_ME);
    return call >= 0 && call < EXO_CALL_COUNT ? FMI2_CALL_NAMES[call] : "an FMI 2.0 function";
}

/* "fmi3Error" and what it means for the run */
static void status_text(const Fmu *f, fmi2Status st, char *buf, size_t len)
{
    static const char *const names[] = {"OK", "Warning", "Discard", "Error", "Fatal",
                                        "Pending"};
    static const char *const meaning[] = {
        "", "", "the FMU could not carry out the call",
        "the call failed",
        "the FMU failed fatally: none of its instances can be used any more",
        "the FMU wants to finish the step asynchronously, which the master does not do"};
    const int k = (int)st;
    if (k < 0 || k > 5) {
        snprintf(buf, len, "the status %d, which FMI %s does not define", k,
                 f->fmi3 ? "3.0" : "2.0");
        return;
    }
    snprintf(buf, len, "%s%s (%s)", f->fmi3 ? "fmi3" : "fmi2", names[k], meaning[k]);
}

/* Remember how badly an FMU failed (what may still be called at the end of the run). */
static void note_status(Fmu *f, fmi2Status st)
{
    if (st >= fmi2Error && st <= fmi2Fatal && (int)st > f->failed) f->failed = (int)st;
}

/* 0, or -1 with the message "FMU 'NAME': fmi3DoStep failed at t = ... with fmi3Error (...)"
   when the call returned worse than a warning. */
static int check(Master *m, Fmu *f, fmi2Status st, ExoFmiCall call, double t)
{
    char what[160];
    if (st <= fmi2Warning) return 0;
    note_status(f, st);
    status_text(f, st, what, sizeof what);
    set_error_fmu(m, (int)(f - m->fmus), "FMU '%s': %s failed at t = %.9g with %s", f->name,
                  call_name(f, call), t, what);
    m->error_time = t;
    return -1;
}

#define CHECK(f, call, expr, t) \
    do { if (check(m, (f), (expr), (call), (t))) return -1; } while (0)

/* ---- growable arrays ------------------------------------------------------------------ */

static int grow(void **p, size_t *cap, size_t need, size_t size)
{
    void *q;
    size_t ncap;
    if (need <= *cap) return 0;
    ncap = *cap ? 2 * *cap : 8;
    while (ncap < need) ncap *= 2;
    q = realloc(*p, ncap * size);
    if (!q) return -1;
    *p = q;
    *cap = ncap;
    return 0;
}

/* ---- public configuration API --------------------------------------------------------- */

EXO_API Master *exo_master_new(void)
{
    Master *m = (Master *)calloc(1, sizeof(Master));
    if (m) {
        m->opt = OPT_ALL;
        m->error_time = NAN;
        m->last_log_fmu = -1;
    }
    return m;
}

/* The FMU added as index fmu is an FMI 3.0 FMU (version 3) or FMI 2.0 (2, the default);
   for FMI 3.0 the resource argument of exo_master_add_fmu is the resources directory path
   (with a trailing slash) instead of a file URI.  -1 for a bad index or version. */
EXO_API int exo_master_set_fmi_version(Master *m, int fmu, int version)
{
    if (fmu < 0 || (size_t)fmu >= m->n_fmus || (version != 2 && version != 3)) {
        set_error(m, "FMU index %d or FMI version %d out of range", fmu, version);
        return -1;
    }
    m->fmus[fmu].fmi3 = version == 3;
    return 0;
}

/* OPT_* bits (default OPT_ALL; 0 = the plain path). */
EXO_API void exo_master_set_options(Master *m, int options)
{
    m->opt = options & OPT_ALL;
}

/* SOLVER_CVODE (default), SOLVER_ROS34PW2 or SOLVER_ROS23; -1 for an unknown solver. */
EXO_API int exo_master_set_solver(Master *m, int solver)
{
    if (solver != SOLVER_CVODE && solver != SOLVER_ROS34PW2 && solver != SOLVER_ROS23) {
        set_error(m, "unknown solver %d (0: CVODE, 1: Rosenbrock-W ROS34PW2, 2: ROS23)",
                  solver);
        return -1;
    }
    m->solver = solver;
    return 0;
}

EXO_API const char *exo_master_error(const Master *m)
{
    return m->error;
}

/* The time of the FMI call the last error is about (NAN when it is not about one). */
EXO_API double exo_master_error_time(const Master *m)
{
    return m->error_time;
}

/* Why the last run ended before its stop time: "FMU 'NAME' asked to terminate ..." ("" if
   it ran to the stop time). */
EXO_API const char *exo_master_stop_reason(const Master *m)
{
    return m->stop_reason;
}

/* A Co-Simulation FMU's outputs: step_end = 0 (default), the outputs after DoStep(t, h) are
   its answer to the sample at t, held from t on (a sampled controller: computed at the
   sample, output from the sample); step_end = 1, they are the FMU's values at t + h (FMI's
   reading, for models run as Co-Simulation): the master reads outputs at every communication
   point t after setting the inputs and before DoStep(t, h), records and passes them on from
   t, and reads them once more at the end of the run. */
EXO_API int exo_master_set_cs_outputs(Master *m, int fmu, int step_end)
{
    if (fmu < 0 || (size_t)fmu >= m->n_fmus) {
        set_error(m, "no FMU %d", fmu);
        return -1;
    }
    m->fmus[fmu].cs_step_end = step_end != 0;
    return 0;
}

/* An FMI 3.0 Float64 array variable (value reference vr, n elements in row-major order,
   start the values it starts from, n of them or NULL for zeros) of FMU fmu.  Returns the
   element number of its first element; element k is that number + k, used as the value
   reference of a TYPE_REAL_ELEMENT variable (slots, ports, records, start values,
   parameter changes).  -1 on error. */
EXO_API int exo_master_add_array(Master *m, int fmu, unsigned vr, size_t n, const double *start)
{
    ArrayVar *a;
    size_t k;
    if (fmu < 0 || (size_t)fmu >= m->n_fmus || n == 0) {
        set_error(m, "array variable: bad FMU index %d or size %zu", fmu, n);
        return -1;
    }
    if (grow((void **)&m->arrays, &m->cap_arrays, m->n_arrays + 1, sizeof(ArrayVar)) ||
        grow((void **)&m->element_array, &m->cap_elements, m->n_elements + n, sizeof(size_t)))
        return -1;
    a = &m->arrays[m->n_arrays];
    a->fmu = fmu;
    a->vr = vr;
    a->n = n;
    a->first = m->n_elements;
    a->value = (double *)calloc(n, sizeof(double));
    if (!a->value) return -1;
    if (start) memcpy(a->value, start, n * sizeof(double));
    for (k = 0; k < n; ++k) m->element_array[m->n_elements + k] = m->n_arrays;
    m->n_elements += n;
    m->n_arrays++;
    return (int)a->first;
}

EXO_API int exo_master_add_fmu(Master *m, const char *name, const char *lib_path,
                               const char *identifier, const char *guid,
                               const char *resource_uri, int kind, size_t nx, size_t nz,
                               double period)
{
    Fmu *f;
    if (grow((void **)&m->fmus, &m->cap_fmus, m->n_fmus + 1, sizeof(Fmu))) return -1;
    f = &m->fmus[m->n_fmus];
    memset(f, 0, sizeof *f);
    f->master = m;
    snprintf(f->name, sizeof f->name, "%s", name);
    snprintf(f->lib_path, sizeof f->lib_path, "%s", lib_path);
    snprintf(f->identifier, sizeof f->identifier, "%s", identifier);
    snprintf(f->guid, sizeof f->guid, "%s", guid);
    snprintf(f->resource_uri, sizeof f->resource_uri, "%s", resource_uri);
    f->kind = kind;
    f->nx = kind == KIND_ME ? nx : 0;
    f->nz = kind == KIND_ME ? nz : 0;
    f->period = period;
    f->next_event_time = INFINITY;
    if (kind == KIND_CS && !(period > 0.0)) {
        set_error(m, "FMU '%s': a Co-Simulation FMU needs a sample period > 0", name);
        return -1;
    }
    return (int)m->n_fmus++;
}

EXO_API int exo_master_set_start(Master *m, int fmu, int type, unsigned vr, double value)
{
    Fmu *f;
    if (fmu < 0 || (size_t)fmu >= m->n_fmus) return -1;
    f = &m->fmus[fmu];
    if (grow((void **)&f->starts, &f->cap_starts, f->n_starts + 1, sizeof(StartValue)))
        return -1;
    f->starts[f->n_starts].type = type;
    f->starts[f->n_starts].vr = vr;
    f->starts[f->n_starts].value = value;
    f->n_starts++;
    return 0;
}

EXO_API int exo_master_add_table(Master *m, const double *t, const double *v, size_t n,
                                 int mode)
{
    Table *tb;
    size_t k;
    if (n == 0) {
        set_error(m, "a signal table needs at least one point");
        return -1;
    }
    for (k = 1; k < n; ++k) {
        if (!(t[k] > t[k - 1])) {
            set_error(m, "signal table %zu: times must increase strictly (t[%zu] = %g)",
                      m->n_tables, k, t[k]);
            return -1;
        }
    }
    if (grow((void **)&m->tables, &m->cap_tables, m->n_tables + 1, sizeof(Table))) return -1;
    tb = &m->tables[m->n_tables];
    tb->t = (double *)malloc(n * sizeof(double));
    tb->v = (double *)malloc(n * sizeof(double));
    if (!tb->t || !tb->v) return -1;
    memcpy(tb->t, t, n * sizeof(double));
    memcpy(tb->v, v, n * sizeof(double));
    tb->n = n;
    tb->mode = mode;
    tb->cursor = 0;
    return (int)m->n_tables++;
}

/* state: the index of the variable among the FMU's continuous states (the order of
   fmi2GetContinuousStates), -1 if it is not a state. */
EXO_API int exo_master_add_slot(Master *m, int fmu, int type, unsigned vr, int state)
{
    if (grow((void **)&m->slots, &m->cap_slots, m->n_slots + 1, sizeof(Ref))) return -1;
    if (grow((void **)&m->slot_state, &m->cap_slot_state, m->n_slots + 1, sizeof(int)))
        return -1;
    m->slot_state[m->n_slots] = (fmu >= 0 && (size_t)fmu < m->n_fmus &&
                                 m->fmus[fmu].kind == KIND_ME && type == TYPE_REAL &&
                                 state >= 0 && (size_t)state < m->fmus[fmu].nx) ? state : -1;
    m->slots[m->n_slots].fmu = fmu;
    m->slots[m->n_slots].type = type;
    m->slots[m->n_slots].vr = vr;
    return (int)m->n_slots++;
}

EXO_API int exo_master_add_port(Master *m, int fmu, int type, unsigned vr, int src_slot,
                                int table, int noise)
{
    Port *p;
    if (grow((void **)&m->ports, &m->cap_ports, m->n_ports + 1, sizeof(Port))) return -1;
    p = &m->ports[m->n_ports];
    p->ref.fmu = fmu;
    p->ref.type = type;
    p->ref.vr = vr;
    p->src_slot = src_slot;
    p->table = table;
    p->noise = noise;
    p->discrete = type == TYPE_INTEGER || type == TYPE_BOOLEAN;
    return (int)m->n_ports++;
}

/* Mark a Real input port as discrete-time (variability "discrete"): an ME FMU takes a new
   value only in event mode, so a change of it after a CS sample needs an event iteration. */
EXO_API int exo_master_set_port_discrete(Master *m, int port)
{
    if (port < 0 || (size_t)port >= m->n_ports) {
        set_error(m, "no port %d", port);
        return -1;
    }
    m->ports[port].discrete = 1;
    return 0;
}

EXO_API int exo_master_set_schedule(Master *m, const int *ops, size_t n)
{
    free(m->schedule);
    m->schedule = (int *)malloc((n ? n : 1) * sizeof(int));
    if (!m->schedule) return -1;
    memcpy(m->schedule, ops, n * sizeof(int));
    m->n_schedule = n;
    return 0;
}

EXO_API int exo_master_add_record(Master *m, int fmu, int type, unsigned vr)
{
    if (grow((void **)&m->records, &m->cap_records, m->n_records + 1, sizeof(Ref))) return -1;
    m->records[m->n_records].fmu = fmu;
    m->records[m->n_records].type = type;
    m->records[m->n_records].vr = vr;
    return (int)m->n_records++;
}

EXO_API int exo_master_set_event_times(Master *m, const double *t, size_t n)
{
    free(m->event_times);
    m->event_times = (double *)malloc((n ? n : 1) * sizeof(double));
    if (!m->event_times) return -1;
    memcpy(m->event_times, t, n * sizeof(double));
    m->n_event_times = n;
    return 0;
}

/* A parameter change at time t (> the start time): value reference vr of FMU fmu. */
EXO_API int exo_master_add_param_event(Master *m, double t, int fmu, int type, unsigned vr,
                                       double value)
{
    ParamEvent *e;
    size_t k;
    if (fmu < 0 || (size_t)fmu >= m->n_fmus || !isfinite(t)) {
        set_error(m, "parameter event: bad FMU index %d or time %g", fmu, t);
        return -1;
    }
    if (grow((void **)&m->param_events, &m->cap_param_events, m->n_param_events + 1,
             sizeof(ParamEvent))) return -1;
    /* keep sorted by time (stable: equal times in the order given) */
    k = m->n_param_events;
    while (k > 0 && m->param_events[k - 1].t > t) {
        m->param_events[k] = m->param_events[k - 1];
        --k;
    }
    e = &m->param_events[k];
    e->t = t;
    e->ref.fmu = fmu;
    e->ref.type = type;
    e->ref.vr = vr;
    e->value = value;
    e->done = 0;
    m->n_param_events++;
    return 0;
}

/* ---- tables ---------------------------------------------------------------------------- */

/* Index i with t[i] <= x < t[i+1] (right limit) or t[i] < x <= t[i+1] (left limit). */
static size_t table_index(Table *tb, double x, int left)
{
    size_t i = tb->cursor;
    if (i >= tb->n) i = tb->n - 1;
    if (left) {
        while (i > 0 && !(tb->t[i] < x)) --i;
        while (i + 1 < tb->n && tb->t[i + 1] < x) ++i;
    } else {
        while (i > 0 && tb->t[i] > x) --i;
        while (i + 1 < tb->n && tb->t[i + 1] <= x) ++i;
    }
    tb->cursor = i;
    return i;
}

static double table_value(Master *m, int id, double x)
{
    Table *tb = &m->tables[id];
    size_t i;
    if (tb->n == 1 || x <= tb->t[0]) return tb->v[0];
    const int left = m->left_limit && x > m->seg_t0;
    if (x >= tb->t[tb->n - 1] && !(left && x == tb->t[tb->n - 1]))
        return tb->v[tb->n - 1];
    i = table_index(tb, x, left);
    if (tb->mode == TABLE_ZOH || i + 1 >= tb->n) return tb->v[i];
    {
        const double w = (x - tb->t[i]) / (tb->t[i + 1] - tb->t[i]);
        return tb->v[i] + w * (tb->v[i + 1] - tb->v[i]);
    }
}

/* ---- value transfer ------------------------------------------------------------------- */

static ExoFmiCall get_call(int type)
{
    return type == TYPE_INTEGER ? EXO_CALL_GET_INTEGER
           : type == TYPE_BOOLEAN ? EXO_CALL_GET_BOOLEAN : EXO_CALL_GET_REAL;
}

static ExoFmiCall set_call(int type)
{
    return type == TYPE_INTEGER ? EXO_CALL_SET_INTEGER
           : type == TYPE_BOOLEAN ? EXO_CALL_SET_BOOLEAN : EXO_CALL_SET_REAL;
}

/* The elements el[0..n) (element numbers, exo_master_add_array) of FMU fmu's Float64
   arrays: each array they fall into is read whole (one call per array and run of elements
   in it). */
static fmi2Status get_elements(Master *m, Fmu *f, const fmi2ValueReference *el, size_t n,
                               double *out, size_t *bad)
{
    size_t k = 0;
    while (k < n) {
        const ArrayVar *a = &m->arrays[m->element_array[el[k]]];
        const fmi2Status st = f->api.get_real_array(f->c, &a->vr, 1, a->value, a->n);
        if (st > fmi2Warning) {
            *bad = k;
            return st;
        }
        while (k < n && m->element_array[el[k]] == (size_t)(a - m->arrays)) {
            out[k] = a->value[el[k] - a->first];
            ++k;
        }
    }
    return fmi2OK;
}

/* Write the elements el[0..n) with the values v: each array they fall into is sent whole,
   its other elements with the values written before (or the start values). */
static fmi2Status set_elements(Master *m, Fmu *f, const fmi2ValueReference *el,
                               const double *v, size_t n, size_t *bad)
{
    size_t k = 0;
    while (k < n) {
        ArrayVar *a = &m->arrays[m->element_array[el[k]]];
        const size_t k0 = k;
        fmi2Status st;
        double old[BATCH_MAX];
        while (k < n && m->element_array[el[k]] == (size_t)(a - m->arrays)) {
            old[k - k0] = a->value[el[k] - a->first];
            a->value[el[k] - a->first] = v[k];
            ++k;
        }
        st = f->api.set_real_array(f->c, &a->vr, 1, a->value, a->n);
        if (st > fmi2Warning) {       /* a rejected set stores nothing: keep the old values */
            size_t j;
            for (j = k0; j < k; ++j) a->value[el[j] - a->first] = old[j - k0];
            *bad = k0;
            return st;
        }
    }
    return fmi2OK;
}

/* "vr 21", or "A[3] (vr 4)" for an array element (0-based flat index) */
static int describe_ref(const Master *m, char *buf, size_t len, int type, fmi2ValueReference vr)
{
    if (type == TYPE_REAL_ELEMENT && vr < m->n_elements) {
        const ArrayVar *a = &m->arrays[m->element_array[vr]];
        return snprintf(buf, len, "element %zu (counted from 0) of the array vr %u",
                        (size_t)vr - a->first, a->vr);
    }
    return snprintf(buf, len, "vr %u", vr);
}

/* "vr 21 = 0.5, vr 22 = 1" for an error message */
static void describe_refs(const Master *m, char *buf, size_t len, int type,
                          const fmi2ValueReference *vr, const double *v, size_t n)
{
    size_t k, used = 0;
    buf[0] = '\0';
    for (k = 0; k < n && used + 1 < len; ++k) {
        int w = k ? snprintf(buf + used, len - used, ", ") : 0;
        if (w < 0) break;
        used += (size_t)w;
        if (used + 1 >= len) break;
        w = describe_ref(m, buf + used, len - used, type, vr[k]);
        if (w < 0) break;
        used += (size_t)w;
        if (v && used + 1 < len) {
            w = snprintf(buf + used, len - used, " = %.9g", v[k]);
            if (w < 0) break;
            used += (size_t)w;
        }
    }
}

/* The message of a failed get or set: "FMU 'NAME': setting vr 5 = 2 with fmi2SetReal
   failed at t = ... with fmi2Error (...)". */
static void value_error(Master *m, Fmu *f, fmi2Status st, int reading, int type,
                        const fmi2ValueReference *vr, const double *v, size_t n, double t)
{
    char refs[512], what[160];
    note_status(f, st);
    describe_refs(m, refs, sizeof refs, type, vr, v, n);
    status_text(f, st, what, sizeof what);
    set_error_fmu(m, (int)(f - m->fmus), "FMU '%s': %s %s with %s failed at t = %.9g with %s",
                  f->name, reading ? "reading" : "setting", refs,
                  call_name(f, reading ? get_call(type) : set_call(type)), t, what);
    m->error_time = t;
}

/* One fmi2Get* call for n (<= BATCH_MAX) variables of one FMU and type, as doubles (array
   elements: one call per array). */
static int get_many(Master *m, int fmu, int type, const fmi2ValueReference *vr, size_t n,
                    double t, double *out)
{
    Fmu *f = &m->fmus[fmu];
    fmi2Status st;
    size_t k, bad = 0;
    if (type == TYPE_REAL) {
        st = f->api.get_real(f->c, vr, n, out);
    } else if (type == TYPE_REAL_ELEMENT) {
        st = get_elements(m, f, vr, n, out, &bad);
        if (st > fmi2Warning) {
            value_error(m, f, st, 1, type, vr + bad, NULL, 1, t);
            return -1;
        }
    } else if (type == TYPE_INTEGER) {
        fmi2Integer iv[BATCH_MAX];
        st = f->api.get_integer(f->c, vr, n, iv);
        for (k = 0; k < n; ++k) out[k] = (double)iv[k];
    } else {
        fmi2Boolean bv[BATCH_MAX];
        st = f->api.get_boolean(f->c, vr, n, bv);
        for (k = 0; k < n; ++k) out[k] = bv[k] ? 1.0 : 0.0;
    }
    if (st > fmi2Warning) {
        value_error(m, f, st, 1, type, vr, NULL, n, t);
        return -1;
    }
    return 0;
}

/* One fmi2Set* call for n (<= BATCH_MAX) variables of one FMU and type (Integer values are
   rounded, Boolean ones are true above 0.5; array elements: one call per array). */
static int set_many(Master *m, int fmu, int type, const fmi2ValueReference *vr,
                    const double *v, size_t n, double t)
{
    Fmu *f = &m->fmus[fmu];
    fmi2Status st;
    size_t k, bad = 0;
    if (type == TYPE_REAL) {
        st = f->api.set_real(f->c, vr, n, v);
    } else if (type == TYPE_REAL_ELEMENT) {
        st = set_elements(m, f, vr, v, n, &bad);
        if (st > fmi2Warning) {
            value_error(m, f, st, 0, type, vr + bad, v + bad, n - bad, t);
            return -1;
        }
    } else if (type == TYPE_INTEGER) {
        fmi2Integer iv[BATCH_MAX];
        for (k = 0; k < n; ++k) iv[k] = (fmi2Integer)lround(v[k]);
        st = f->api.set_integer(f->c, vr, n, iv);
    } else {
        fmi2Boolean bv[BATCH_MAX];
        for (k = 0; k < n; ++k) bv[k] = v[k] > 0.5 ? fmi2True : fmi2False;
        st = f->api.set_boolean(f->c, vr, n, bv);
    }
    if (st > fmi2Warning) {
        value_error(m, f, st, 0, type, vr, v, n, t);
        return -1;
    }
    return 0;
}

static int read_value(Master *m, const Ref *r, double t, double *out)
{
    const fmi2ValueReference vr = r->vr;
    return get_many(m, r->fmu, r->type, &vr, 1, t, out);
}

static int write_value(Master *m, const Ref *r, double value, double t)
{
    const fmi2ValueReference vr = r->vr;
    return set_many(m, r->fmu, r->type, &vr, &value, 1, t);
}

static double port_value(Master *m, const Port *p, double t)
{
    double v = p->src_slot >= 0 ? m->slot_value[p->src_slot] : 0.0;
    if (p->table >= 0) v += table_value(m, p->table, t);
    if (p->noise >= 0) v += table_value(m, p->noise, t);
    return v;
}

/* Send the queued writes; the ports' cached values are updated once the FMU took them. */
static int batch_flush(Master *m, WriteBatch *b, double t)
{
    size_t k;
    if (!b->n) return 0;
    if (set_many(m, b->fmu, b->type, b->vr, b->v, b->n, t)) return -1;
    for (k = 0; k < b->n; ++k) {
        m->port_last[b->port[k]] = b->v[k];
        m->port_known[b->port[k]] = 1;
    }
    b->n = 0;
    return 0;
}

/* Queue the port's current value (nothing when it is unchanged and OPT_CACHE is on, or
   when it is a discrete input of an ME FMU in continuous-time mode); a queue for another
   FMU or type is sent first. */
static int batch_port(Master *m, WriteBatch *b, int port, double t)
{
    const Port *p = &m->ports[port];
    double v;
    if (m->me_continuous && p->discrete && m->fmus[p->ref.fmu].kind == KIND_ME) return 0;
    v = port_value(m, p, t);
    if ((m->opt & OPT_CACHE) && m->port_known[port] && m->port_last[port] == v) return 0;
    if (b->n && (b->fmu != p->ref.fmu || b->type != p->ref.type || b->n == BATCH_MAX) &&
        batch_flush(m, b, t))
        return -1;
    b->fmu = p->ref.fmu;
    b->type = p->ref.type;
    b->vr[b->n] = p->ref.vr;
    b->v[b->n] = v;
    b->port[b->n] = port;
    b->n++;
    return 0;
}

static void plan_free(ReadPlan *p)
{
    free(p->order);
    free(p->vr);
    free(p->start);
    free(p->fmu);
    free(p->type);
    memset(p, 0, sizeof *p);
}

/* The plan for refs[k] with keep[k] != 0 (keep NULL: all), grouped by (fmu, type) in
   first-seen order, each group cut at BATCH_MAX. */
static int plan_reads(ReadPlan *p, const Ref *refs, size_t n, const unsigned char *keep)
{
    size_t k, j, used = 0;
    unsigned char *done = (unsigned char *)calloc(n ? n : 1, 1);
    plan_free(p);
    p->order = (size_t *)malloc((n ? n : 1) * sizeof(size_t));
    p->vr = (fmi2ValueReference *)malloc((n ? n : 1) * sizeof(fmi2ValueReference));
    p->start = (size_t *)malloc((n + 1) * sizeof(size_t));
    p->fmu = (int *)malloc((n ? n : 1) * sizeof(int));
    p->type = (int *)malloc((n ? n : 1) * sizeof(int));
    if (!done || !p->order || !p->vr || !p->start || !p->fmu || !p->type) {
        free(done);
        plan_free(p);
        return -1;
    }
    for (k = 0; k < n; ++k) {
        if (done[k] || (keep && !keep[k])) continue;
        p->start[p->n_groups] = used;
        p->fmu[p->n_groups] = refs[k].fmu;
        p->type[p->n_groups] = refs[k].type;
        p->n_groups++;
        for (j = k; j < n; ++j) {
            if (done[j] || (keep && !keep[j]) || refs[j].fmu != refs[k].fmu ||
                refs[j].type != refs[k].type)
                continue;
            if (used - p->start[p->n_groups - 1] == BATCH_MAX) {   /* a new group */
                p->start[p->n_groups] = used;
                p->fmu[p->n_groups] = refs[k].fmu;
                p->type[p->n_groups] = refs[k].type;
                p->n_groups++;
            }
            done[j] = 1;
            p->order[used] = j;
            p->vr[used] = refs[j].vr;
            used++;
        }
    }
    p->start[p->n_groups] = used;
    p->n = used;
    free(done);
    return 0;
}

/* Values of the plan's variables (groups of only_fmu, all when < 0) into buf, in plan order. */
static int read_plan(Master *m, const ReadPlan *p, int only_fmu, double t, double *buf)
{
    size_t g;
    for (g = 0; g < p->n_groups; ++g) {
        const size_t a = p->start[g];
        if (only_fmu >= 0 && p->fmu[g] != only_fmu) continue;
        if (get_many(m, p->fmu[g], p->type[g], p->vr + a, p->start[g + 1] - a, t, buf + a))
            return -1;
    }
    return 0;
}

/* The continuous schedule: ME outputs and inputs in dependency order. */
static int run_schedule(Master *m, double t)
{
    size_t k;
    WriteBatch b;
    b.n = 0;
    for (k = 0; k < m->n_schedule; ++k) {
        const int op = m->schedule[k];
        if (op >= 0) {
            const int si = m->slot_state[op];
            const Ref *r = &m->slots[op];
            if (m->slot_sampled[op] && (m->opt & OPT_SAMPLED_READS)) continue;
            if (si >= 0 && m->cur_x && (m->opt & OPT_STATE_SLOTS)) {
                m->slot_value[op] = m->cur_x[m->fmus[r->fmu].x_off + (size_t)si];
                continue;
            }
            /* an output may depend on the inputs queued for its FMU: send them first */
            if (b.n && b.fmu == r->fmu && batch_flush(m, &b, t)) return -1;
            if (read_value(m, r, t, &m->slot_value[op])) return -1;
        } else if (batch_port(m, &b, -op - 1, t)) {
            return -1;
        }
    }
    return batch_flush(m, &b, t);
}

/* Set time and states of every ME FMU, then propagate through the schedule. */
static int set_continuous(Master *m, double t, const double *x)
{
    size_t i;
    if ((m->opt & OPT_CACHE) && m->cont_valid && t == m->cont_t &&
        (m->nx == 0 || memcmp(x, m->cont_x, m->nx * sizeof(double)) == 0))
        return 0;
    m->cont_valid = 0;
    for (i = 0; i < m->n_fmus; ++i) {
        Fmu *f = &m->fmus[i];
        if (f->kind != KIND_ME) continue;
        CHECK(f, EXO_CALL_SET_TIME, f->api.set_time(f->c, t), t);
        if (f->nx) CHECK(f, EXO_CALL_SET_STATES, f->api.set_states(f->c, x + f->x_off, f->nx), t);
    }
    m->cur_x = x;
    if (run_schedule(m, t)) return -1;
    m->cur_x = NULL;
    m->cont_t = t;
    if (m->nx) memcpy(m->cont_x, x, m->nx * sizeof(double));
    m->cont_valid = 1;
    return 0;
}

/* ---- CVODE callbacks ------------------------------------------------------------------- */

/* The joint right-hand side and event indicators at (t, x) (both solvers). */
static int eval_rhs(Master *m, double t, const double *x, double *dx)
{
    size_t i;
    m->n_rhs++;
    if (set_continuous(m, t, x)) return -1;
    for (i = 0; i < m->n_fmus; ++i) {
        Fmu *f = &m->fmus[i];
        if (f->kind != KIND_ME || !f->nx) continue;
        CHECK(f, EXO_CALL_GET_DERIVATIVES, f->api.get_derivatives(f->c, dx + f->x_off, f->nx), t);
    }
    return 0;
}

static int eval_roots(Master *m, double t, const double *x, double *g)
{
    size_t i;
    m->n_roots_calls++;
    if (set_continuous(m, t, x)) return -1;
    for (i = 0; i < m->n_fmus; ++i) {
        Fmu *f = &m->fmus[i];
        if (f->kind != KIND_ME || !f->nz) continue;
        CHECK(f, EXO_CALL_GET_EVENT_INDICATORS,
              f->api.get_event_indicators(f->c, g + f->z_off, f->nz), t);
    }
    return 0;
}

static int rhs(realtype t, N_Vector y, N_Vector ydot, void *user)
{
    return eval_rhs((Master *)user, t, N_VGetArrayPointer(y), N_VGetArrayPointer(ydot));
}

static int roots(realtype t, N_Vector y, realtype *g, void *user)
{
    return eval_roots((Master *)user, t, N_VGetArrayPointer(y), g);
}

/* ROSW: the right-hand side counts as RHS evaluations in the master's statistics. */
static int rosw_rhs(double t, const double *y, double *ydot, void *user)
{
    return eval_rhs((Master *)user, t, y, ydot);
}

/*
 * Difference-quotient Jacobian of the joint right-hand side, column j from one RHS
 * evaluation at y + inc_j e_j, with CVODE's increment (cvLsDenseDQJac):
 * inc_j = max(sqrt(uround) |y_j|, min_inc / w_j), min_inc = 1000 |h| uround N ||f||_wrms
 * (1 if ||f|| = 0), w the error weights.  With OPT_JAC_CACHE, the call CVODE makes right
 * after a restart (nst = 0, forced by the restart) returns the Jacobian of the previous
 * segment while it is younger than JAC_MAX_AGE steps and the Newton iteration has not failed
 * to converge since the restart (CVODE calls again with nst = 0 after an error-test failure
 * of the first step too: the cached one still serves then).
 */
static int jac(realtype t, N_Vector y, N_Vector fy, SUNMatrix J, void *user, N_Vector tmp1,
               N_Vector tmp2, N_Vector tmp3)
{
    Master *m = (Master *)user;
    const size_t n = m->nx;
    long int nst = 0, ncf = 0;
    realtype h = 0.0;
    double *yv = N_VGetArrayPointer(y), *w = N_VGetArrayPointer(tmp1);
    double min_inc;
    size_t i, j;
    (void)tmp3;
    CVodeGetNumSteps(m->cvode, &nst);
    CVodeGetNumNonlinSolvConvFails(m->cvode, &ncf);
    if ((m->opt & OPT_JAC_CACHE) && m->jac_valid && nst == 0 && ncf == 0 &&
        m->jac_age < JAC_MAX_AGE) {
        for (j = 0; j < n; ++j)
            memcpy(SUNDenseMatrix_Column(J, (sunindextype)j), m->jac_cache + j * n,
                   n * sizeof(double));
        m->n_jac_reused++;
        return 0;
    }
    m->n_jac++;
    if (CVodeGetErrWeights(m->cvode, tmp1) < 0) return -1;
    CVodeGetCurrentStep(m->cvode, &h);
    min_inc = rosw_dq_floor(h, n, N_VWrmsNorm(fy, tmp1));
    for (j = 0; j < n; ++j) {
        const double yj = yv[j];
        const double inc = rosw_dq_increment(yj, w[j], min_inc);
        double *col = SUNDenseMatrix_Column(J, (sunindextype)j);
        const double *fv = N_VGetArrayPointer(fy);
        const double *f2 = N_VGetArrayPointer(tmp2);
        yv[j] = yj + inc;
        if (rhs(t, y, tmp2, user)) {
            yv[j] = yj;
            return -1;
        }
        yv[j] = yj;
        for (i = 0; i < n; ++i) col[i] = (f2[i] - fv[i]) / inc;
    }
    for (j = 0; j < n; ++j)
        memcpy(m->jac_cache + j * n, SUNDenseMatrix_Column(J, (sunindextype)j),
               n * sizeof(double));
    m->jac_valid = 1;
    m->jac_age = 0;
    return 0;
}

static void cvode_error(int code, const char *module, const char *function, char *msg,
                        void *user)
{
    Master *m = (Master *)user;
    if (m->error[0] == '\0') {
        snprintf(m->error, sizeof m->error, "CVODE (%s.%s, code %d): %s", module, function,
                 code, msg);
    }
}

/* ---- loading and initialisation ------------------------------------------------------- */

static void *sym(Master *m, Fmu *f, const char *name, int required)
{
    void *p = dlsym(f->lib, name);
    if (!p && required && m->error[0] == '\0') {
        set_error(m, "FMU '%s': %s has no function %s", f->name, f->lib_path, name);
    }
    return p;
}

static int load_fmu(Master *m, Fmu *f)
{
    Fmi2Api *a = &f->api;
    f->lib = dlopen(f->lib_path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) {
        set_error(m, "FMU '%s': cannot load %s: %s", f->name, f->lib_path, dlerror());
        return -1;
    }
    if (f->fmi3) {
        char why[256];
        fmi3_adapter_unload(f->fns3);
        f->fns3 = fmi3_adapter_load(f->lib, f->kind == KIND_ME, a, why, sizeof why);
        if (!f->fns3) {
            set_error(m, "FMU '%s': %s %s", f->name, f->lib_path, why);
            return -1;
        }
        f->c = fmi3_adapter_instantiate(f->fns3, f->name, f->kind == KIND_ME, f->guid,
                                        f->resource_uri, fmu_logger, f);
        if (!f->c) {
            set_error_fmu(m, (int)(f - m->fmus), "FMU '%s': %s failed (it returned no "
                          "instance)", f->name, call_name(f, EXO_CALL_INSTANTIATE));
            return -1;
        }
        return 0;
    }
#define LOAD(field, name) *(void **)(&a->field) = sym(m, f, name, 1)
    LOAD(instantiate, "fmi2Instantiate");
    LOAD(free_instance, "fmi2FreeInstance");
    LOAD(setup_experiment, "fmi2SetupExperiment");
    LOAD(enter_init, "fmi2EnterInitializationMode");
    LOAD(exit_init, "fmi2ExitInitializationMode");
    LOAD(terminate, "fmi2Terminate");
    LOAD(get_real, "fmi2GetReal");
    LOAD(get_integer, "fmi2GetInteger");
    LOAD(get_boolean, "fmi2GetBoolean");
    LOAD(set_real, "fmi2SetReal");
    LOAD(set_integer, "fmi2SetInteger");
    LOAD(set_boolean, "fmi2SetBoolean");
    if (f->kind == KIND_ME) {
        LOAD(set_time, "fmi2SetTime");
        LOAD(set_states, "fmi2SetContinuousStates");
        LOAD(get_states, "fmi2GetContinuousStates");
        LOAD(get_nominals, "fmi2GetNominalsOfContinuousStates");
        LOAD(get_derivatives, "fmi2GetDerivatives");
        LOAD(get_event_indicators, "fmi2GetEventIndicators");
        LOAD(enter_event_mode, "fmi2EnterEventMode");
        LOAD(new_discrete_states, "fmi2NewDiscreteStates");
        LOAD(enter_continuous_time_mode, "fmi2EnterContinuousTimeMode");
        LOAD(completed_integrator_step, "fmi2CompletedIntegratorStep");
    } else {
        LOAD(do_step, "fmi2DoStep");
        *(void **)(&a->get_boolean_status) = sym(m, f, "fmi2GetBooleanStatus", 0);
        *(void **)(&a->get_real_status) = sym(m, f, "fmi2GetRealStatus", 0);
    }
#undef LOAD
    if (m->error[0]) return -1;
    f->cb.logger = fmu_logger;
    f->cb.allocateMemory = calloc;
    f->cb.freeMemory = free;
    f->cb.stepFinished = NULL;
    f->cb.componentEnvironment = f;
    f->c = a->instantiate(f->name, f->kind == KIND_ME ? fmi2ModelExchange : fmi2CoSimulation,
                          f->guid, f->resource_uri, &f->cb, fmi2False, fmi2False);
    if (!f->c) {
        set_error_fmu(m, (int)(f - m->fmus), "FMU '%s': fmi2Instantiate failed (it returned "
                      "no instance)", f->name);
        return -1;
    }
    return 0;
}

static int apply_starts(Master *m, Fmu *f, double t0)
{
    size_t k;
    for (k = 0; k < f->n_starts; ++k) {
        Ref r;
        r.fmu = (int)(f - m->fmus);
        r.type = f->starts[k].type;
        r.vr = f->starts[k].vr;
        if (write_value(m, &r, f->starts[k].value, t0)) {
            char buf[ERR_LEN];
            snprintf(buf, sizeof buf, "%s", m->error);
            snprintf(m->error, sizeof m->error, "setting the start values (parameters, "
                     "inputs, start values) after instantiation: %.1900s", buf);
            return -1;
        }
    }
    return 0;
}

/* Read the outputs of CS FMUs into their slots; *changed (if given) is set when a value
   differs from the one held before. */
static int read_cs_slots(Master *m, double t, int only_fmu, int *changed)
{
    const ReadPlan *p = &m->cs_plan;
    size_t g, k;
    if (read_plan(m, p, only_fmu, t, m->plan_buf)) return -1;
    for (g = 0; g < p->n_groups; ++g) {
        if (only_fmu >= 0 && p->fmu[g] != only_fmu) continue;
        for (k = p->start[g]; k < p->start[g + 1]; ++k) {
            double *slot = &m->slot_value[p->order[k]];
            if (changed && !(m->plan_buf[k] == *slot)) *changed = 1;
            *slot = m->plan_buf[k];
        }
    }
    return 0;
}

/* OPT_SAMPLED_READS: the ME outputs only CS FMUs read, once per sample instant (before
   the inputs of the due CS FMUs are written). */
static int read_sampled_slots(Master *m, double t)
{
    const ReadPlan *sp = &m->sampled_plan;
    size_t k;
    if (!(m->opt & OPT_SAMPLED_READS)) return 0;
    if (read_plan(m, sp, -1, t, m->plan_buf)) return -1;
    for (k = 0; k < sp->n; ++k) m->slot_value[sp->order[k]] = m->plan_buf[k];
    return 0;
}

static int write_cs_ports(Master *m, double t, int only_fmu)
{
    size_t p;
    WriteBatch b;
    b.n = 0;
    for (p = 0; p < m->n_ports; ++p) {
        const Port *port = &m->ports[p];
        if (m->fmus[port->ref.fmu].kind != KIND_CS || m->fmus[port->ref.fmu].terminated)
            continue;
        if (only_fmu >= 0 && port->ref.fmu != only_fmu) continue;
        if (batch_port(m, &b, (int)p, t)) return -1;
    }
    return batch_flush(m, &b, t);
}

/* Event iteration of all ME FMUs at time t (FMUs in event mode on entry when enter != 0).
   Sets *states_changed when an FMU re-initialised its states (then x is refreshed). */
static int apply_param_events(Master *m, double t, double eps, int kind)
{
    size_t k;
    for (k = 0; k < m->n_param_events; ++k) {
        ParamEvent *e = &m->param_events[k];
        Fmu *f = &m->fmus[e->ref.fmu];
        if (e->done || f->kind != kind) continue;
        if (e->t > t + eps) break;
        if (write_value(m, &e->ref, e->value, t)) {
            char buf[ERR_LEN];
            snprintf(buf, sizeof buf, "%s", m->error);
            snprintf(m->error, sizeof m->error, "scheduled parameter change at t = %.9g "
                     "(value reference %u of '%s' to %.9g; a tunable parameter?): %.1800s",
                     e->t, e->ref.vr, f->name, e->value, buf);
            return -1;
        }
        e->done = 1;
        m->n_param_events_done++;
        m->jac_valid = 0;             /* the model changed: no Jacobian from before */
        if (m->rosw) rosw_invalidate_jacobian(m->rosw);
    }
    return 0;
}

/* The earliest scheduled change of an ME FMU's parameter after t (INFINITY if none). */
static double next_param_event(const Master *m, double t, double eps)
{
    size_t k;
    for (k = 0; k < m->n_param_events; ++k) {
        const ParamEvent *e = &m->param_events[k];
        if (!e->done && m->fmus[e->ref.fmu].kind == KIND_ME && e->t > t + eps) return e->t;
    }
    return INFINITY;
}

/* An FMU asked to end the simulation at t through `how`: the run's stop reason (the first
   one). */
static void note_terminate(Master *m, const Fmu *f, double t, const char *how)
{
    if (m->stop_reason[0]) return;
    snprintf(m->stop_reason, sizeof m->stop_reason, "FMU '%s' asked to terminate the "
             "simulation at t = %.9g (%s)", f->name, t, how);
}

static int me_event_iteration(Master *m, double t, double *x, int enter, int *terminate)
{
    size_t i;
    int iter;
    const double eps = 1e-12 * (fabs(t) > 1.0 ? fabs(t) : 1.0);
    *terminate = 0;
    m->cont_valid = 0;
    m->cur_x = NULL;
    m->n_event_iterations++;
    for (i = 0; i < m->n_fmus; ++i) {
        Fmu *f = &m->fmus[i];
        if (f->kind != KIND_ME) continue;
        CHECK(f, EXO_CALL_SET_TIME, f->api.set_time(f->c, t), t);
        if (enter) CHECK(f, EXO_CALL_ENTER_EVENT_MODE, f->api.enter_event_mode(f->c), t);
    }
    m->me_continuous = 0;
    if (enter && apply_param_events(m, t, eps, KIND_ME)) return -1;
    for (iter = 0; iter < 100; ++iter) {
        int again = 0;
        if (run_schedule(m, t)) return -1;
        for (i = 0; i < m->n_fmus; ++i) {
            Fmu *f = &m->fmus[i];
            fmi2EventInfo ev;
            if (f->kind != KIND_ME) continue;
            memset(&ev, 0, sizeof ev);
            CHECK(f, EXO_CALL_NEW_DISCRETE_STATES, f->api.new_discrete_states(f->c, &ev), t);
            if (ev.terminateSimulation) {
                char how[128];
                snprintf(how, sizeof how, "%s: terminateSimulation = true",
                         call_name(f, EXO_CALL_NEW_DISCRETE_STATES));
                note_terminate(m, f, t, how);
                *terminate = 1;
            }
            if (ev.newDiscreteStatesNeeded) again = 1;
            f->next_event_time = ev.nextEventTimeDefined ? ev.nextEventTime : INFINITY;
        }
        if (!again) break;
    }
    if (iter == 100) {
        set_error(m, "the event iteration of the Model Exchange FMUs did not converge at t = "
                  "%.9g (100 rounds of %s asking for new discrete states)", t,
                  m->n_fmus && m->fmus[0].fmi3 ? "fmi3UpdateDiscreteStates"
                                               : "fmi2NewDiscreteStates");
        m->error_time = t;
        return -1;
    }
    for (i = 0; i < m->n_fmus; ++i) {
        Fmu *f = &m->fmus[i];
        if (f->kind != KIND_ME) continue;
        /* an FMU that asked to terminate stays in event mode: the run ends here */
        if (!*terminate)
            CHECK(f, EXO_CALL_ENTER_CONTINUOUS_TIME_MODE,
                  f->api.enter_continuous_time_mode(f->c), t);
        if (f->nx) CHECK(f, EXO_CALL_GET_STATES, f->api.get_states(f->c, x + f->x_off, f->nx), t);
    }
    m->me_continuous = !*terminate;
    m->cur_x = x;
    if (run_schedule(m, t)) return -1;
    m->cur_x = NULL;
    m->cont_t = t;
    if (m->nx) memcpy(m->cont_x, x, m->nx * sizeof(double));
    m->cont_valid = 1;
    return 0;
}

/* A CS FMU whose outputs after DoStep(t, h) are its values at t + h: its recorded values
   come from rec_cache, filled at its communication points. */
static int from_rec_cache(const Master *m, int fmu)
{
    return m->fmus[fmu].kind == KIND_CS && m->fmus[fmu].cs_step_end;
}

static int record_row(Master *m, double t, double *row)
{
    const ReadPlan *p = &m->rec_plan;
    size_t g, k;
    for (g = 0; g < p->n_groups; ++g) {
        const size_t a = p->start[g];
        if (from_rec_cache(m, p->fmu[g])) {
            memcpy(m->plan_buf + a, m->rec_cache + a, (p->start[g + 1] - a) * sizeof(double));
        } else if (get_many(m, p->fmu[g], p->type[g], p->vr + a, p->start[g + 1] - a, t,
                            m->plan_buf + a)) {
            return -1;
        }
    }
    for (k = 0; k < p->n; ++k) row[p->order[k]] = m->plan_buf[k];
    return 0;
}

/* A communication point t of the CS FMU fmu with cs_step_end (its inputs at t set): its
   outputs into their slots (*changed as read_cs_slots) and its recorded values into
   rec_cache. */
static int read_step_end_outputs(Master *m, double t, int fmu, int *changed)
{
    if (read_cs_slots(m, t, fmu, changed)) return -1;
    return read_plan(m, &m->rec_plan, fmu, t, m->rec_cache);
}

static double cs_next_sample(const Fmu *f, double t0)
{
    return t0 + (double)f->k_step * f->period;
}

/* ---- the run ---------------------------------------------------------------------------- */

typedef struct {
    SUNContext ctx;
    void *cvode;
    N_Vector y;
    SUNMatrix A;
    SUNLinearSolver LS;
} Solver;

static void solver_free(Solver *s)
{
    if (s->cvode) CVodeFree(&s->cvode);
    if (s->LS) SUNLinSolFree(s->LS);
    if (s->A) SUNMatDestroy(s->A);
    if (s->y) N_VDestroy(s->y);
    if (s->ctx) SUNContext_Free(&s->ctx);
    memset(s, 0, sizeof *s);
}

static int solver_new(Master *m, Solver *s, double t0, const double *x0, double rtol,
                      const double *atol, double max_step)
{
    size_t i;
    N_Vector av = NULL;
    if (SUNContext_Create(NULL, &s->ctx)) goto fail;
    s->y = N_VNew_Serial((sunindextype)m->nx, s->ctx);
    if (!s->y) goto fail;
    for (i = 0; i < m->nx; ++i) NV_Ith_S(s->y, i) = x0[i];
    s->cvode = CVodeCreate(CV_BDF, s->ctx);
    if (!s->cvode) goto fail;
    if (CVodeSetErrHandlerFn(s->cvode, cvode_error, m)) goto fail;
    if (CVodeInit(s->cvode, rhs, t0, s->y)) goto fail;
    if (CVodeSetUserData(s->cvode, m)) goto fail;
    av = N_VNew_Serial((sunindextype)m->nx, s->ctx);
    if (!av) goto fail;
    for (i = 0; i < m->nx; ++i) NV_Ith_S(av, i) = atol[i];
    if (CVodeSVtolerances(s->cvode, rtol, av)) goto fail;     /* CVODE copies it */
    N_VDestroy(av);
    av = NULL;
    s->A = SUNDenseMatrix((sunindextype)m->nx, (sunindextype)m->nx, s->ctx);
    if (!s->A) goto fail;
    s->LS = SUNLinSol_Dense(s->y, s->A, s->ctx);
    if (!s->LS) goto fail;
    if (CVodeSetLinearSolver(s->cvode, s->LS, s->A)) goto fail;
    if (max_step > 0.0 && CVodeSetMaxStep(s->cvode, max_step)) goto fail;
    if (CVodeSetMaxNumSteps(s->cvode, 100000)) goto fail;
    if (m->nz && CVodeRootInit(s->cvode, (int)m->nz, roots)) goto fail;
    if ((m->opt & OPT_JAC_CACHE) && CVodeSetJacFn(s->cvode, jac)) goto fail;
    m->cvode = s->cvode;
    return 0;
fail:
    if (av) N_VDestroy(av);
    if (m->error[0] == '\0') set_error(m, "CVODE could not be set up (%zu states)", m->nx);
    return -1;
}

/* Restart CVODE at (t, x) after an event; h0 > 0: the first step (OPT_INIT_STEP). */
/* CVODE's failure counters restart with the solver: add them up before a restart. */
static void solver_counters(Master *m, void *cvode)
{
    long int ne = 0, nc = 0;
    CVodeGetNumErrTestFails(cvode, &ne);
    CVodeGetNumNonlinSolvConvFails(cvode, &nc);
    m->n_err_fails += ne;
    m->n_conv_fails += nc;
}

static int solver_restart(Master *m, Solver *s, double t, const double *x, double h0)
{
    size_t i;
    for (i = 0; i < m->nx; ++i) NV_Ith_S(s->y, i) = x[i];
    solver_counters(m, s->cvode);
    if (!(m->opt & OPT_JAC_CACHE)) {
        long int nje = 0;
        CVodeGetNumJacEvals(s->cvode, &nje);     /* CVODE's own DQ Jacobian: its counter */
        m->n_jac += nje;                         /* restarts with the solver */
    }
    if (CVodeReInit(s->cvode, t, s->y) < 0) return -1;
    m->n_reinit++;
    if ((m->opt & OPT_INIT_STEP) && h0 > 0.0 && CVodeSetInitStep(s->cvode, h0) < 0) return -1;
    return 0;
}

/* ---- the Rosenbrock-W path (SOLVER_ROSW) ---------------------------------------------- */

/* FMI 2.0 state events: an indicator's event is a change of (z > 0). */
static int crossed(const double *a, const double *b, size_t n)
{
    size_t i;
    for (i = 0; i < n; ++i)
        if ((a[i] > 0.0) != (b[i] > 0.0)) return 1;
    return 0;
}

/*
 * Locate the first state event inside the accepted ROSW step (t, x_save) -> (t + h, x) whose
 * end indicators g_new differ in sign from g_old: the Illinois variant of the secant method
 * on the indicator that crosses first, each trial point t + tau computed by a step of size
 * tau from the step's start with the same method (so the state at the event has the
 * method's accuracy; no interpolant is involved).  Until the bracket is narrower than
 * 100 eps (|t| + h) (CVODE's root tolerance).  On return x, g_new and *tau_out are those of
 * the bracket's right end (the first point where the sign has changed).
 */
static int rosw_locate(Master *m, double t, double h, double *x, double *tau_out)
{
    const size_t nz = m->nz, nx = m->nx;
    double lo = 0.0, hi = h, scale_lo = 1.0, scale_hi = 1.0;
    const double ttol = 100.0 * 2.220446049250313e-16 * (fabs(t) + fabs(h));
    double *g_lo = m->g_old, *g_hi = m->g_new;
    double *g_mid = (double *)malloc(nz * sizeof(double));
    double *g_lo_copy = (double *)malloc(nz * sizeof(double));
    double *x_hi = (double *)malloc(nx * sizeof(double));
    int last_side = 0, iter;
    size_t i;
    if (!g_mid || !g_lo_copy || !x_hi) {
        free(g_mid);
        free(g_lo_copy);
        free(x_hi);
        set_error(m, "out of memory");
        return -1;
    }
    memcpy(g_lo_copy, g_lo, nz * sizeof(double));   /* g_old is the caller's: keep it */
    g_lo = g_lo_copy;
    memcpy(x_hi, x, nx * sizeof(double));
    for (iter = 0; iter < 200 && hi - lo > ttol; ++iter) {
        double tau = hi, err = 0.0;
        /* the secant point of each indicator that changes sign; the earliest one */
        for (i = 0; i < nz; ++i) {
            if ((g_lo[i] > 0.0) == (g_hi[i] > 0.0)) continue;
            {
                const double a = scale_lo * g_lo[i], b = scale_hi * g_hi[i];
                const double ti = a != b ? lo + (hi - lo) * a / (a - b) : 0.5 * (lo + hi);
                if (ti < tau) tau = ti;
            }
        }
        /* keep the trial well inside the bracket */
        {
            const double w = hi - lo, margin = 0.5 * ttol > 0.01 * w ? 0.5 * ttol : 0.01 * w;
            if (tau < lo + margin) tau = lo + margin;
            if (tau > hi - margin) tau = hi - margin;
        }
        if (rosw_attempt(m->rosw, rosw_rhs, m, t, m->x_save, m->f0, tau, &err) < 0) {
            free(g_mid);
            free(g_lo_copy);
            free(x_hi);
            return -1;
        }
        if (eval_roots(m, t + tau, m->rosw->ynew, g_mid)) {
            free(g_mid);
            free(g_lo_copy);
            free(x_hi);
            return -1;
        }
        if (crossed(g_lo, g_mid, nz)) {
            hi = tau;
            memcpy(g_hi, g_mid, nz * sizeof(double));
            memcpy(x_hi, m->rosw->ynew, nx * sizeof(double));
            scale_hi = 1.0;
            if (last_side == 1) scale_lo *= 0.5;     /* Illinois: the same end kept twice */
            last_side = 1;
        } else {
            lo = tau;
            memcpy(g_lo, g_mid, nz * sizeof(double));
            scale_lo = 1.0;
            if (last_side == -1) scale_hi *= 0.5;
            last_side = -1;
        }
    }
    memcpy(x, x_hi, nx * sizeof(double));
    *tau_out = hi;
    free(g_mid);
    free(g_lo_copy);
    free(x_hi);
    return 0;
}

/*
 * After a CS sample changed held values (OPT_CONT_INPUTS, ROSW): when every changed value
 * the ME FMUs see is a continuous-time Real input, FMI 2.0 lets the master set it in
 * continuous-time mode; an event iteration is needed only when a discrete-time input
 * changed or an event indicator changed its sign through the new inputs (*need_event).
 * Otherwise the inputs are set and g_old becomes the indicators with them.
 */
static int sample_needs_event(Master *m, double t, const double *x, int *need_event)
{
    size_t p;
    *need_event = 0;
    for (p = 0; p < m->n_ports; ++p) {
        const Port *port = &m->ports[p];
        if (!port->discrete || m->fmus[port->ref.fmu].kind != KIND_ME) continue;
        if (!m->port_known[p] || m->port_last[p] != port_value(m, port, t)) {
            *need_event = 1;
            return 0;
        }
    }
    m->cont_valid = 0;                /* write the new inputs */
    if (m->nz) {
        if (eval_roots(m, t, x, m->g_new)) return -1;
        if (crossed(m->g_old, m->g_new, m->nz)) {
            *need_event = 1;
            return 0;
        }
        memcpy(m->g_old, m->g_new, m->nz * sizeof(double));
    } else if (set_continuous(m, t, x)) {
        return -1;
    }
    return 0;
}

/* Next ZOH breakpoint strictly after t (advances the cursor past times <= t). */
static double next_table_event(Master *m, double t, double eps)
{
    while (m->event_cursor < m->n_event_times && m->event_times[m->event_cursor] <= t + eps)
        m->event_cursor++;
    return m->event_cursor < m->n_event_times ? m->event_times[m->event_cursor] : INFINITY;
}

/* ---- the run, stage by stage ----------------------------------------------------------- */

/* The loop state of one exo_master_run, handed from stage to stage. */
typedef struct {
    double t0, t_stop, dt_out;    /* the experiment */
    double *out;                  /* rows x n_records, row-major (the caller's) */
    size_t rows, row;             /* output rows wanted, rows written */
    double t;                     /* the time the FMUs are at */
    double eps;                   /* time tolerance around t, fixed for one pass of the loop */
    double t_next;                /* the next stop: the earliest of t_cs, t_other, t_stop */
    double t_cs;                  /* the next CS sample instant (INFINITY: none) */
    double t_other;               /* the next other time event: FMU, ZOH breakpoint,
                                     parameter change (INFINITY: none) */
    int any_me;                   /* the system has ME FMUs */
    int terminate;                /* an FMU asked to end the simulation */
    double *x;                    /* the joint continuous states */
    double *xtmp;                 /* the states at an output instant inside a step */
    double *atol_v;               /* absolute tolerance of each state */
    Solver s;                     /* CVODE (SOLVER_CVODE with states) */
    N_Vector s_ytmp;              /* xtmp as a CVODE vector */
    double h_seg_max;             /* largest step of the current segment (OPT_INIT_STEP) */
} Run;

/* What ended an integration segment (stage 4) at or before the next stop. */
typedef struct {
    int state_event, step_event, time_event;
} SegmentEnd;

/* The output instant of the next row. */
static double output_time(const Run *r)
{
    return r->t0 + (double)r->row * r->dt_out;
}

/* The recorded variables at t into the next row. */
static int record_output(Master *m, Run *r, double t)
{
    if (record_row(m, t, r->out + r->row * m->n_records)) return -1;
    r->row++;
    return 0;
}

/* A CS FMU whose next sample instant is t. */
static int cs_due(const Fmu *f, const Run *r)
{
    return f->kind == KIND_CS && fabs(cs_next_sample(f, r->t0) - r->t) <= r->eps;
}

/* The counters and run flags of a fresh run from t0. */
static void run_reset(Master *m, double t0)
{
    size_t i;
    m->error[0] = '\0';
    m->error_time = NAN;
    m->stop_reason[0] = '\0';
    m->last_log[0] = '\0';
    m->last_log_fmu = -1;
    for (i = 0; i < m->n_fmus; ++i) m->fmus[i].failed = m->fmus[i].terminated = 0;
    m->n_rhs = m->n_roots_calls = m->n_steps = m->n_state_events = m->n_step_events = 0;
    m->n_time_events = m->n_cs_steps = m->n_reinit = 0;
    m->n_jac = m->n_jac_reused = m->n_event_iterations = m->n_param_events_done = 0;
    m->n_err_fails = m->n_conv_fails = m->n_skipped_iterations = 0;
    m->event_cursor = 0;
    m->left_limit = 0;
    m->seg_t0 = t0;
    m->me_continuous = 0;
    m->cont_valid = 0;
    m->cur_x = NULL;
    m->jac_valid = 0;
    m->jac_age = 0;
    m->cvode = NULL;
    for (i = 0; i < m->n_param_events; ++i) m->param_events[i].done = 0;
}

/* The loop state at t0, and the layout of the joint state and event-indicator vectors
   (the CS FMUs back at their first sample). */
static void run_start(Master *m, Run *r, double t0, double t_stop, double dt_out, double *out,
                      size_t rows)
{
    size_t i;
    memset(r, 0, sizeof *r);
    r->t0 = t0;
    r->t_stop = t_stop;
    r->dt_out = dt_out;
    r->out = out;
    r->rows = rows;
    r->t = t0;
    m->nx = m->nz = 0;
    for (i = 0; i < m->n_fmus; ++i) {
        Fmu *f = &m->fmus[i];
        f->x_off = m->nx;
        f->z_off = m->nz;
        m->nx += f->nx;
        m->nz += f->nz;
        f->k_step = 0;
        r->any_me |= f->kind == KIND_ME;
    }
}

/* The read plans of the run: CS outputs, the ME outputs only CS FMUs read
   (OPT_SAMPLED_READS), the recorded variables. */
static int plan_run_reads(Master *m)
{
    size_t i;
    unsigned char *cs_slot = (unsigned char *)calloc(m->n_slots ? m->n_slots : 1, 1);
    unsigned char *to_me = (unsigned char *)calloc(m->n_slots ? m->n_slots : 1, 1);
    const size_t nbuf = m->n_slots > m->n_records ? m->n_slots : m->n_records;
    int bad = !cs_slot || !to_me;
    free(m->slot_sampled);
    m->slot_sampled = (unsigned char *)calloc(m->n_slots ? m->n_slots : 1, 1);
    bad = bad || !m->slot_sampled;
    for (i = 0; !bad && i < m->n_ports; ++i)
        if (m->ports[i].src_slot >= 0 && m->fmus[m->ports[i].ref.fmu].kind == KIND_ME)
            to_me[m->ports[i].src_slot] = 1;
    for (i = 0; !bad && i < m->n_slots; ++i) {
        cs_slot[i] = m->fmus[m->slots[i].fmu].kind == KIND_CS;
        m->slot_sampled[i] = !cs_slot[i] && !to_me[i];   /* an ME output for CS inputs */
    }
    bad = bad || plan_reads(&m->cs_plan, m->slots, m->n_slots, cs_slot) ||
          plan_reads(&m->sampled_plan, m->slots, m->n_slots, m->slot_sampled) ||
          plan_reads(&m->rec_plan, m->records, m->n_records, NULL);
    free(cs_slot);
    free(to_me);
    free(m->plan_buf);
    m->plan_buf = (double *)calloc(nbuf ? nbuf : 1, sizeof(double));
    free(m->rec_cache);
    m->rec_cache = (double *)calloc(m->n_records ? m->n_records : 1, sizeof(double));
    if (bad || !m->plan_buf || !m->rec_cache) {
        set_error(m, "out of memory");
        return -1;
    }
    return 0;
}

/* The run's buffers (sized by the layout) and read plans. */
static int run_alloc(Master *m, Run *r)
{
    free(m->slot_value);
    free(m->cont_x);
    free(m->port_last);
    free(m->port_known);
    free(m->jac_cache);
    free(m->f0);
    free(m->g_old);
    free(m->g_new);
    free(m->x_save);
    m->f0 = (double *)calloc(m->nx ? m->nx : 1, sizeof(double));
    m->x_save = (double *)calloc(m->nx ? m->nx : 1, sizeof(double));
    m->g_old = (double *)calloc(m->nz ? m->nz : 1, sizeof(double));
    m->g_new = (double *)calloc(m->nz ? m->nz : 1, sizeof(double));
    m->slot_value = (double *)calloc(m->n_slots ? m->n_slots : 1, sizeof(double));
    m->cont_x = (double *)calloc(m->nx ? m->nx : 1, sizeof(double));
    m->port_last = (double *)calloc(m->n_ports ? m->n_ports : 1, sizeof(double));
    m->port_known = (unsigned char *)calloc(m->n_ports ? m->n_ports : 1, 1);
    m->jac_cache = (double *)calloc(m->nx ? m->nx * m->nx : 1, sizeof(double));
    r->x = (double *)calloc(m->nx ? m->nx : 1, sizeof(double));
    r->xtmp = (double *)calloc(m->nx ? m->nx : 1, sizeof(double));
    if (plan_run_reads(m)) return -1;
    if (!m->slot_value || !m->cont_x || !m->port_last || !m->port_known || !m->jac_cache ||
        !r->x || !r->xtmp || !m->f0 || !m->x_save || !m->g_old || !m->g_new) {
        set_error(m, "out of memory");
        return -1;
    }
    return 0;
}

/* Every scheduled parameter change is after the start (the loop applies them at stops). */
static int check_param_event_times(Master *m, double t0)
{
    size_t i;
    for (i = 0; i < m->n_param_events; ++i) {
        if (!(m->param_events[i].t > t0)) {
            set_error(m, "a scheduled parameter change at t = %g is not after the start "
                      "time %g (set the parameter's value instead)", m->param_events[i].t, t0);
            return -1;
        }
    }
    return 0;
}

/* Instantiate every FMU, set its start values, set up the experiment, enter
   initialisation mode. */
static int instantiate_fmus(Master *m, const Run *r, double rtol)
{
    size_t i;
    for (i = 0; i < m->n_fmus; ++i) {
        Fmu *f = &m->fmus[i];
        if (load_fmu(m, f)) return -1;
        if (apply_starts(m, f, r->t0)) return -1;
        if (check(m, f, f->api.setup_experiment(f->c, fmi2True, rtol, r->t0, fmi2True,
                                                r->t_stop),
                  EXO_CALL_SETUP_EXPERIMENT, r->t0)) return -1;
        if (check(m, f, f->api.enter_init(f->c), EXO_CALL_ENTER_INIT, r->t0))
            return -1;
        f->initialized = 1;
    }
    return 0;
}

/* Propagate the initial values (twice: CS outputs feed ME inputs and back), leave
   initialisation mode, the first event iteration of the ME FMUs (their states into x). */
static int initialise_fmus(Master *m, Run *r)
{
    const double t0 = r->t0;
    size_t i;
    for (i = 0; i < 2; ++i) {
        if (run_schedule(m, t0)) return -1;
        if (read_cs_slots(m, t0, -1, NULL)) return -1;
        if (read_sampled_slots(m, t0) || write_cs_ports(m, t0, -1)) return -1;
    }
    for (i = 0; i < m->n_fmus; ++i) {
        Fmu *f = &m->fmus[i];
        if (check(m, f, f->api.exit_init(f->c), EXO_CALL_EXIT_INIT, t0)) return -1;
    }
    if (read_cs_slots(m, t0, -1, NULL)) return -1;
    if (r->any_me && me_event_iteration(m, t0, r->x, 0, &r->terminate)) return -1;
    if (!r->any_me && run_schedule(m, t0)) return -1;
    return 0;
}

/* Absolute tolerances: atol times the nominal of each state (as FMPy and other FMI tools
   scale them), so a motor speed of a few hundred rad/s and a link angle of a fraction of a
   rad are integrated to the same relative accuracy. */
static int state_tolerances(Master *m, Run *r, double atol)
{
    size_t i, j;
    if (!m->nx) return 0;
    r->atol_v = (double *)malloc(m->nx * sizeof(double));
    if (!r->atol_v) {
        set_error(m, "out of memory");
        return -1;
    }
    for (i = 0; i < m->n_fmus; ++i) {
        Fmu *f = &m->fmus[i];
        if (f->kind != KIND_ME || !f->nx) continue;
        if (check(m, f, f->api.get_nominals(f->c, r->atol_v + f->x_off, f->nx),
                  EXO_CALL_GET_NOMINALS, r->t0)) return -1;
        for (j = 0; j < f->nx; ++j) {
            const double nom = fabs(r->atol_v[f->x_off + j]);
            r->atol_v[f->x_off + j] = atol * (nom > 0.0 && isfinite(nom) ? nom : 1.0);
        }
    }
    return 0;
}

/* The solver of the continuous states (none without states): a Rosenbrock-W method, with
   the event indicators at t0 as the first g_old, or CVODE. */
static int setup_solver(Master *m, Run *r, double rtol, double atol, double max_step)
{
    if (!m->nx) return 0;
    if (m->solver != SOLVER_CVODE) {
        m->rosw = rosw_new(m->nx, m->solver == SOLVER_ROS23 ? &ROSW_ROS23 : &ROSW_ROS34PW2,
                           rtol, atol, max_step);
        if (!m->rosw) {
            set_error(m, "out of memory (Rosenbrock-W solver, %zu states)", m->nx);
            return -1;
        }
        memcpy(m->rosw->atol_v, r->atol_v, m->nx * sizeof(double));
        if (m->nz && eval_roots(m, r->t0, r->x, m->g_old)) return -1;
        return 0;
    }
    if (solver_new(m, &r->s, r->t0, r->x, rtol, r->atol_v, max_step)) return -1;
    r->s_ytmp = N_VMake_Serial((sunindextype)m->nx, r->xtmp, r->s.ctx);
    return r->s_ytmp ? 0 : -1;
}

/* DoStep(t, h) of the CS FMU f.  0: done; 1: the FMU asked to terminate (fmi2Discard and
   fmi2Terminated, or fmi3DoStep's terminateSimulation) and got to *t_end; -1: an error. */
static int cs_do_step(Master *m, Fmu *f, double t, double h, double *t_end)
{
    const fmi2Status st = f->api.do_step(f->c, t, h, fmi2True);
    fmi2Boolean terminated = fmi2False;
    fmi2Real last = t + h;
    *t_end = t + h;
    if (st != fmi2Discard) return check(m, f, st, EXO_CALL_DO_STEP, t);
    if (f->api.get_boolean_status &&
        f->api.get_boolean_status(f->c, fmi2Terminated, &terminated) > fmi2Warning)
        terminated = fmi2False;
    if (f->api.get_real_status &&
        f->api.get_real_status(f->c, fmi2LastSuccessfulTime, &last) <= fmi2Warning &&
        isfinite(last) && last >= t && last <= t + h)
        *t_end = last;
    if (!terminated) {
        char what[160];
        status_text(f, st, what, sizeof what);
        set_error_fmu(m, (int)(f - m->fmus), "FMU '%s': %s(t = %.9g, h = %.9g) failed at t = "
                      "%.9g with %s%s, and it did not ask to terminate; it got to t = %.9g",
                      f->name, call_name(f, EXO_CALL_DO_STEP), t, h, t, what,
                      f->fmi3 ? "" : " (fmi2GetBooleanStatus(fmi2Terminated) = false)",
                      *t_end);
        m->error_time = t;
        return -1;
    }
    {
        char how[160];
        snprintf(how, sizeof how, f->fmi3 ? "%s(t = %.9g, h = %.9g): terminateSimulation = "
                 "true" : "%s(t = %.9g, h = %.9g) returned fmi2Discard, "
                 "fmi2GetBooleanStatus(fmi2Terminated) = true", call_name(f, EXO_CALL_DO_STEP),
                 t, h);
        note_terminate(m, f, *t_end, how);
    }
    return 1;
}

/* Stage 1a: the CS FMUs due at t step (inputs at t), their outputs held from t on (with
   cs_step_end: read before the step, the values at t); *changed is set when a held output
   changed.  The last step ends at the stop time (shorter when the stop time is not on the
   FMU's sample grid); an FMU that asks to terminate moves the stop time to where it got. */
static int step_due_cs_fmus(Master *m, Run *r, int *changed)
{
    size_t i;
    /* scheduled parameter changes of CS FMUs: before their first step at or after the
       change's time */
    if (apply_param_events(m, r->t, r->eps, KIND_CS)) return -1;
    if (read_sampled_slots(m, r->t)) return -1;
    for (i = 0; i < m->n_fmus; ++i) {   /* Jacobi: all due FMUs see the same inputs */
        if (cs_due(&m->fmus[i], r) && write_cs_ports(m, r->t, (int)i)) return -1;
    }
    for (i = 0; i < m->n_fmus; ++i) {
        if (cs_due(&m->fmus[i], r) && m->fmus[i].cs_step_end &&
            read_step_end_outputs(m, r->t, (int)i, changed))
            return -1;
    }
    for (i = 0; i < m->n_fmus; ++i) {
        Fmu *f = &m->fmus[i];
        double t_end, t_got;
        int rc;
        if (!cs_due(f, r)) continue;
        t_end = cs_next_sample(f, r->t0) + f->period;
        f->k_step++;
        if (t_end > r->t_stop + r->eps) t_end = r->t_stop;   /* never past the stop time */
        rc = cs_do_step(m, f, r->t, t_end - r->t, &t_got);
        if (rc < 0) return -1;
        m->n_cs_steps++;
        if (rc == 1) {
            f->terminated = 1;
            if (t_got < r->t_stop) r->t_stop = t_got;
        }
        if (!f->cs_step_end && read_cs_slots(m, r->t, (int)i, changed)) return -1;
    }
    return 0;
}

/* The end of the run at t (the stop time, or where an FMU asked to terminate): no more CS
   steps; the CS FMUs get their inputs at t, and those with cs_step_end are read once more
   (their values at t). */
static int cs_fmus_at_end(Master *m, Run *r)
{
    size_t i;
    int changed = 0;
    if (read_sampled_slots(m, r->t) || write_cs_ports(m, r->t, -1)) return -1;
    for (i = 0; i < m->n_fmus; ++i) {
        if (m->fmus[i].kind == KIND_CS && m->fmus[i].cs_step_end &&
            read_step_end_outputs(m, r->t, (int)i, &changed))
            return -1;
    }
    return 0;
}

/* Stage 1b: the held outputs changed: an event for the ME FMUs (with OPT_MERGE_EVENTS none
   when no held value changed and the FMUs' states are all integrated; with OPT_CONT_INPUTS
   and a Rosenbrock-W solver none when only continuous-time inputs changed) and a new
   segment (CVODE restarts). */
static int events_after_samples(Master *m, Run *r, int changed)
{
    int need_event = 1;
    if (!(r->any_me && (changed || !(m->opt & OPT_MERGE_EVENTS) || !m->nx))) return 0;
    if (m->rosw && changed && (m->opt & OPT_CONT_INPUTS) && (m->opt & OPT_MERGE_EVENTS) &&
        m->me_continuous && sample_needs_event(m, r->t, r->x, &need_event)) return -1;
    if (need_event) {
        if (me_event_iteration(m, r->t, r->x, 1, &r->terminate)) return -1;
        if (m->rosw && m->nz && eval_roots(m, r->t, r->x, m->g_old)) return -1;
    } else {
        m->n_skipped_iterations++;
    }
    if (m->nx && !m->rosw) {
        if (solver_restart(m, &r->s, r->t, r->x, r->h_seg_max)) return -1;
        r->h_seg_max = 0.0;
    }
    if (m->nx) m->seg_t0 = r->t;
    return 0;
}

/* Stage 1: advance the CS FMUs due at t to their next communication point (none at the
   end of the run). */
static int advance_cs_fmus(Master *m, Run *r)
{
    int changed = 0, any_due = 0;
    size_t i;
    if (r->t >= r->t_stop - r->eps || r->terminate) return cs_fmus_at_end(m, r);
    for (i = 0; i < m->n_fmus; ++i) any_due |= cs_due(&m->fmus[i], r);
    if (!any_due) return 0;
    if (step_due_cs_fmus(m, r, &changed)) return -1;
    return events_after_samples(m, r, changed);
}

/* Stage 2: record the output instants at t (values after the events at t). */
static int record_outputs_at_t(Master *m, Run *r)
{
    while (r->row < r->rows) {
        if (output_time(r) > r->t + r->eps) break;
        if (r->any_me && !m->nx && run_schedule(m, r->t)) return -1;
        if (record_output(m, r, r->t)) return -1;
    }
    return 0;
}

/* Stage 3: the next stop: CS sample, FMU time event, ZOH breakpoint, parameter change,
   end. */
static void find_next_stop(Master *m, Run *r)
{
    size_t i;
    r->t_cs = r->t_other = INFINITY;
    for (i = 0; i < m->n_fmus; ++i) {
        Fmu *f = &m->fmus[i];
        if (f->kind == KIND_CS) {
            const double ts = cs_next_sample(f, r->t0);
            if (ts < r->t_cs) r->t_cs = ts;
        } else if (f->next_event_time > r->t + r->eps && f->next_event_time < r->t_other) {
            r->t_other = f->next_event_time;
        }
    }
    {
        const double te = next_table_event(m, r->t, r->eps);
        const double tp = next_param_event(m, r->t, r->eps);
        if (te < r->t_other) r->t_other = te;
        if (tp < r->t_other) r->t_other = tp;
    }
    r->t_next = r->t_stop;
    if (r->t_cs < r->t_next) r->t_next = r->t_cs;
    if (r->t_other < r->t_next) r->t_next = r->t_other;
}

/* Stage 4 without continuous states: the output instants before the next stop are read
   directly; the stop is a time event. */
static int advance_without_states(Master *m, Run *r)
{
    size_t i;
    while (r->row < r->rows) {
        const double t_out = output_time(r);
        if (t_out >= r->t_next - r->eps) break;
        m->left_limit = 1;
        for (i = 0; i < m->n_fmus; ++i) {
            Fmu *f = &m->fmus[i];
            if (f->kind == KIND_ME &&
                check(m, f, f->api.set_time(f->c, t_out), EXO_CALL_SET_TIME, t_out))
                return -1;
        }
        if (run_schedule(m, t_out)) return -1;
        m->left_limit = 0;
        if (record_output(m, r, t_out)) return -1;
    }
    r->t = r->t_next;
    m->seg_t0 = r->t;
    m->n_time_events++;
    if (r->any_me && me_event_iteration(m, r->t, r->x, 1, &r->terminate)) return -1;
    return 0;
}

/* fmi2CompletedIntegratorStep of the ME FMUs at the accepted step's end t: *step_event when
   one of them asks for an event, r->terminate when one asks to stop. */
static int completed_integrator_step(Master *m, Run *r, double t, int *step_event)
{
    size_t i;
    for (i = 0; i < m->n_fmus; ++i) {
        Fmu *f = &m->fmus[i];
        fmi2Boolean enter = fmi2False, term = fmi2False;
        if (f->kind != KIND_ME) continue;
        if (check(m, f, f->api.completed_integrator_step(f->c, fmi2True, &enter, &term),
                  EXO_CALL_COMPLETED_INTEGRATOR_STEP, t)) return -1;
        if (enter) *step_event = 1;
        if (term) {
            char how[128];
            snprintf(how, sizeof how, "%s: terminateSimulation = true",
                     call_name(f, EXO_CALL_COMPLETED_INTEGRATOR_STEP));
            note_terminate(m, f, t, how);
            r->terminate = 1;
        }
    }
    return 0;
}

/* The output instants inside the accepted Rosenbrock-W step t -> t_new from the ode23s
   pair's continuous extension (the step's stages are those of the last attempt, except
   after an event search, which tried other sizes: then the step to the event is made once
   more). */
static int rosw_dense_outputs(Master *m, Run *r, double t, double t_new, int state_event)
{
    const double h_step = t_new - t;
    if (!(r->row < r->rows && output_time(r) < t_new - r->eps)) return 0;
    if (state_event) {
        double err = 0.0;
        if (rosw_attempt(m->rosw, rosw_rhs, m, t, m->x_save, m->f0, h_step, &err) < 0)
            return -1;
    }
    while (r->row < r->rows) {
        const double t_out = output_time(r);
        double sfrac;
        if (t_out >= t_new - r->eps) break;
        sfrac = (t_out - t) / h_step;
        rosw_dense(m->rosw, m->x_save, h_step, sfrac > 0.0 ? sfrac : 0.0, r->xtmp);
        m->left_limit = 1;
        if (set_continuous(m, t_out, r->xtmp)) return -1;
        if (record_output(m, r, t_out)) return -1;
    }
    return 0;
}

/*
 * Stage 4 with a Rosenbrock-W solver: one-step steps from t to the next stop, or to the
 * first state or step event before it; output instants inside a step come from the ode23s
 * continuous extension (ROS34PW2: an output instant ends a step), state events are located
 * inside the step.  r->t follows the accepted steps (the stop itself at a time event).
 */
static int integrate_rosw(Master *m, Run *r, SegmentEnd *end)
{
    const size_t nxb = m->nx * sizeof(double);
    const int dense = m->solver == SOLVER_ROS23;   /* has a continuous extension */
    const double eps = r->eps;
    double *x = r->x;
    memset(end, 0, sizeof *end);
    for (;;) {
        const double t = r->t;
        double t_lim = r->t_next, h_taken = 0.0, t_new;
        if (r->row < r->rows && !dense) {
            const double t_out = output_time(r);
            if (t_out > t + eps && t_out < r->t_next - eps) t_lim = t_out;
        }
        m->left_limit = 1;
        if (eval_rhs(m, t, x, m->f0)) return -1;
        memcpy(m->x_save, x, nxb);
        if (rosw_step(m->rosw, rosw_rhs, m, t, x, m->f0, t_lim - t, &h_taken)) {
            char buf[ERR_LEN];
            if (m->error[0] == '\0') set_error(m, "%s", m->rosw->error);
            snprintf(buf, sizeof buf, "%s", m->error);
            snprintf(m->error, sizeof m->error, "the integration (Rosenbrock-W) failed in the "
                     "step from t = %.9g: %.1900s", t, buf);
            if (isnan(m->error_time)) m->error_time = t;
            return -1;
        }
        t_new = (t_lim - (t + h_taken) <= eps) ? t_lim : t + h_taken;
        m->n_steps++;
        if (m->nz) {
            if (eval_roots(m, t_new, x, m->g_new)) return -1;
            if (crossed(m->g_old, m->g_new, m->nz)) {
                double tau = 0.0;
                if (rosw_locate(m, t, t_new - t, x, &tau)) return -1;
                t_new = t + tau;
                end->state_event = 1;
            }
            memcpy(m->g_old, m->g_new, m->nz * sizeof(double));
        }
        if (dense && rosw_dense_outputs(m, r, t, t_new, end->state_event)) return -1;
        if (set_continuous(m, t_new, x)) return -1;
        if (completed_integrator_step(m, r, t_new, &end->step_event)) return -1;
        m->left_limit = 0;
        if (!end->state_event && t_new >= r->t_next - eps) end->time_event = 1;
        r->t = t_new;
        if (end->state_event || end->step_event || end->time_event || r->terminate) break;
        /* an output instant at the end of a step inside the segment */
        while (r->row < r->rows && output_time(r) <= r->t + eps) {
            m->left_limit = 1;
            if (record_output(m, r, r->t)) return -1;
            m->left_limit = 0;
        }
    }
    if (end->time_event) r->t = r->t_next;
    return 0;
}

/* The output instants before tret, interpolated within CVODE's last step. */
static int cvode_outputs_in_step(Master *m, Run *r, double tret)
{
    while (r->row < r->rows) {
        const double t_out = output_time(r);
        if (t_out >= tret - r->eps) break;
        if (CVodeGetDky(r->s.cvode, t_out, 0, r->s_ytmp) < 0) {
            set_error(m, "CVODE could not interpolate at t = %.9g", t_out);
            return -1;
        }
        m->left_limit = 1;
        if (set_continuous(m, t_out, r->xtmp)) return -1;
        m->left_limit = 0;
        if (record_output(m, r, t_out)) return -1;
    }
    return 0;
}

/*
 * Stage 4 with CVODE: its internal steps from t to the next stop (its stop time), or to the
 * first state event (a root) or step event before it; output instants inside a step are
 * interpolated.  r->t is the end of the last step (the stop itself at a time event).
 */
static int integrate_cvode(Master *m, Run *r, SegmentEnd *end)
{
    Solver *s = &r->s;
    realtype tret = r->t;
    size_t i;
    memset(end, 0, sizeof *end);
    if (CVodeSetStopTime(s->cvode, r->t_next) < 0) return -1;
    for (;;) {
        int flag;
        realtype h_last = 0.0;
        m->left_limit = 1;
        flag = CVode(s->cvode, r->t_next, s->y, &tret, CV_ONE_STEP);
        m->left_limit = 0;
        if (flag < 0) {
            char buf[ERR_LEN];
            if (m->error[0] == '\0') set_error(m, "CVODE failed (flag %d)", flag);
            snprintf(buf, sizeof buf, "%s", m->error);
            snprintf(m->error, sizeof m->error, "the integration (CVODE) failed in the step "
                     "from t = %.9g: %.1900s", (double)tret, buf);
            if (isnan(m->error_time)) m->error_time = (double)tret;
            return -1;
        }
        m->n_steps++;
        m->jac_age++;
        if (CVodeGetLastStep(s->cvode, &h_last) == CV_SUCCESS && h_last > r->h_seg_max)
            r->h_seg_max = h_last;
        if (cvode_outputs_in_step(m, r, (double)tret)) return -1;
        /* the FMUs at the accepted step; step events */
        for (i = 0; i < m->nx; ++i) r->x[i] = NV_Ith_S(s->y, i);
        if (flag == CV_ROOT_RETURN) end->state_event = 1;
        if (flag == CV_TSTOP_RETURN || (double)tret >= r->t_next - r->eps) end->time_event = 1;
        m->left_limit = 1;
        if (set_continuous(m, tret, r->x)) return -1;
        m->left_limit = 0;
        if (completed_integrator_step(m, r, tret, &end->step_event)) return -1;
        if (end->state_event || end->step_event || end->time_event || r->terminate) break;
    }
    r->t = end->time_event ? r->t_next : (double)tret;
    return 0;
}

/* With OPT_MERGE_EVENTS, a stop that is only a CS sample gets its event iteration after the
   CS step (stage 1), if the step changed a held value: none at the stop itself. */
static int stop_is_only_a_sample(const Master *m, const Run *r, const SegmentEnd *end)
{
    return (m->opt & OPT_MERGE_EVENTS) && end->time_event && !end->state_event &&
           !end->step_event && !r->terminate && r->t_cs <= r->t_next &&
           r->t_other > r->t_next + r->eps;
}

/* Stage 5: the events that ended the segment at t: the ME event iteration at t (right
   limits of the signals) and a new segment of the solver. */
static int events_at_stop(Master *m, Run *r, const SegmentEnd *end)
{
    m->n_state_events += end->state_event;
    m->n_step_events += end->step_event;
    m->n_time_events += end->time_event;
    if (r->terminate) return 0;   /* fmi2CompletedIntegratorStep asked to end the run here */
    if (stop_is_only_a_sample(m, r, end)) {
        /* the ME FMUs stay in continuous-time mode at (t, x); values at t are the left
           limits, equal to the right ones (no breakpoint, no event here) */
        m->seg_t0 = r->t;
        return 0;
    }
    if (me_event_iteration(m, r->t, r->x, 1, &r->terminate)) return -1;
    if (m->rosw) {
        /* discrete states or parameters may have changed the dynamics */
        if (end->state_event || end->step_event || !(r->t_cs <= r->t_next))
            rosw_invalidate_jacobian(m->rosw);
        if (m->nz && eval_roots(m, r->t, r->x, m->g_old)) return -1;
    } else {
        /* after a state or step event the FMU may have re-initialised its states (an
           impact, a slip): CVODE restarts at order 1 and picks its own first step; the
           previous segment's largest step (OPT_INIT_STEP) can be orders of magnitude too
           long there and ends in repeated error-test failures */
        if (solver_restart(m, &r->s, r->t, r->x,
                           end->state_event || end->step_event ? 0.0 : r->h_seg_max))
            return -1;
        r->h_seg_max = 0.0;
    }
    m->seg_t0 = r->t;
    return 0;
}

/* The solvers' own counters into the master's (CVODE's restart with the solver: the ones
   of the last segment). */
static void add_solver_counters(Master *m, const Run *r)
{
    if (r->s.cvode && !(m->opt & OPT_JAC_CACHE)) {
        long int nje = 0;
        CVodeGetNumJacEvals(r->s.cvode, &nje);
        m->n_jac += nje;
    }
    if (r->s.cvode) solver_counters(m, r->s.cvode);
    if (m->rosw) {
        m->n_jac += m->rosw->n_jac;
        m->n_err_fails += m->rosw->n_rejected;
    }
}

/* The 17 numbers of exo_master_run's stats (none when stats is NULL). */
static void write_stats(const Master *m, const Run *r, double *stats)
{
    if (!stats) return;
    stats[0] = (double)r->row;
    stats[1] = (double)m->n_rhs;
    stats[2] = (double)m->n_steps;
    stats[3] = (double)m->n_state_events;
    stats[4] = (double)m->n_step_events;
    stats[5] = (double)m->n_time_events;
    stats[6] = (double)m->n_cs_steps;
    stats[7] = (double)m->n_reinit;
    stats[8] = (double)m->n_roots_calls;
    stats[9] = r->t;
    stats[10] = (double)m->n_jac;
    stats[11] = (double)m->n_jac_reused;
    stats[12] = (double)m->n_event_iterations;
    stats[13] = (double)m->n_param_events_done;
    stats[14] = (double)m->n_err_fails;
    stats[15] = (double)m->n_conv_fails;
    stats[16] = (double)m->n_skipped_iterations;
}

/* Free the solvers, terminate and free the FMU instances, free the loop's buffers. */
static void run_teardown(Master *m, Run *r)
{
    size_t i;
    rosw_free(m->rosw);
    m->rosw = NULL;
    if (r->s_ytmp) N_VDestroy(r->s_ytmp);
    solver_free(&r->s);
    m->cvode = NULL;
    for (i = 0; i < m->n_fmus; ++i) {
        Fmu *f = &m->fmus[i];
        /* after fmi2Error only fmi2FreeInstance may be called, after fmi2Fatal nothing */
        if (f->c && f->failed < fmi2Fatal) {
            if (f->initialized && f->failed < fmi2Error) f->api.terminate(f->c);
            f->api.free_instance(f->c);
        }
        f->c = NULL;
        f->initialized = 0;
    }
    free(r->x);
    free(r->xtmp);
    free(r->atol_v);
}

/*
 * Run from t0 to t_stop.  out: rows x n_records (row-major) at t0 + j dt_out; stats (17
 * numbers): rows written, RHS evaluations, CVODE steps, state events, step events, time
 * events, CS steps, solver restarts, root-function evaluations, final time, Jacobian
 * evaluations, Jacobian reuses after a restart, ME event iterations, parameter changes,
 * error-test failures (ROSW: rejected steps), nonlinear-solver convergence failures, event
 * iterations skipped after CS samples (OPT_CONT_INPUTS).
 * Returns 0, or -1 with exo_master_error() set.
 */
EXO_API int exo_master_run(Master *m, double t0, double t_stop, double dt_out, double rtol,
                           double atol, double max_step, double *out, size_t rows,
                           double *stats)
{
    Run r;
    int rc = -1;

    run_reset(m, t0);
    if (!(t_stop > t0) || !(dt_out > 0.0)) {
        set_error(m, "need t_stop > t0 and dt_out > 0 (got t0 = %g, t_stop = %g, dt_out = %g)",
                  t0, t_stop, dt_out);
        return -1;
    }
    run_start(m, &r, t0, t_stop, dt_out, out, rows);
    if (run_alloc(m, &r) || check_param_event_times(m, t0) || instantiate_fmus(m, &r, rtol) ||
        initialise_fmus(m, &r) || state_tolerances(m, &r, atol) ||
        setup_solver(m, &r, rtol, atol, max_step))
        goto done;

    /* one pass per stop: the samples at t (1), the outputs at t (2), the next stop (3), the
       segment to it (4) and the events that end it (5); the run ends at the stop time
       (r.t_stop: earlier when a CS FMU asked to terminate) or where an ME FMU asked to,
       with the outputs at that time */
    for (;;) {
        SegmentEnd end;
        r.eps = 1e-12 * (fabs(r.t) > 1.0 ? fabs(r.t) : 1.0);
        if (advance_cs_fmus(m, &r)) goto done;
        if (record_outputs_at_t(m, &r)) goto done;
        if (r.t >= r.t_stop - r.eps || r.terminate) break;
        find_next_stop(m, &r);
        if (m->nx == 0) {
            if (advance_without_states(m, &r)) goto done;
            continue;
        }
        if (m->rosw ? integrate_rosw(m, &r, &end) : integrate_cvode(m, &r, &end)) goto done;
        if (events_at_stop(m, &r, &end)) goto done;
    }
    rc = 0;
done:
    add_solver_counters(m, &r);
    write_stats(m, &r, stats);
    run_teardown(m, &r);
    return rc;
}

EXO_API void exo_master_free(Master *m)
{
    size_t i;
    if (!m) return;
    for (i = 0; i < m->n_fmus; ++i) {
        free(m->fmus[i].starts);
        fmi3_adapter_unload(m->fmus[i].fns3);
        if (m->fmus[i].lib) dlclose(m->fmus[i].lib);
    }
    for (i = 0; i < m->n_tables; ++i) {
        free(m->tables[i].t);
        free(m->tables[i].v);
    }
    free(m->fmus);
    free(m->tables);
    free(m->slots);
    free(m->slot_state);
    free(m->slot_value);
    free(m->ports);
    free(m->schedule);
    free(m->records);
    free(m->event_times);
    free(m->param_events);
    free(m->zbuf);
    free(m->cont_x);
    free(m->port_last);
    free(m->port_known);
    free(m->jac_cache);
    free(m->f0);
    free(m->g_old);
    free(m->g_new);
    free(m->x_save);
    for (i = 0; i < m->n_arrays; ++i) free(m->arrays[i].value);
    free(m->arrays);
    free(m->element_array);
    free(m->rec_cache);
    plan_free(&m->rec_plan);
    plan_free(&m->cs_plan);
    plan_free(&m->sampled_plan);
    free(m->slot_sampled);
    free(m->plan_buf);
    free(m);
}
